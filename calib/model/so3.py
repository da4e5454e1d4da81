"""Rotations in batches: Pinocchio's SO(3) log and its Jacobian on N rotations at once, and the small
products the kinematics pass needs (a stack of matrices times one, cross products, skew matrices)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

# -- SO(3) log and its Jacobian, batched --------------------------------------------------------
# Pinocchio's log3 and Jlog3 (pinocchio/src/spatial/log.hxx, pin 3.x/4.x) evaluated on N rotations
# at once with the same formulas, branches and thresholds; the near-pi branch (rotation errors of
# almost half a turn) is left to Pinocchio itself, pose by pose.
_EPS = np.finfo(float).eps
_PREC2 = _EPS ** (1.0 / 3.0)  # TaylorSeriesExpansion<double>::precision<2>()
_PREC3 = _EPS ** (1.0 / 4.0)  # TaylorSeriesExpansion<double>::precision<3>()


def _log3(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``pin.log3`` of each rotation of R (N x 3 x 3): (log (N x 3), theta (N,), near_pi mask (N,))."""
    # renormalize_rotation_matrix
    c0 = R[:, :, 0] / np.sqrt(np.einsum("ni,ni->n", R[:, :, 0], R[:, :, 0]))[:, None]
    c1 = R[:, :, 1] / np.sqrt(np.einsum("ni,ni->n", R[:, :, 1], R[:, :, 1]))[:, None]
    c2 = _cross(c0, c1)
    c0 = _cross(c1, c2)
    tr = c0[:, 0] + c1[:, 1] + c2[:, 2]
    cos_value = (tr - 1.0) / 2.0
    acos_expansion = np.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
    with np.errstate(invalid="ignore"):
        theta = np.where(
            tr <= 3.0 - _PREC2,
            np.where(tr >= -1.0 + _PREC2, np.arccos(np.clip(cos_value, -1.0, 1.0)), np.pi - acos_expansion),
            acos_expansion,
        )
    antisym = 0.5 * np.stack([c1[:, 2] - c2[:, 1], c2[:, 0] - c0[:, 2], c0[:, 1] - c1[:, 0]], axis=1)
    n2 = np.einsum("ni,ni->n", antisym, antisym)
    small = theta < _PREC2
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(small, 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0, theta / np.sin(theta))
    return t[:, None] * antisym, theta, cos_value < -1.0 + _PREC2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two N x 3 stacks, with its arithmetic (same products and differences, so the
    same bits) without its per-call axis handling, which dominated the small stacks of pose data."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def rotation_errors(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """``log3(R_pred R_meas^T)`` per pose (N x 3) [rad], the rotation error in instrument axes."""
    E = np.matmul(R_pred, np.swapaxes(R_meas, -1, -2))
    return _near_pi_logs(E, *_log3(E))


def rotation_error_jacobians(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """d log3(R_pred R_meas^T) / d omega for a left (instrument-axes) perturbation of R_pred:
    ``Jlog3(E) E^T`` with E = R_pred R_meas^T (N x 3 x 3)."""
    E = np.matmul(R_pred, np.swapaxes(R_meas, -1, -2))
    return _jacobians(E, *_log3(E))


def rotation_errors_and_jacobians(R_pred: np.ndarray, R_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rotation_errors` and :func:`rotation_error_jacobians` from one product and one log."""
    E = np.matmul(R_pred, np.swapaxes(R_meas, -1, -2))
    w, theta, near_pi = _log3(E)
    J = _jacobians(E, w, theta, near_pi)  # before the near-pi logs replace rows of w
    return _near_pi_logs(E, w, theta, near_pi), J


def _near_pi_logs(E: np.ndarray, w: np.ndarray, theta: np.ndarray, near_pi: np.ndarray) -> np.ndarray:
    """``w`` (the batched logs of E) with the near-pi ones taken from Pinocchio, pose by pose."""
    for i in np.flatnonzero(near_pi):
        w[i] = pin.log3(E[i])
    return w


def _jacobians(E: np.ndarray, w: np.ndarray, theta: np.ndarray, near_pi: np.ndarray) -> np.ndarray:
    """``Jlog3(E) E^T`` per pose from the batched log of E (:func:`_log3`)."""
    st, ct = np.sin(theta), np.cos(theta)
    small = theta < _PREC3
    with np.errstate(invalid="ignore", divide="ignore"):
        st_1mct = st / (1.0 - ct)
        alpha = np.where(small, 1.0 / 12.0 + theta * theta / 720.0, 1.0 / (theta * theta) - st_1mct / (2.0 * theta))
        diag = np.where(small, 0.5 * (2.0 - theta * theta / 6.0), 0.5 * (theta * st_1mct))
    Jlog = alpha[:, None, None] * (w[:, :, None] * w[:, None, :])
    Jlog[:, [0, 1, 2], [0, 1, 2]] += diag[:, None]
    h = 0.5 * w
    Jlog[:, 0, 1] -= h[:, 2]
    Jlog[:, 0, 2] += h[:, 1]
    Jlog[:, 1, 0] += h[:, 2]
    Jlog[:, 1, 2] -= h[:, 0]
    Jlog[:, 2, 0] -= h[:, 1]
    Jlog[:, 2, 1] += h[:, 0]
    for i in np.flatnonzero(near_pi):
        Jlog[i] = pin.Jlog3(E[i])
    return np.matmul(Jlog, np.swapaxes(E, -1, -2))


def rmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for a stack of matrices A (..., m, n) and one matrix B (n, k), as one 2-D product."""
    return (A.reshape(-1, A.shape[-1]) @ B).reshape(A.shape[:-1] + (B.shape[-1],))


def cross_columns(d: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``d x X[:, :, c]`` for every column c: d (N, 3), X (N, 3, C) -> (N, 3, C)."""
    out = np.empty_like(X)
    d0, d1, d2 = d[:, 0, None], d[:, 1, None], d[:, 2, None]
    out[:, 0] = d1 * X[:, 2] - d2 * X[:, 1]
    out[:, 1] = d2 * X[:, 0] - d0 * X[:, 2]
    out[:, 2] = d0 * X[:, 1] - d1 * X[:, 0]
    return out


def skew(p: np.ndarray) -> np.ndarray:
    """Batch of skew matrices [p]x for p of shape (N, 3)."""
    S = np.zeros(p.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S
