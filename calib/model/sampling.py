"""Joint values drawn for a robot: uniform within its limits, on a grid or in a narrow span, with
``<mimic>`` joints following their primaries.

Every sampler of calib draws in the box :func:`joint_box` gives: the simulated campaigns and the
generic campaign of the identifiability check (:func:`sample_joints`), the workspace a calibration
is used over (:func:`calib.model.jointterms.workspace_configurations`) and the planner's candidates
(:func:`calib.planning.design.sample_configurations`, within its constraints).
"""

from __future__ import annotations

import numpy as np

from ..exceptions import DataError
from ..robot import Robot


def joint_box(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper values [rad or m] of the chain's joints for drawing configurations: the URDF
    limits (+-pi for a continuous joint); a revolute joint whose URDF gives no usable range (a
    ``<limit>`` without bounds reads as 0, 0) turns over a whole turn, a prismatic one without an
    upper bound stays at its lower one."""
    lo, hi = robot.joint_limits(robot.chain_names)
    revolute = np.array([j.kind != "prismatic" for j in robot.chain])
    unusable = revolute & ~(np.isfinite(lo) & np.isfinite(hi) & (hi > lo))
    lo, hi = np.where(unusable, -np.pi, lo), np.where(unusable, np.pi, hi)
    return lo, np.where(np.isfinite(hi), hi, lo)


def sample_joints(
    robot: Robot,
    n: int,
    rng: np.random.Generator,
    grid: tuple[int, ...] | None = None,
    margin: float = 0.05,
    span: float | None = None,
) -> np.ndarray:
    """Joint values of the chain (n x n_chain) [rad or m]: uniform within the limits shrunk by
    ``margin`` of their range (:func:`joint_box`), or a full-range grid with ``grid[k]`` values of joint k (1 = mid).
    With ``span``, uniform within +-span [rad or m] of the middle of each joint's range (clipped to
    the limits): a narrow campaign, as when a marker or a board must stay visible.
    A ``<mimic>`` joint's column follows its primary (``multiplier * q_primary + offset``)."""
    lo, hi = joint_box(robot)
    if span is not None and grid is None:
        mid = (lo + hi) / 2
        return follow_mimics(robot, np.clip(mid + rng.uniform(-span, span, size=(n, len(lo))), lo, hi))
    if grid is not None:
        if len(grid) != len(lo):
            raise DataError(f"grid needs one count per chain joint ({len(lo)}), got {len(grid)}")
        axes = [
            np.linspace(a, b, c) if c > 1 else np.array([(a + b) / 2]) for a, b, c in zip(lo, hi, grid, strict=True)
        ]
        return follow_mimics(robot, np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(lo), -1).T)
    span = hi - lo
    return follow_mimics(robot, rng.uniform(lo + margin * span, hi - margin * span, size=(n, len(lo))))


def follow_mimics(robot: Robot, qv: np.ndarray) -> np.ndarray:
    """Chain joint values whose ``<mimic>`` columns follow their primaries (URDF coupling)."""
    if not robot.mimics:
        return qv
    names = robot.chain_names
    mimic = robot.mimic_values({n: qv[:, c] for c, n in enumerate(names)}, len(qv))
    qv = qv.copy()
    for c, n in enumerate(names):
        if n in mimic:
            qv[:, c] = mimic[n]
    return qv
