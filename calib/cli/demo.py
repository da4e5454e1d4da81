"""``calib demo``: the main job end to end on the shipped SCARA, in one command.

It simulates the seed paper's campaign (Table 2 errors, the 6 x 6 grid, :data:`NOISE` of
laser-tracker noise), identifies it with every check of ``calib identify``, compensates
:data:`TARGETS` targets (where the nominal model puts the tool at random joint values, the
quill at the grid's height) and writes the report, all into one folder, atomically like every
calib output::

    calib-demo/
        scara_meas.npz          the simulated campaign (with its known truth, true_*)
        calibration/            calibrated.urdf, result.json, nominal.urdf
        targets.npz             the targets, instrument frame [m]
        commands.npz            the corrected joint commands
        report/                 report.html and its PNGs (needs the plot extra)

:func:`run_demo` returns the lines it prints: where each output went and the numbers to look at.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

#: Instrument noise of the demo campaign per axis [m] (a laser tracker: 10-30 um).
NOISE = 20e-6
#: Targets compensated.
TARGETS = 5


def run_demo(out: str | Path = "calib-demo", *, force: bool = False, seed: int = 0, report: bool = True) -> list[str]:
    """Simulate, identify, compensate and report the seed SCARA campaign into ``out``.

    Args:
        out: the output folder (replaced only with ``force``, and only when calib wrote it).
        seed: the simulation's random seed (noise, targets).
        report: write the report (needs matplotlib, the ``plot`` extra); without matplotlib it is
            left out and the lines say so.

    Returns:
        The lines to print: what was written where, the residuals before and after, the
        compensated targets' worst residual.

    Raises:
        OutputExistsError, OutputError: ``out`` exists (without ``force``) or is not calib's.
    """
    from .._util.output import check_replaceable, npz_mark, write_folder
    from .._util.text import length
    from ..calibration import load_calibration, save_calibration
    from ..compensation.correction import compensate, nominal_targets
    from ..data.npz import save_measurements
    from ..identification.checked import identify_checked
    from ..model.sampling import sample_joints
    from ..robot import load_robot
    from ..simulation.campaigns import simulate

    check_replaceable(out, force, folder=True, kind="demo")
    robot = load_robot(robot="scara")
    meas = simulate(robot, 36, errors="seed", grid=(6, 6, 1), noise=NOISE, seed=seed)
    result = identify_checked(robot, meas)
    lines: list[str] = []

    def write(tmp: Path) -> None:
        save_measurements(tmp / "scara_meas.npz", meas)
        save_calibration(tmp / "calibration", robot, result)
        cal = load_calibration(tmp / "calibration")
        qv = sample_joints(robot, TARGETS, np.random.default_rng(seed + 1))
        qv[:, robot.chain_names.index("joint3")] = float(np.mean(meas.q[:, robot.chain_names.index("joint3")]))
        targets = nominal_targets(cal, robot, robot.chain_names, qv)
        arrays = {"position": targets, "q": qv, "joint_names": np.array(robot.chain_names)}
        with open(tmp / "targets.npz", "wb") as f:
            np.savez(f, **arrays, **npz_mark(arrays, kind="targets"))
        res = compensate(cal, targets, q_seed=qv, joint_names=robot.chain_names, nominal=robot)
        res.save(tmp / "commands.npz")
        lines.append(f"compensated {len(res)} targets: {int(np.sum(res.converged))} reached, largest residual "
                     f"{length(float(np.max(res.residual)))}")
        if report and importlib.util.find_spec("matplotlib") is not None:
            from ..report.page import write_report

            write_report(tmp / "report", tmp / "calibration", tmp / "scara_meas.npz")
        elif report:
            lines.append('report: left out (it needs matplotlib, the plot extra: pip install "calib[plot]", or -e '
                         '".[plot]" in a clone)')

    write_folder(out, write, force=force, kind="demo")
    o = Path(out)
    head = [
        f"simulated the seed SCARA campaign (Table 2 errors, 6 x 6 grid, noise {NOISE * 1e6:g} um), identified it: "
        f"RMS before {length(result.rms_before)}, after {length(result.rms_after)}",
        f"  campaign:       {o / 'scara_meas.npz'}",
        f"  calibration:    {o / 'calibration'}/ (calibrated.urdf, result.json, nominal.urdf)",
        f"  targets:        {o / 'targets.npz'}",
        f"  commands:       {o / 'commands.npz'}",
    ]
    if (o / "report" / "report.html").is_file():
        head.append(f"  report:         {o / 'report' / 'report.html'}")
    return head + lines + [f"  warning: {w}" for w in result.warnings]
