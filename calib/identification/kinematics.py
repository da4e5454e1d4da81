"""The shared kinematics pass of a campaign: every pose evaluated once, with its session's blocks.

Every session has its own instrument <- base transform (parameter block ``base@<s>``, around its own
registration ``session_base0[s]``) and, with ``tool_per_session``, its own tool block (docs/
error-model.md, "Sessions"); the robot's blocks are shared. The evaluator
(:class:`calib.model.evaluator.KinematicEvaluator`) knows one instrument frame and one tool: a session's
poses are evaluated with the session's blocks in the places of the first session's, and the
Jacobian columns the evaluator returns for those are moved to the session's own (the first
session's are zero on its rows).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model.evaluator import KinematicEvaluator


class CampaignKinematics:
    """The kinematics of a campaign's poses (Pinocchio configurations ``Q``, N x nq).

    Attributes:
        evaluator: the error model's kinematics.
        Q: the poses' configurations.
        session_index: per pose, its session (index among ``layout.sessions``; all 0 without).
        session_base0: per session, the registration its instrument twist is around (set by the
            problem's start, :mod:`calib.identification.start`).
    """

    def __init__(self, evaluator: KinematicEvaluator, Q: np.ndarray, session_index: np.ndarray,
                 tool_per_session: bool) -> None:
        self.evaluator = evaluator
        self.layout = evaluator.layout
        self.Q = Q
        self.session_index = session_index
        self.tool_per_session = tool_per_session
        self.session_base0: list[pin.SE3] = [pin.SE3.Identity()]

    def configurations(self, x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The configurations of the poses ``rows`` as the real robot had them (turned by the
        joint-space terms of ``x``, :mod:`calib.model.jointterms`) and the terms' features there (None
        without terms)."""
        terms = self.evaluator.terms
        if terms is None or not len(terms.joint):
            return self.Q[rows], None
        theta = x[self.layout.terms_indices()]
        if not np.any(theta):  # a geometric model: the joints as commanded
            return self.Q[rows], terms.phi[rows]
        return terms.shift(self.Q[rows], terms.deflections(theta, rows)), terms.phi[rows]

    def instrument_T_base(self, x: np.ndarray, s: int) -> pin.SE3:
        """Session ``s``'s instrument <- base transform at ``x`` (0: ``base.*``)."""
        return self.session_base0[s] * pin.exp6(x[self.layout.session_base(s)])

    def measure(self, x: np.ndarray, rows: np.ndarray, *, jacobian: bool = True, tangent: bool = False,
                joints: bool = True) -> tuple:
        """:meth:`calib.model.evaluator.KinematicEvaluator.measure` of the poses ``rows`` at ``x``:
        ``(p, R, Jp, Jr)`` (module docstring)."""
        lay = self.layout
        if len(lay.sessions) < 2:
            self.evaluator.set_parameters(x, self.session_base0[0])
            Q, phi = self.configurations(x, rows)
            return self.evaluator.measure(Q, tangent=tangent, jacobian=jacobian, joints=joints, phi=phi)
        rows = np.asarray(rows)
        sess = self.session_index[rows]
        N, K, P = len(rows), lay.n_markers, lay.size
        p = np.empty((N, K, 3))
        R = np.empty((N, 3, 3)) if lay.tool_rotation else None
        Jp = np.empty((N, K, 3, P)) if jacobian else None
        Jr = np.empty((N, 3, P)) if jacobian and lay.tool_rotation else None
        own_base, own_tool = lay.session_base(0), lay.session_tool(0)
        for s in np.unique(sess):
            at = np.flatnonzero(sess == s)
            base, tool = lay.session_base(s), lay.session_tool(s)
            xs = np.array(x, dtype=float, copy=True)
            xs[own_base], xs[own_tool] = x[base], x[tool]
            self.evaluator.set_parameters(xs, self.session_base0[s])
            Q, phi = self.configurations(x, rows[at])
            ps, Rs, Jps, Jrs = self.evaluator.measure(Q, tangent=tangent, jacobian=jacobian, joints=joints, phi=phi)
            p[at] = ps
            if R is not None:
                R[at] = Rs
            if not jacobian:
                continue
            for J in (Jps, Jrs):
                if J is None or s == 0:
                    continue
                J[..., base] = J[..., own_base]
                J[..., own_base] = 0.0
                if self.tool_per_session:
                    J[..., tool] = J[..., own_tool]
                    J[..., own_tool] = 0.0
            Jp[at] = Jps
            if Jr is not None:
                Jr[at] = Jrs
        return p, R, Jp, Jr
