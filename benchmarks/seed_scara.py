"""The seed paper's SCARA experiment end to end, the paper's method against calib's.

Dianat et al. (2025) simulate their SCARA (Table 1: links 0.45 m and 0.40 m, joint 1 in
[-pi/2, pi/2], joint 2 in [-3pi/4, 3pi/4]) with assumed errors (Table 2), measure x and y of the
end effector at 36 grid points in the robot base frame, estimate the errors by one pseudo-inverse
step of a first-order Taylor model (eqs 25-44, four parameters per axis), correct the joint
commands by Newton-Raphson on eqs 45-46 and report a 99.8 % error reduction in x and in y.

Here, with ``robots/scara.urdf`` and ``calib.simulate(robot, errors="seed", grid=(6, 6, 1))``
(instrument = base, quill at mid-range):

a. the paper's method as written, implemented from its equations in this file only (baseline);
b. calib on the same data: complete model, iterative identification (``calib.identify(...,
   components="xy", fix_base=True)``), ``calib.compensate`` for the corrected commands;
c. b with measurement noise (10 um and 50 um), against the Cramer-Rao prediction.

Every way is evaluated the same way: targets are where the *nominal* model puts the end effector
(the paper's Fig. 4 stars) at the grid joints and at random held-out joints (same quill height: the
grid never moves the quill, so its axis is not calibrated); the *true* simulated robot is then
evaluated at the corrected commands. "before" is the true robot at the nominal commands.

    python benchmarks/seed_scara.py                 # full experiment (a few seconds)
    python benchmarks/seed_scara.py --small         # reduced grid and points (used by the tests)
    python benchmarks/seed_scara.py --out table.md  # also save the table (Markdown)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

import calib
from calib.compensation.ik import PointIK
from calib.model.identifiability import analyse_columns
from calib.model.sampling import sample_joints

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / "robots" / "scara.urdf"
#: The paper's Table 1 link lengths [m] (its coefficients hard-code them: 9/20 and 2/5).
L1, L2 = 0.45, 0.40
#: The quill height of the grid (mid-range of joint3) [m].
QUILL = -0.1
PAPER_REDUCTION = 99.8  # [%], abstract and Section 6, per axis


# -- the paper's method, from its equations ---------------------------------------------------------
def paper_coefficients(q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's matrices C_x and C_y (eqs 38-39, coefficients 25-37): n x 4 each.

    Columns of C_x: (eps_x1, eps_theta1, eps_x2, eps_theta2); of C_y: (eps_y1, eps_theta1, eps_y2,
    eps_theta2). E = ideal - non-ideal = C eps to first order. The eps_x1 and eps_x2 columns are
    both -1 (and so are eps_y1 and eps_y2): C^T C is singular.
    """
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    one = np.ones_like(q1)
    Cx = np.column_stack([-one, L2 * s12 + L1 * s1, -one, L2 * s12])
    Cy = np.column_stack([-one, -L2 * c12 - L1 * c1, -one, -L2 * c12])
    return Cx, Cy


def paper_ideal(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Eqs 8-9: the ideal end-effector x, y [m] (n x 2)."""
    return np.column_stack([L1 * np.cos(q1) + L2 * np.cos(q1 + q2), L1 * np.sin(q1) + L2 * np.sin(q1 + q2)])


@dataclass
class PaperModel:
    """The paper's estimated parameters: one 4-vector per axis (eq 44)."""

    eps_x: np.ndarray  # eps_x1, eps_theta1, eps_x2, eps_theta2
    eps_y: np.ndarray  # eps_y1, eps_theta1, eps_y2, eps_theta2
    notes: list[str] = field(default_factory=list)

    def position(self, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
        """Eqs 45-46 with each axis's own estimates: the non-ideal x, y [m] (n x 2)."""
        ex1, et1x, ex2, et2x = self.eps_x
        ey1, et1y, ey2, et2y = self.eps_y
        x = ex1 + L1 * np.cos(q1 + et1x) + ex2 + L2 * np.cos(q1 + et1x + q2 + et2x)
        y = ey1 + L1 * np.sin(q1 + et1y) + ey2 + L2 * np.sin(q1 + et1y + q2 + et2y)
        return np.column_stack([x, y])

    def jacobian(self, q1: float, q2: float) -> np.ndarray:
        _, et1x, _, et2x = self.eps_x
        _, et1y, _, et2y = self.eps_y
        a, b = q1 + et1x, q1 + et1x + q2 + et2x
        c, d = q1 + et1y, q1 + et1y + q2 + et2y
        return np.array(
            [[-L1 * np.sin(a) - L2 * np.sin(b), -L2 * np.sin(b)], [L1 * np.cos(c) + L2 * np.cos(d), L2 * np.cos(d)]]
        )

    def newton_raphson(self, target_xy: np.ndarray, seed: np.ndarray, tol: float = 1e-13, max_iter: int = 50):
        """Section 5: solve eqs 45-46 = target for (theta1, theta2) by Newton-Raphson from ``seed``
        (the nominal solution), no joint limits (the paper has none). Returns (q1, q2), converged."""
        q = np.array(seed, dtype=float)
        for _ in range(max_iter):
            F = self.position(q[:1], q[1:])[0] - target_xy
            if np.linalg.norm(F) < tol:
                return q, True
            q = q - np.linalg.solve(self.jacobian(q[0], q[1]), F)
        return q, bool(np.linalg.norm(self.position(q[:1], q[1:])[0] - target_xy) < 1e-9)


def paper_identify(q1: np.ndarray, q2: np.ndarray, measured_xy: np.ndarray) -> PaperModel:
    """Eqs 41-44: E = ideal - measured, eps = Pinv(C) E, per axis, one step.

    The paper writes Pinv(C) = (C^T C)^-1 C^T, but its C^T C is singular (identical eps_x1 and
    eps_x2 columns, identical eps_y1 and eps_y2 columns): np.linalg.pinv (SVD, minimum norm) is
    used instead, which splits the sum eps_x1 + eps_x2 equally between the two.
    """
    Cx, Cy = paper_coefficients(q1, q2)
    E = paper_ideal(q1, q2) - measured_xy
    notes = []
    for axis, C in (("x", Cx), ("y", Cy)):
        N = C.T @ C
        rank = np.linalg.matrix_rank(N)
        try:
            np.linalg.inv(N)
            inv = f"np.linalg.inv returns a matrix with entries up to {np.abs(np.linalg.inv(N)).max():.3g}"
        except np.linalg.LinAlgError as e:
            inv = f"np.linalg.inv raises LinAlgError ({e})"
        an = analyse_columns(C)
        names = [f"eps_{axis}1", "eps_theta1", f"eps_{axis}2", "eps_theta2"]
        absorbed = "; ".join(
            f"{names[d]} absorbed by " + ", ".join(f"{names[an.kept[k]]} x{b:+.3g}" for k, b in enumerate(beta)
                                                   if abs(b) > 1e-9)
            for d, beta in an.absorbed_by.items()
        )
        notes.append(
            f"{axis}: C^T C (4 x 4) has rank {rank}, condition number {np.linalg.cond(N):.3g}; {inv}. "
            f"calib.model.identifiability.analyse_columns(C_{axis}): kept "
            f"{', '.join(names[k] for k in an.kept)}; {absorbed}"
        )
    return PaperModel(np.linalg.pinv(Cx) @ E[:, 0], np.linalg.pinv(Cy) @ E[:, 1], notes)


# -- evaluation --------------------------------------------------------------------------------------
@dataclass
class AxisErrors:
    """Per-axis errors of one way on one target set [m]."""

    before: np.ndarray  # n x 2 (x, y): true robot at the nominal commands minus target
    after: np.ndarray  # n x 2: true robot at the corrected commands minus target
    crb: np.ndarray | None = None  # (2,) predicted RMS per axis at the truth, noisy ways only
    crb_estimate: np.ndarray | None = None  # (2,) the same with the Jacobian at the estimate

    def row(self, k: int) -> tuple[float, float, float, float, float]:
        b, a = np.abs(self.before[:, k]), np.abs(self.after[:, k])
        rb, ra = _rms(b), _rms(a)
        return b.max(), rb, a.max(), ra, 100.0 * (1.0 - ra / rb)


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


class Experiment:
    """The simulated SCARA, its truth, and the target sets (grid and held-out)."""

    def __init__(self, grid: tuple[int, int, int], n_held_out: int, seed: int = 0) -> None:
        self.robot = calib.load_robot(URDF)
        self.names = self.robot.chain_names
        self.grid = grid
        self.meas = calib.simulate(self.robot, errors="seed", grid=grid, seed=seed)
        self.truth = calib.KinematicEvaluator(self.robot)
        self.truth.set_parameters(self.meas.extras["true_parameters"],
                                  pin.SE3(self.meas.extras["true_instrument_T_base"]))
        self.nominal = calib.KinematicEvaluator(self.robot)
        qh = sample_joints(self.robot, n_held_out, np.random.default_rng(10_000 + seed))
        qh[:, self.names.index("joint3")] = QUILL
        # targets: the nominal model's point at the nominal commands (the paper's Fig. 4 stars).
        # Kept only if the true robot reaches them within its joint limits (the oracle IK).
        oracle = PointIK(self.truth.model, self.truth.frame_id, self.truth.instrument_T_base, self.names)
        self.sets = {}
        self.unreachable = {}
        for name, q in (("grid", np.array(self.meas.q)), ("held-out", qh)):
            targets = self.positions(self.nominal, q)
            sols = [oracle.solve(t, s) for t, s in zip(targets, q, strict=True)]
            ok = np.array([s[1] for s in sols])
            self.unreachable[name] = (int((~ok).sum()), len(ok))
            self.sets[name] = (q[ok], targets[ok], np.array([s[0] for s in sols])[ok])

    def positions(self, ev: calib.KinematicEvaluator, q: np.ndarray) -> np.ndarray:
        return ev.positions(self.robot.configurations(self.names, q))

    def errors(self, name: str, commands: np.ndarray) -> AxisErrors:
        q, targets, _ = self.sets[name]
        before = self.positions(self.truth, q) - targets
        after = self.positions(self.truth, commands) - targets
        return AxisErrors(before[:, :2], after[:, :2])

    # -- the three ways ----------------------------------------------------------------------------
    def paper(self) -> tuple[dict[str, AxisErrors], PaperModel, int]:
        q = np.asarray(self.meas.q)
        model = paper_identify(q[:, 0], q[:, 1], np.asarray(self.meas.position)[:, :2])
        out, failed = {}, 0
        for name, (qn, targets, _) in self.sets.items():
            cmds = qn.copy()
            for i, (t, s) in enumerate(zip(targets, qn, strict=True)):
                cmds[i, :2], ok = model.newton_raphson(t[:2], s[:2])
                failed += not ok
            out[name] = self.errors(name, cmds)
        return out, model, failed

    def calib(self, meas: calib.Measurements) -> tuple[dict[str, AxisErrors], calib.CalibrationResult, int]:
        problem = calib.build_problem(self.robot, meas, components="xy", fix_base=True)
        self.calib_solved = problem.names(problem.solved)
        result = problem.solve()
        with tempfile.TemporaryDirectory() as d:
            calib.save_calibration(Path(d) / "cal", self.robot, result)
            cal = calib.load_calibration(Path(d) / "cal")
        out, failed = {}, 0
        for name, (qn, targets, _) in self.sets.items():
            res = self.compensate_planar(cal, targets, qn)
            failed += len(res.failed)
            out[name] = self.errors(name, res.q)
        return out, result, failed

    def compensate_planar(self, cal: calib.Calibration, targets: np.ndarray, q_seed: np.ndarray):
        """calib.compensate for x-y targets: only x and y were measured, so the calibration's own
        components (x, y) are compensated and the quill, whose axis the planar data cannot
        calibrate, is left where the seed has it (minimum-norm IK steps)."""
        return calib.compensate(cal, targets, q_seed=q_seed, joint_names=self.names)

    def crb(self, meas: calib.Measurements, sigma: float, x: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Cramer-Rao prediction of the RMS error per axis at each set's true commands:
        sigma * sqrt(trace(J_t (J^T J)^+ J_t^T) / n_t), J (training, x and y rows) and J_t at the
        truth (or at the parameters ``x``), restricted to the solved columns; columns scaled for
        conditioning only."""
        problem = calib.build_problem(self.robot, meas, components="xy", fix_base=True)
        cols = problem.solved
        scale = problem.col_scale[cols]
        x = meas.extras["true_parameters"] if x is None else x
        A = problem.full_jacobian(x)[:, cols] * scale
        A_pinv = np.linalg.pinv(A, rcond=1e-9)
        ev = calib.KinematicEvaluator(self.robot)
        ev.set_parameters(x, pin.SE3.Identity())
        out = {"rank": np.linalg.matrix_rank(A, tol=1e-9 * np.linalg.norm(A, 2))}
        for name, (_, _, q_true) in self.sets.items():
            _, Jt = ev.positions_and_jacobian(self.robot.configurations(self.names, q_true))
            per_axis = []
            for k in range(2):
                B = Jt[:, k, cols] * scale
                per_axis.append(sigma * np.sqrt(np.trace(B @ A_pinv @ A_pinv.T @ B.T) / len(q_true)))
            out[name] = np.array(per_axis)
        return out

    def noisy(self, sigma: float, seeds: range) -> tuple[dict[str, AxisErrors], int]:
        """Way b with noise, repeated over ``seeds`` (errors pooled, CRB averaged in quadrature)."""
        pooled: dict[str, list[AxisErrors]] = {name: [] for name in self.sets}
        crbs: dict[str, list[np.ndarray]] = {name: [] for name in self.sets}
        crbs_est: dict[str, list[np.ndarray]] = {name: [] for name in self.sets}
        failed, ranks = 0, set()
        for s in seeds:
            meas = calib.simulate(self.robot, errors="seed", grid=self.grid, noise=sigma, seed=s)
            errs, result, f = self.calib(meas)
            failed += f
            crb, crb_est = self.crb(meas, sigma), self.crb(meas, sigma, result.values)
            ranks.add((int(crb["rank"]), int(crb_est["rank"])))
            for name in self.sets:
                pooled[name].append(errs[name])
                crbs[name].append(crb[name])
                crbs_est[name].append(crb_est[name])
        out = {
            name: AxisErrors(
                np.concatenate([e.before for e in pooled[name]]),
                np.concatenate([e.after for e in pooled[name]]),
                np.sqrt(np.mean(np.square(crbs[name]), axis=0)),
                np.sqrt(np.mean(np.square(crbs_est[name]), axis=0)),
            )
            for name in self.sets
        }
        self.ranks = sorted(ranks)
        return out, failed


# -- report ------------------------------------------------------------------------------------------
def run(small: bool = False) -> dict:
    """Run the three ways; returns the numbers (used by the tests) and the Markdown report."""
    grid, n_held_out, seeds = ((4, 4, 1), 40, range(3)) if small else ((6, 6, 1), 200, range(10))
    ex = Experiment(grid, n_held_out)
    paper, paper_model, paper_failed = ex.paper()
    full, result, full_failed = ex.calib(ex.meas)
    noisy = {sigma: ex.noisy(sigma, seeds) for sigma in (10e-6, 50e-6)}

    n_grid = int(np.prod(grid))
    lines = [
        f"SCARA (robots/scara.urdf), seed paper Table 2 errors, {n_grid}-point grid {'x'.join(map(str, grid))} "
        f"over the Table 1 ranges, x and y measured in the robot base frame (instrument = base).",
        f"Targets: the nominal model's point at the grid joints and at {n_held_out} random held-out joints "
        f"(quill at {QUILL} m); kept if the true robot reaches them within its joint limits "
        f"(grid: {n_grid - ex.unreachable['grid'][0]} of {n_grid}, held-out: "
        f"{n_held_out - ex.unreachable['held-out'][0]} of {n_held_out}; the others need joint 1 below -pi/2 "
        f"or joint 2 below -3pi/4 on the real robot, whose joint 1 is 0.1 rad off).",
        "Errors [mm]: the true robot at the nominal commands (before) and at the corrected commands (after) "
        "minus the target; reduction = 1 - RMS after / RMS before.",
        "",
        "| way | points | axis | before max | before RMS | after max | after RMS | reduction | CRB RMS (truth) "
        "| CRB RMS (estimate) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        "| paper (Figs. 4-6, text) | 36 grid | x | ~10 (order 1e-2 m) | | ~1 (order 1e-3 m) | | 99.8 % | | |",
        "| paper (Figs. 4-6, text) | 36 grid | y | ~10 (order 1e-2 m) | | ~1 (order 1e-3 m) | | 99.8 % | | |",
    ]

    def rows(label: str, errs: dict[str, AxisErrors]) -> None:
        for name, e in errs.items():
            npts = len(e.before) if e.crb is None else len(ex.sets[name][0])
            for k, axis in enumerate("xy"):
                bmax, brms, amax, arms, red = e.row(k)
                crb = "" if e.crb is None else f"{1e3 * e.crb[k]:.3g}"
                crb_est = "" if e.crb_estimate is None else f"{1e3 * e.crb_estimate[k]:.3g}"
                lines.append(f"| {label} | {npts} {name} | {axis} | {1e3 * bmax:.4g} | {1e3 * brms:.4g} | "
                             f"{1e3 * amax:.3g} | {1e3 * arms:.3g} | {red:.4f} % | {crb} | {crb_est} |")

    rows("a. paper's method (1st-order Taylor, 4 params/axis, 1 pinv step, Newton-Raphson)", paper)
    rows("b. calib (complete model, iterative least squares, calib.compensate)", full)
    for sigma, (errs, _) in noisy.items():
        rows(f"c. calib, noise {sigma * 1e6:g} um ({len(seeds)} campaigns pooled)", errs)
    lines += [
        "",
        "Notes:",
        "- a: the paper's normal matrix C^T C is singular: " + " | ".join(paper_model.notes),
        "  So (C^T C)^-1 C^T (eq 44) does not exist; np.linalg.pinv (minimum norm) is used. Estimates: "
        f"eps_x = ({', '.join(f'{v:+.5g}' for v in paper_model.eps_x)}), "
        f"eps_y = ({', '.join(f'{v:+.5g}' for v in paper_model.eps_y)}) "
        "(Table 2: eps_x1 0.001, eps_y1 0.002, eps_theta1 0.1, eps_x2 0.005, eps_y2 0.003, eps_theta2 0.07; "
        "only eps_x1 + eps_x2 and eps_y1 + eps_y2 are determined, and eqs 45-46 use only those sums).",
        "  Its model also adds eps_x2, eps_y2 in base axes where the error frame of joint 2 turns with joint 1 "
        "(eq 12 vs eqs 38-39, 45-46), and the estimate is one linear step around zero errors of 0.1 rad: "
        "what is left is model error, not noise."
        + (f" Newton-Raphson did not converge for {paper_failed} target(s)." if paper_failed else ""),
        f"- b: calib.identify(components='xy', fix_base=True): {result.n_identifiable} identifiable parameters, "
        f"residual RMS {result.rms_before * 1e3:.4g} mm before, {result.rms_after:.3g} m after; the same exact "
        "dependency is reported by calib's identifiability analysis (identifiable set + 'absorbed by') instead of "
        "inverting a singular matrix; compensation = closed-loop IK on the calibrated URDF within the joint limits."
        + (f" {full_failed} target(s) not reached." if full_failed else ""),
        "- c: Cramer-Rao RMS per axis = sigma * sqrt(trace(J_t (J^T J)^+ J_t^T) / n_t), J = "
        "problem.full_jacobian(truth)[:, problem.solved] (x, y rows), J_t at the true robot's commands. "
        f"(rank at the truth, rank at the estimate) of J over the {len(ex.calib_solved)} solved columns = "
        f"{', '.join(map(str, ex.ranks))}. The simulated robot's axes are exactly parallel (Table 2 has only Tx, "
        "Ty, Rz errors), so at the truth J has extra exact dependencies. Where the estimate's rank is the "
        "truth's, what noise alone would separate (the tilts) was held at nominal (the gauge's F-test) and the "
        "error meets the bound; a larger rank at the estimate means the solver fitted noise along weakly "
        "determined directions, and the last column, the bound with J at the estimate, accounts for that.",
        "- the paper's 99.8 % against its own text: 1e-2 m -> 1e-3 m is a 90 % reduction; "
        "99.8 % of the 88 mm RMS before would leave ~0.18 mm.",
    ]
    return {
        "paper": paper,
        "paper_model": paper_model,
        "full": full,
        "result": result,
        "noisy": {s: e for s, (e, _) in noisy.items()},
        "failed": {"paper": paper_failed, "full": full_failed, **{s: f for s, (_, f) in noisy.items()}},
        "experiment": ex,
        "report": "\n".join(lines),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--small", action="store_true", help="reduced grid (4x4x1), 40 held-out points, 3 noisy runs")
    p.add_argument("--out", help="also write the table to this Markdown file")
    args = p.parse_args(argv)
    out = run(small=args.small)
    print(out["report"])
    if args.out:
        try:
            Path(args.out).write_text(out["report"] + "\n")
        except OSError as e:
            print(f"error: cannot write {args.out}: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
