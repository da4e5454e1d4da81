"""The calibration's own model at the check poses: the predicted points (and, for pose data, the
measured frame's rotations) in the instrument frame of the calibration, and their Jacobian over the
calibration's parameters, joint-space terms and payloads included.

A calibration with joint-space terms predicts with the model's own geometry (``result.values``) and the
joints turned by the terms' deflections at the check's payloads, in its own instrument frame
(``instrument_T_base_with_terms``), as :meth:`calib.Calibration.measure` does; a session of the check named
like a session of the calibration is predicted with that session's frame and, with ``tool_per_session``,
its own tool (else the first session's). The Jacobian comes from the identification's evaluator
(:class:`calib.model.evaluator.KinematicEvaluator`: Pinocchio's kinematic regressor, the terms' columns
the joints' own-axis columns times their features).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.evaluator import KinematicEvaluator
from ..model.jointterms import GRAVITY, KINDS, JointTerms, check_payload
from ..model.layout import ParameterLayout


@dataclass
class Predicted:
    """The calibration's model at the check poses.

    Attributes:
        points: N x K x 3 predicted markers [m], each pose in its calibration session's instrument frame.
        rotations: N x 3 x 3 predicted rotations of the measured frame (pose data), else None.
        jacobian: N x 3K x P: d points / d parameters (markers' rows, x y z each) [m per unit].
        names: the P parameters' names (``result.parameters``' and ``result.joint_terms``' with the
            check session's ``@session`` left out: the columns of the session a pose is predicted in).
        session_of: per pose, the index of the calibration session it was predicted in (0: the first).
    """

    points: np.ndarray
    rotations: np.ndarray | None
    jacobian: np.ndarray
    names: tuple[str, ...]
    session_of: np.ndarray


def predict(calibration, nominal, joint_names, q: np.ndarray, groups: list[tuple[int, np.ndarray]],
            payload=None) -> Predicted:
    """The model of ``calibration`` (a :class:`calib.Calibration`; ``nominal`` its nominal robot) at joint
    values ``q`` (N x len(joint_names)) carrying ``payload`` (None, a mass, (mass, x, y, z) or N x 4).

    Args:
        groups: ``(calibration session index, poses)`` pairs partitioning the poses: each group is
            predicted in that session's instrument frame (with its own tool, if it had one).
    """
    r = calibration.result
    q = np.atleast_2d(np.asarray(q, dtype=float))
    Q = nominal.configurations(joint_names, q)
    terms = _terms(nominal, r, Q, check_payload(payload, len(q)))
    lay = ParameterLayout.for_robot(nominal, r.measurement == "pose", r.n_markers,
                                    terms=() if terms is None else terms.spec)
    ev = KinematicEvaluator(nominal, lay.tool_rotation, lay.n_markers, terms=terms)
    value = {p.name: p.value for p in r.parameters} | {f"{t['joint']}.{t['term']}": t["value"] for t in r.joint_terms}
    n, K = len(q), lay.n_markers
    points = np.empty((n, K, 3))
    rotations = np.empty((n, 3, 3)) if lay.tool_rotation else None
    jacobian = np.empty((n, 3 * K, lay.size))
    session_of = np.zeros(n, int)
    sessions = [s["name"] for s in r.sessions or []]
    for s, rows in groups:
        own = f"@{sessions[s]}" if s > 0 and r.tool_per_session else ""
        x = np.array([0.0 if name.startswith("base.") else _value(value, name, own) for name in lay.names])
        ev.set_parameters(x, r.instrument_T_base_se3(sessions[s] if sessions else None, terms=True))
        Qs = Q[rows]
        phi = None
        if terms is not None:
            phi = terms.phi[rows]
            theta = x[lay.terms_indices()]
            Qs = terms.shift(Qs, terms.deflections(theta, np.asarray(rows)))
        p, R, Jp, _ = ev.measure(Qs, phi=phi)
        points[rows] = p
        if rotations is not None:
            rotations[rows] = R
        jacobian[rows] = Jp.reshape(len(rows), 3 * K, lay.size)
        session_of[rows] = s
    return Predicted(points, rotations, jacobian, lay.names, session_of)


def _value(value: dict, name: str, own: str) -> float:
    """A parameter's value, of the session's own tool (``tool@<s>.x`` ...) when it had one."""
    owner, _, comp = name.partition(".")
    return value.get(f"{owner}{own}.{comp}", value[name]) if own and owner.startswith(("tool", "marker")) else \
        value[name]


def _terms(nominal, result, Q: np.ndarray, payload: np.ndarray) -> JointTerms | None:
    """The calibration's joint-space terms at the configurations ``Q`` carrying ``payload`` (N x 4),
    in ``result.joint_terms``' order (the terms the fit freed), or None without terms."""
    if not result.joint_terms:
        return None
    kinds = tuple(k for k, names in KINDS.items() if any(t["term"] in names for t in result.joint_terms))
    every = JointTerms.for_campaign(nominal, Q, kinds, payload, result.gravity or GRAVITY)
    where = {(every.joint_names[k], t): i for i, (k, t) in enumerate(zip(every.joint.tolist(), every.term,
                                                                         strict=True))}
    pick = np.array([where[(t["joint"], t["term"])] for t in result.joint_terms], int)
    return JointTerms(kinds, every.joint[pick], tuple(every.term[i] for i in pick), every.phi[:, pick], every.axis,
                      every.q_index, every.joint_names)
