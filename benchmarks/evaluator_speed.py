"""Time ``KinematicEvaluator.measure`` and the rotation errors, optionally against another revision.

Per case (Panda, UR5 with 3 markers, UR5 pose data) at N random poses: ``measure`` with the
Jacobian, in tangent directions, and forward kinematics only; for pose data also
``rotation_errors`` and ``rotation_error_jacobians``. Best of 3, interleaved with the other
revision's evaluator (``calib/model/evaluator.py``, or ``calib/errormodel.py`` in revisions before
the package's subpackages, read with ``git show``) when ``--against REV`` is given, and the largest
relative difference of the outputs.

    python benchmarks/evaluator_speed.py                      # 5000 poses
    python benchmarks/evaluator_speed.py --poses 20000 --against b20bc99
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.model import evaluator as errormodel
from calib.model import so3
from calib.simulation.campaigns import random_instrument

REPO = Path(__file__).resolve().parents[1]
CASES = [("panda", False, 1), ("ur5", False, 3), ("ur5", True, 1)]


def module_at(rev: str):
    """The evaluator module of git revision ``rev``, imported beside today's: ``calib/model/evaluator.py``,
    or in revisions before the subpackages ``calib/errormodel.py``, whose flat imports (``.layout``,
    ``.so3``) are pointed at today's modules."""
    shows = ((package, subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:{path}"], capture_output=True,
                                      text=True))
             for path, package in (("calib/model/evaluator.py", "calib.model"), ("calib/errormodel.py", "calib")))
    package, shown = next(((pkg, r) for pkg, r in shows if r.returncode == 0), (None, None))
    if shown is None:
        raise SystemExit(f"no evaluator at revision {rev}")
    if package == "calib":
        import calib.model.layout
        import calib.model.so3

        sys.modules.setdefault("calib.layout", calib.model.layout)
        sys.modules.setdefault("calib.so3", calib.model.so3)
    file = Path(tempfile.mkdtemp()) / "evaluator_at_rev.py"
    file.write_text(shown.stdout)
    spec = importlib.util.spec_from_file_location(f"{package}._evaluator_at_rev", file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def best_ms(f, repeat: int = 3) -> float:
    out = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t)
    return 1e3 * out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--poses", type=int, default=5000)
    ap.add_argument("--against", metavar="REV", help="git revision to compare with, e.g. b20bc99")
    args = ap.parse_args(argv)
    modules = {"now": errormodel} | ({args.against: module_at(args.against)} if args.against else {})
    print(f"{'case':22s} {'call':26s} " + " ".join(f"{k:>10s}" for k in modules) + "  max rel diff")
    for name, rot, k in CASES:
        robot = calib.load_robot(robot=name)
        rng = np.random.default_rng(0)
        evs = {key: m.KinematicEvaluator(robot, rot, k) for key, m in modules.items()}
        x = 1e-2 * rng.standard_normal(evs["now"].layout.size)
        T = random_instrument(rng)
        for ev in evs.values():
            ev.set_parameters(x, T)
        lo, hi = robot.joint_limits(robot.chain_names)
        Q = robot.configurations(robot.chain_names, rng.uniform(lo, hi, size=(args.poses, len(lo))))
        case = f"{name} {'pose' if rot else 'position'} K={k}"
        calls = {"measure": {}, "measure(tangent=True)": {"tangent": True},
                 "measure(jacobian=False)": {"jacobian": False}}
        for label, kw in calls.items():
            times = {key: best_ms(lambda ev=ev, kw=kw, Q=Q: ev.measure(Q, **kw)) for key, ev in evs.items()}
            outs = [ev.measure(Q, **kw) for ev in evs.values()]
            diff = max((np.abs(a - b).max() / np.abs(b).max() for a, b in zip(outs[0], outs[-1], strict=True)
                        if a is not None), default=0.0)
            print(f"{case:22s} {label:26s} " + " ".join(f"{t:8.1f}ms" for t in times.values()) + f"  {diff:.1e}")
        if rot:
            R = evs["now"].measure(Q, jacobian=False)[1]
            R_meas = np.array([pin.exp3(1e-2 * rng.standard_normal(3)) for _ in range(len(Q))]) @ R
            for f in ("rotation_errors", "rotation_error_jacobians"):
                # today's are calib.model.so3's; a revision's evaluator module that re-exports them, its own
                fns = {key: getattr(m, f, getattr(so3, f)) for key, m in modules.items()}
                times = {key: best_ms(lambda g=g, R=R, R_meas=R_meas: g(R, R_meas)) for key, g in fns.items()}
                a, b = (fns[key](R, R_meas) for key in (list(modules)[0], list(modules)[-1]))
                print(f"{case:22s} {f:26s} " + " ".join(f"{t:8.1f}ms" for t in times.values())
                      + f"  {np.abs(a - b).max() / np.abs(b).max():.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
