"""Where the identification starts: each parameter block's initial value, in closed form.

- ``tool``: the measured point at the given offset (every marker), else the tool link's origin; for
  pose data the measured frame's orientation on the tool link by the chordal mean of the measured
  against the predicted orientations (per session with ``tool_per_session``, else one for all);
- ``base`` (every session's instrument frame): given, the identity (``fix_base``; fixed-point data,
  which have no instrument), or the closed-form rigid registration (Kabsch) of the nominal model's
  points to the measured ones, per session; the instrument twists ``base@<s>`` are then zero
  around it;
- ``joints``: zero (the URDF);
- ``points``: each fixed point at the mean of the nominal model's points of its poses.

A linearised solver started at the identity does not converge when the instrument is metres away
and arbitrarily rotated; from these starts it is in the basin of the solution.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model.layout import POINTS, TOOL
from ..model.registration import kabsch


def tool_rotation(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """The measured frame's orientation on the tool link in closed form (chordal mean): log3 of the
    rotation R_t maximising sum_i tr(R_t^T R_pred_i^T R_meas_i), R_pred the frames predicted with
    no tool rotation (N x 3 x 3)."""
    U, _, Vt = np.linalg.svd(np.einsum("nba,nbc->ac", R_pred, R_meas))
    return pin.log3(U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt)


def initial_parameters(kin, layout, markers: np.ndarray, seen: np.ndarray, mask: np.ndarray,
                       R_meas: np.ndarray | None, tool_offset, instrument_T_base, fix_base: bool,
                       point_columns: np.ndarray | None) -> np.ndarray:
    """The full initial parameter vector ``x0``; sets ``kin.session_base0`` (the registrations).

    Args:
        kin: the campaign's kinematics (:class:`calib.identification.kinematics.CampaignKinematics`).
        layout: the parameter layout.
        markers: N x K x 3 measured markers (instrument frame [m]).
        seen: N x K, the markers seen.
        mask: the measured axes.
        R_meas: N x 3 x 3 measured orientations (pose data), else None.
        tool_offset: initial measured point in the tool link frame [m], or None.
        instrument_T_base: a given (or, with ``fix_base``, known) instrument <- base transform.
        fix_base: the instrument frame is known (default identity).
        point_columns: fixed-point data: per pose, the column of its fixed point's first coordinate.
    """
    x0 = np.zeros(layout.size)
    if tool_offset is not None:
        for m in range(layout.n_markers):
            x0[layout.marker_slice(m)] = np.asarray(tool_offset, dtype=float)
    ev = kin.evaluator
    ev.set_parameters(x0, pin.SE3.Identity())
    if instrument_T_base is not None:
        T = instrument_T_base
        kin.session_base0 = [pin.SE3(T) if isinstance(T, pin.SE3) else pin.SE3(np.asarray(T, dtype=float))]
    elif fix_base:
        kin.session_base0 = [pin.SE3.Identity()]
    else:
        p_base = ev.measure(kin.Q, jacobian=False)[0]
        kin.session_base0 = [kabsch(p_base[ok], markers[ok], mask) for ok in
                             (seen & (kin.session_index == s)[:, None] for s in range(max(len(layout.sessions), 1)))]
    if len(layout.sessions) > 1:
        _start_session_tools(kin, layout, x0, R_meas)
    elif R_meas is not None:
        ev.set_parameters(x0, kin.session_base0[0])
        R_pred = ev.measure(kin.Q, jacobian=False)[1]
        x0[layout.tool_rotation_slice()] = tool_rotation(R_pred, R_meas)
    if layout.of_kind(POINTS):
        p_base = ev.measure(kin.Q, jacobian=False)[0][:, 0]
        for c in np.unique(point_columns):
            x0[c : c + 3] = p_base[point_columns == c].mean(axis=0)
    return x0


def _start_session_tools(kin, layout, x0: np.ndarray, R_meas: np.ndarray | None) -> None:
    """Initial tool parameters of every session: the first session's; for pose data the measured
    frame's orientation on the tool link by the chordal mean of each session's (one for all without
    ``tool_per_session``)."""
    for b in layout.of_kind(TOOL)[1:]:
        x0[b.indices] = x0[layout.session_tool(0)]
    if R_meas is None:
        return
    R_pred = kin.measure(x0, np.arange(len(kin.Q)), jacobian=False)[1]
    groups = [kin.session_index == s for s in range(len(layout.sessions))] if kin.tool_per_session else \
        [np.ones(len(kin.Q), bool)]
    rot = layout.tool_rotation_slice()
    for s, at in enumerate(groups):
        x0[layout.session_tool(s)[rot.start - layout.tool_slice().start:][:3]] = tool_rotation(R_pred[at], R_meas[at])
