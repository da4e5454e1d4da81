"""Narrow, noisy campaigns as real ones are: the open reproduction of a humanoid campaign.

TALOS torso + left arm (9 joints), 43 poses within +-0.25 rad of mid-range, 0.5 mm noise, an
unmodelled 2 mrad sin(2q) transmission error (``benchmarks/scenarios.py``); 40 held-out poses
of the same simulated robot. For each seed: whether the default (``model="auto"``) and
``model="full"`` refuse, and the held-out position RMS of base + tool, full, the default, and an
oracle (the full model with the prior that is best on the held-out poses themselves).

    python benchmarks/narrow.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scenarios import narrow_campaign

import calib
from calib.identification.checked import identify_checked

ORACLE_PRIORS = (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0)


def held_out(robot, result, test) -> float:
    """Held-out position RMS [m] of a result on the test poses."""
    p = calib.Calibration.of(robot, result).positions(test.joint_names, test.q)
    return float(np.sqrt(np.mean(np.sum((p - test.points) ** 2, axis=1))))


def run_seed(seed: int) -> dict[str, object]:
    robot, train, test = narrow_campaign(seed)
    out: dict[str, object] = {}
    for name, opts in (("base-tool", {"model": "base-tool"}), ("full", {"model": "full"}),
                       ("default", {"model": "auto"})):
        t0 = time.perf_counter()
        try:
            res = identify_checked(robot, train, **opts)
            out[name] = held_out(robot, res, test)
            if name == "default":
                out["chosen"] = res.model + (f" {res.prior:g}" if res.model == "full" else "")
        except calib.CalibError as e:
            out[name] = f"refused: {e}"
        out[name + " s"] = time.perf_counter() - t0
    problem = calib.build_problem(robot, train)
    out["oracle"] = min(held_out(robot, problem.solve(model="full", prior=lam), test) for lam in ORACLE_PRIORS)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args(argv)
    print("TALOS torso + left arm, 43 poses +-0.25 rad, 0.5 mm noise, 2 mrad sin(2q) transmission error; "
          "held-out position RMS on 40 poses [mm]")
    print(f"{'seed':>4s} {'base+tool':>10s} {'full':>10s} {'default':>10s} {'oracle':>10s}  chosen (default)")
    for seed in range(args.seeds):
        r = run_seed(seed)
        cell = [f"{1e3 * r[k]:10.3f}" if isinstance(r[k], float) else f"{'REFUSED':>10s}"
                for k in ("base-tool", "full", "default", "oracle")]
        print(f"{seed:4d} {' '.join(cell)}  {r.get('chosen', '-')}  ({r['default s']:.1f} s)")
        for k in ("base-tool", "full", "default"):
            if isinstance(r[k], str):
                print(f"     {k}: {r[k]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
