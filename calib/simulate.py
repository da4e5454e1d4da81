"""Synthetic campaigns with a known truth (the seed paper's "hypothetical experimental data")."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errormodel import KinematicEvaluator, ParameterLayout
from .exceptions import DataError
from .measurements import Measurements
from .robot import Robot

#: The seed paper's Table 2 (SCARA): T_err = Tx(ex) Ty(ey) Rz(etheta) on joints 1 and 2 [m, rad].
SEED_TABLE2 = {"joint1": (0.001, 0.002, 0.1), "joint2": (0.005, 0.003, 0.07)}


def seed_errors(robot: Robot) -> np.ndarray:
    """Full parameter vector of the seed paper's Table 2 errors (SCARA only), instrument = base.

    The paper's error frame ``T_err = Tx(ex) Ty(ey) Rz(etheta)`` sits before the joint rotation,
    exactly where calib's right-multiplied joint error frame sits; its twist is ``log6(T_err)``.

    Raises:
        DataError: the robot does not have the SCARA's joints ``joint1`` and ``joint2``.
    """
    lay = ParameterLayout.for_robot(robot)
    names = robot.chain_names
    if not all(n in names for n in SEED_TABLE2):
        raise DataError("--errors seed is the seed paper's SCARA (joints joint1, joint2); use --errors random")
    x = np.zeros(lay.size)
    for jn, (ex, ey, et) in SEED_TABLE2.items():
        T = pin.SE3(np.eye(3), np.array([ex, ey, 0.0])) * pin.SE3(pin.rpy.rpyToMatrix(0, 0, et), np.zeros(3))
        x[lay.joint_slice(names.index(jn))] = pin.log6(T).vector
    return x


def random_errors(
    robot: Robot,
    rng: np.random.Generator,
    translation: float = 1e-3,
    rotation: float = 1e-3,
    tool_offset: float = 0.05,
) -> np.ndarray:
    """Random joint errors (normal, std ``translation`` [m] and ``rotation`` [rad] per component)
    and a random measured point within ``tool_offset`` [m] of the tool link origin."""
    lay = ParameterLayout.for_robot(robot)
    x = np.zeros(lay.size)
    for k in range(lay.n_joints):
        s = lay.joint_slice(k)
        x[s] = np.concatenate([translation * rng.standard_normal(3), rotation * rng.standard_normal(3)])
    x[lay.tool_slice()] = tool_offset * rng.uniform(-1, 1, 3)
    return x


def random_instrument(rng: np.random.Generator, distance: float = 2.0) -> pin.SE3:
    """An instrument frame ``distance`` metres away from the base, arbitrarily rotated."""
    R = pin.exp3(rng.uniform(-np.pi, np.pi) * _unit(rng.standard_normal(3)))
    return pin.SE3(R, distance * _unit(rng.standard_normal(3)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def sample_joints(
    robot: Robot,
    n: int,
    rng: np.random.Generator,
    grid: tuple[int, ...] | None = None,
    margin: float = 0.05,
) -> np.ndarray:
    """Joint values of the chain (n x n_chain) [rad or m]: uniform within the limits shrunk by
    ``margin`` of their range, or a full-range grid with ``grid[k]`` values of joint k (1 = mid).
    A ``<mimic>`` joint's column follows its primary (``multiplier * q_primary + offset``)."""
    lo, hi = robot.joint_limits(robot.chain_names)
    if grid is not None:
        if len(grid) != len(lo):
            raise DataError(f"grid needs one count per chain joint ({len(lo)}), got {len(grid)}")
        axes = [
            np.linspace(a, b, c) if c > 1 else np.array([(a + b) / 2]) for a, b, c in zip(lo, hi, grid, strict=True)
        ]
        return _follow_mimics(robot, np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(lo), -1).T)
    span = hi - lo
    return _follow_mimics(robot, rng.uniform(lo + margin * span, hi - margin * span, size=(n, len(lo))))


def _follow_mimics(robot: Robot, qv: np.ndarray) -> np.ndarray:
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


def simulate(
    robot: Robot,
    n_poses: int = 50,
    *,
    errors: str | np.ndarray = "random",
    noise: float = 0.0,
    seed: int = 0,
    grid: tuple[int, ...] | None = None,
    instrument_T_base: pin.SE3 | None = None,
) -> Measurements:
    """A campaign measured on a simulated real robot with known errors.

    Args:
        robot: the nominal robot.
        n_poses: number of random configurations (ignored with ``grid``).
        errors: ``"seed"`` (the paper's Table 2, SCARA, instrument = base), ``"random"`` (1 mm /
            1 mrad per component, instrument 2 m away and rotated), or a full parameter vector.
        noise: standard deviation of the instrument per axis [m].
        seed: random seed (configurations, errors, noise).
        grid: per-joint counts of a full-range grid instead of random configurations.
        instrument_T_base: the instrument's pose (default: identity for ``"seed"``, random else).

    Returns:
        Measurements with ``position`` and the truth in ``extras``: ``true_parameters`` (full
        vector), ``true_parameter_names``, ``true_instrument_T_base`` (4 x 4), ``noise``, ``seed``.
    """
    if n_poses < 1 and grid is None:
        raise DataError(f"the number of poses must be positive, got {n_poses}")
    if noise < 0:
        raise DataError(f"noise must be >= 0, got {noise}")
    rng = np.random.default_rng(seed)
    if isinstance(errors, str):
        if errors == "seed":
            x = seed_errors(robot)
            T = instrument_T_base or pin.SE3.Identity()
        elif errors == "random":
            x = random_errors(robot, rng)
            T = instrument_T_base or random_instrument(rng)
        else:
            raise DataError(f"errors must be 'seed' or 'random', got {errors!r}")
    else:
        x = np.asarray(errors, dtype=float)
        T = instrument_T_base or pin.SE3.Identity()
    qv = sample_joints(robot, n_poses, rng, grid)
    ev = KinematicEvaluator(robot)
    ev.set_parameters(x, T)
    p = ev.positions(robot.configurations(robot.chain_names, qv))
    p = p + noise * rng.standard_normal(p.shape)
    return Measurements(
        q=qv,
        joint_names=tuple(robot.chain_names),
        position=p,
        extras={
            "true_parameters": x,
            "true_parameter_names": np.array(ev.layout.names, dtype=str),
            "true_instrument_T_base": T.homogeneous,
            "noise": np.array(float(noise)),
            "seed": np.array(int(seed)),
        },
    )
