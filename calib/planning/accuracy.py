"""Predicted accuracy of a campaign (Cramér–Rao), before anything is measured.

With white instrument noise of std ``sigma`` [m] per measured axis, an efficient estimator of the
complete error model identified from poses with (scaled) Jacobian ``J_D`` predicts the measured
point at an unseen configuration t with covariance

    Sigma_t = sigma^2 J_t (J_D^T J_D)^+ J_t^T,

``J_t`` the Jacobian there (:class:`calib.planning.design.DesignModel`). :func:`point_std` evaluates
``sqrt(trace Sigma_t)`` from the SVD of J_D: with ``J_D = U diag(s) V^T``, directions with
``s_i^2 > SINGULAR_TOL s_1^2`` are determined, and

    trace Sigma_t = sigma^2 sum_i |J_t v_i|^2 / s_i^2   (determined i),

infinite where ``J_t`` moves along an undetermined direction by more than :data:`NEEDED_TOL` of
its norm (the model is not determined there; a target that needs nothing the design misses is
predicted even by a design that does not determine the whole model).

:func:`predict_accuracy` reports, over a seeded sample of configurations, the RMS of that error and
its worst case: the error of the *measured point in the instrument frame* at unseen
configurations, the instrument <- base frame being identified from the same data (unless
``fix_base``): what a held-out check against the instrument measures, minus the noise of the
held-out measurement itself.

**Observability indices** of a design, from the singular values s_1 >= ... >= s_r of its scaled
Jacobian (N poses; zeros for directions it does not reach): ``d_optimality`` = (prod s_i)^(1/r) /
sqrt(N) (Borm & Menq's O1, the D-criterion per pose), ``condition_number`` = s_1 / s_r,
``min_singular_value`` = s_r (O3) and ``noise_amplification`` = s_r^2 / s_1 (Nahvi & Hollerbach's
O4), all in [m] (rotations times the reach).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import DataError
from ..robot import Robot
from .design import Constraints, DesignModel, Geometry, sample_configurations

#: A direction whose eigenvalue of J_D^T J_D is below this, relative to the largest (singular
#: value below 1e-7 of the largest), is not determined by the design.
SINGULAR_TOL = 1e-14
#: A target needs an undetermined direction when its Jacobian moves along it by more than this,
#: relative to the Jacobian's norm (round-off is 1e-15; a structural zero is exact).
NEEDED_TOL = 1e-6
#: Workspace configurations of a prediction.
WORKSPACE = 2000


@dataclass(frozen=True)
class Accuracy:
    """Predicted accuracy of a campaign over a set of configurations (module docstring).

    Attributes:
        rms: RMS over the configurations of the predicted position error [m].
        max: its largest value [m].
        point_std: per configuration, sqrt(trace) of the predicted covariance [m].
        workspace_q: the configurations (chain joint values [rad or m]).
        workspace_points: the measured point there, planning geometry, robot base frame [m].
        n_poses: poses of the campaign.
        noise: instrument std per measured axis [m].
        d_optimality, condition_number, min_singular_value, noise_amplification: observability
            indices of the scaled Jacobian ([m], rotations times the reach).
        log_det: log det(J^T J) of the scaled Jacobian (the D-criterion itself).
    """

    rms: float
    max: float
    point_std: np.ndarray
    workspace_q: np.ndarray
    workspace_points: np.ndarray
    n_poses: int
    noise: float
    d_optimality: float
    condition_number: float
    min_singular_value: float
    noise_amplification: float
    log_det: float

    def line(self) -> str:
        """One line: RMS, max [um], condition number, D-optimality."""
        return (f"{1e6 * self.rms:8.2f} um RMS {1e6 * self.max:8.2f} um max   cond {self.condition_number:9.3g}   "
                f"D-opt {self.d_optimality:9.3g}")


def point_std(A: np.ndarray, B: np.ndarray, noise: float) -> np.ndarray:
    """Predicted error sqrt(trace Sigma_t) [m] at each target (module docstring).

    Args:
        A: the design's stacked scaled Jacobian ((N k) x r), in the design basis.
        B: the targets' blocks (T x k x r), same basis.
        noise: instrument std per measured axis [m].

    Returns:
        T values [m]; inf where a target needs a direction the design does not determine.
    """
    r = B.shape[-1]
    if A.size == 0:
        return np.full(len(B), np.inf)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    s = np.concatenate([s, np.zeros(max(r - len(s), 0))])[:r]
    V = np.zeros((r, r))
    V[:, : len(Vt)] = Vt.T
    if len(Vt) < r:  # complete the basis: the directions A does not reach
        q, _ = np.linalg.qr(np.hstack([Vt.T, np.eye(r)]))
        V[:, len(Vt) :] = q[:, len(Vt) : r]
    det = s**2 > SINGULAR_TOL * s[0] ** 2 if s[0] > 0 else np.zeros(r, bool)
    C = B @ V  # T x k x r
    var = np.sum(C[..., det] ** 2 / s[det] ** 2, axis=(1, 2))
    norm = np.sqrt(np.sum(B**2, axis=(1, 2)))
    needs = np.sqrt(np.sum(C[..., ~det] ** 2, axis=(1, 2))) > NEEDED_TOL * np.maximum(norm, 1e-300)
    return np.where(needs, np.inf, noise * np.sqrt(var))


def indices(A: np.ndarray, n_poses: int, r: int) -> dict[str, float]:
    """Observability indices and log det of a stacked design Jacobian ((n_poses k) x r); the
    directions it does not reach count as zero singular values."""
    s = np.linalg.svd(A, compute_uv=False) if A.size else np.zeros(0)
    s = np.concatenate([s, np.zeros(max(r - len(s), 0))])[:r]
    n_poses = max(n_poses, 1)
    with np.errstate(divide="ignore"):
        log_s = np.log(s)
    return {
        "d_optimality": float(np.exp(log_s.mean()) / np.sqrt(n_poses)) if r else 0.0,
        "condition_number": float(s[0] / s[-1]) if r and s[-1] > 0 else float("inf"),
        "min_singular_value": float(s[-1]) if r else 0.0,
        "noise_amplification": float(s[-1] ** 2 / s[0]) if r and s[0] > 0 else 0.0,
        "log_det": float(2 * log_s.sum()),
    }


def accuracy(A: np.ndarray, n_poses: int, q: np.ndarray, B: np.ndarray, points: np.ndarray,
             noise: float) -> Accuracy:
    """The :class:`Accuracy` of a design with stacked Jacobian A ((n_poses k) x r) over the
    configurations q, whose blocks are B (T x k x r) and measured points ``points`` (T x 3) [m]."""
    std = point_std(A, B, noise)
    return Accuracy(
        rms=float(np.sqrt(np.mean(std**2))),
        max=float(np.max(std)),
        point_std=std,
        workspace_q=q,
        workspace_points=points,
        n_poses=n_poses,
        noise=float(noise),
        **indices(A, n_poses, B.shape[-1]),
    )


def check_noise(noise: float) -> float:
    """The noise as a float [m].

    Raises:
        DataError: not a positive finite number.
    """
    if not np.isfinite(noise) or noise <= 0:
        raise DataError(f"noise must be a positive std [m], got {noise}")
    return float(noise)


def predict_accuracy(
    robot: Robot,
    q: np.ndarray,
    noise: float,
    *,
    components: str = "xyz",
    fix_base: bool = False,
    tool_offset: np.ndarray | None = None,
    constraints: Constraints | None = None,
    workspace: int | np.ndarray = WORKSPACE,
    geometry: Geometry | None = None,
    seed: int = 0,
) -> Accuracy:
    """Predicted post-calibration error of a campaign measured at chain joint values ``q``.

    Args:
        robot: the nominal robot.
        q: the campaign's chain joint values (N x n_chain) [rad or m], columns in
            ``robot.chain_names`` order.
        noise: instrument std per measured axis [m] (laser tracker 10-30e-6, mocap 0.5-2e-3).
        components, fix_base, tool_offset, geometry: as for :class:`calib.planning.design.DesignModel`.
        constraints: where the workspace sample is drawn (default: the joint limits).
        workspace: number of random workspace configurations, or the configurations themselves.
        seed: seed of the workspace sample (``seed + 1``) and of the rank test.

    Returns:
        The :class:`Accuracy` over the workspace (errors in [m]); inf where the poses do not
        determine what moves the point (:func:`point_std`).

    Raises:
        DataError: bad noise, constraints or shapes.
    """
    noise = check_noise(noise)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != len(robot.chain):
        raise DataError(f"q needs {len(robot.chain)} columns ({', '.join(robot.chain_names)}), got {q.shape[1]}")
    if not np.all(np.isfinite(q)):
        i = int(np.argwhere(~np.isfinite(q))[0][0])
        raise DataError(f"q contains NaN or inf (pose {i + 1}, index {i})")
    wq = (sample_configurations(robot, int(workspace), constraints, seed + 1, tool_offset)
          if np.ndim(workspace) == 0 else np.atleast_2d(np.asarray(workspace, dtype=float)))
    model = DesignModel(robot, np.vstack([wq, q]), components=components, fix_base=fix_base,
                        tool_offset=tool_offset, geometry=geometry, seed=seed)
    blocks = model.sample_blocks()
    A = blocks[len(wq):].reshape(-1, model.r)
    return accuracy(A, len(q), wq, blocks[: len(wq)], model.points(wq), noise)
