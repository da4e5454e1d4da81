"""The summary ``calib verify`` prints: the error, what the calibration promised, the verdict and why,
what changed, and the check poses outside what the calibration saw."""

from __future__ import annotations

from .._util.text import length
from .suspects import Suspect


def verification_summary(v, source: str) -> str:
    """The text of a :class:`calib.verification.check.Verification` of the calibration ``source``."""
    frame = ("the instrument frame fitted on them" + ("" if len(v.sessions) == 1 else
                                                       f", one per session ({len(v.sessions)})")
             if v.instrument_fitted else "in the calibration's instrument frame (--same-instrument)")
    e = v.expected
    lines = [f"{v.n_poses} check poses of the calibration {source}, {frame}:",
             f"  error RMS {length(v.rms)} (max {length(v.max)}); the calibration promised {length(e.rms)} here "
             f"(noise {length(e.noise)}, prediction std {length(e.prediction)}, model error {length(e.model_error)})"]
    if v.rotation_rms is not None:
        promised = ("" if v.expected_rotation_rms is None else
                    f" (angular noise {1e3 * v.expected_rotation_rms:.4g} mrad)")
        lines.append(f"  orientation error RMS {1e3 * v.rotation_rms:.4g} mrad{promised}")
    lines.append(f"  test: chi-square {v.statistic:.4g} on {v.dof} degrees of freedom, p = {v.p_value:.3g} "
                 f"(changed below {v.alpha:g})")
    if v.holds:
        lines.append("verdict: holds -- the check's error is what the calibration promised")
    else:
        lines.append(f"verdict: changed -- the check's error is {v.rms / e.rms:.3g} times what the calibration "
                     f"promised, and that large by chance with probability {v.p_value:.2g}")
        if v.suspects:
            lines.append("  what explains it best, one parameter refitted with the instrument frame:")
            lines += [f"    {_suspect(s)}" for s in v.suspects]
            best = v.suspects[0]
            if best.rms_after <= 1.1 * e.rms:
                lines.append(f"  {best.parameter} alone brings the check back to what the calibration promised: "
                             f"a change of that joint since the calibration (recalibrate, or correct its offset)")
            else:
                lines.append("  no single parameter brings the check back to what the calibration promised: more "
                             "than one thing changed (a collision, a re-mounted tool, another robot?): recalibrate")
    lines += _outside(v)
    return "\n".join(lines)


def _suspect(s: Suspect) -> str:
    what = " (zero offset)" if s.zero_offset else ""
    value = f"{1e3 * s.offset:+.4g} mrad" if s.unit == "rad" else f"{1e3 * s.offset:+.4g} mm" if s.unit == "m" else \
        f"{s.offset:+.4g} {s.unit}"
    return f"{s.parameter}{what}: {value}, RMS after {length(s.rms_after)}"


def _outside(v) -> list[str]:
    """The check poses outside the calibrated joint ranges or payloads, counted and named."""
    if not v.outside:
        return []
    poses = sorted({o["pose"] for o in v.outside})
    by = {}
    for o in v.outside:
        by.setdefault(o.get("joint", "payload mass"), []).append(o["pose"])
    named = "; ".join(f"{k} at pose{'s' if len(p) > 1 else ''} {', '.join(map(str, p[:8]))}"
                      + (f" (+{len(p) - 8})" if len(p) > 8 else "") for k, p in by.items())
    return [f"note: {len(poses)} of {v.n_poses} check poses are outside what the calibration measured ({named}): "
            "there it predicts by extrapolation"]
