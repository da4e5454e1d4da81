"""What changed, when a check says a calibration no longer holds: the single parameters whose refit
explains the check best.

For every parameter of the calibration's model but the instrument frame (each joint's error frame
components, its zero offset among them; the tool; the joint-space terms), the check's residual is
fitted again by that parameter alone, the instrument frame with it (linearised at the calibration:
``min |e + A dv + J_c d|``, ``A`` the fitted frame's twist columns), and its RMS after is what that one
change would leave. A parameter whose effect the instrument frame already has (the first joint's
offset when the frame is fitted again) explains nothing and is left out. Best first; the offset is
the change of the parameter [rad or m] that explains the check.

Parameters the check cannot tell apart come together: near-aliases at the calibrated geometry (a
UR's wrist_2 offset and wrist_3's tilt about the same axis), or a few poses that a translation of the
next frame fits as well. Refits whose squared residual exceeds the best one's by less than
:data:`TIE` residual variances (a chi-square with one degree of freedom at the verdict's confidence)
explain the check equally well; among them a joint's zero offset comes first (what re-homing, an
encoder or a collision changes), then the best.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Suspects listed, best first.
SUSPECTS = 5
#: A parameter whose column the instrument frame spans to this relative residual is the frame's.
SPANNED = 1e-9
#: Refits within this many residual variances of the best are ties (chi-square(1) at 0.999).
TIE = 10.83


@dataclass(frozen=True)
class Suspect:
    """One single-parameter refit: the parameter (``joint.rz``, ``tool.x``, ``joint.compliance``), the
    joint (or ``tool``) it belongs to, whether it is that joint's zero offset, the change that explains
    the check [``unit``] and the RMS of the 3-D error that would be left [m]."""

    joint: str
    parameter: str
    offset: float
    unit: str
    rms_after: float
    zero_offset: bool = False

    def to_dict(self) -> dict:
        return {"joint": self.joint, "parameter": self.parameter, "offset": self.offset, "unit": self.unit,
                "rms_after": self.rms_after, "zero_offset": self.zero_offset}


def single_parameter_refits(e: np.ndarray, J: np.ndarray, A: np.ndarray, pose: np.ndarray, names,
                            markers_seen: np.ndarray, variance: float, zero_offsets=frozenset(),
                            n: int = SUSPECTS) -> list[Suspect]:
    """The ``n`` parameters of ``names`` (the columns of ``J``, M x P) whose single refit with the
    instrument frame (``A``, M x 6G; empty with the calibration's frame) leaves the least RMS of the
    check's residual ``e`` (M rows; per row its ``pose``; per pose the markers seen), ties within
    :data:`TIE` times ``variance`` (a residual row's [m^2]) zero offsets first."""
    Qa = np.linalg.qr(A)[0][:, : np.linalg.matrix_rank(A)] if A.shape[1] else np.zeros((len(e), 0))
    e_perp = e - Qa @ (Qa.T @ e)
    out = []
    for c, name in enumerate(names):
        owner, _, comp = name.partition(".")
        if owner == "base":
            continue
        b = J[:, c]
        b_perp = b - Qa @ (Qa.T @ b)
        norm = float(b_perp @ b_perp)
        if norm <= (SPANNED * float(np.linalg.norm(b))) ** 2 or norm == 0.0:
            continue
        d = -float(b_perp @ e_perp) / norm
        left = e_perp + d * b_perp
        per_pose = np.bincount(pose, weights=left**2, minlength=len(markers_seen)) / markers_seen
        out.append((float(left @ left), Suspect("tool" if owner.startswith(("tool", "marker")) else owner, name, d,
                                                _unit(comp), float(np.sqrt(np.mean(per_pose))), name in zero_offsets)))
    if not out:
        return []
    best = min(ssr for ssr, _ in out)
    out.sort(key=lambda t: (t[0] > best + TIE * variance, not t[1].zero_offset, t[0]))
    return [s for _, s in out[:n]]


def _unit(component: str) -> str:
    if component == "compliance":
        return "rad/(N m)"
    return "rad" if component.startswith(("r", "sin", "cos")) else "m"
