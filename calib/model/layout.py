"""The unknowns of an identification as parameter blocks, and the full parameter vector they make.

A *parameter block* is one kind of unknown (as Ceres' ParameterBlock): its place in the
full vector ``x``, names, units, its owner group, the measurement session it belongs to, and
whether the prior on joint errors applies. :class:`ParameterLayout` is the vector assembled from
the blocks, in this order (docs/error-model.md, "Parameters"):

- ``base``: the first session's instrument <- base twist ``base.tx .. base.rz`` (6);
- ``joints``: one error frame per moving joint of the chain, ``<joint>.tx .. <joint>.rz`` (6 each);
- ``tool``: the measured point ``tool.x .. tool.z`` [m], for pose data the measured frame's
  rotation vector on the tool link ``tool.rx .. tool.rz`` [rad], for K > 1 markers the offsets of
  markers 2..K ``marker2.x .. markerK.z`` [m];
- per session ``s`` beyond the first: its instrument twist ``base@s.*`` and, with
  ``tool_per_session``, a copy of every tool parameter ``tool@s.x ..`` (``marker2@s.x ..``);
- ``camera``: camera data with ``--refine-intrinsics``, the camera's intrinsics ``camera.fx ..
  camera.cy`` [px] and its distortion coefficients ``camera.k1 ..`` (dimensionless, :mod:`calib.model.camera`);
- ``points``: fixed-point data, the unknown fixed points ``point<id>.x .. point<id>.z`` [m] in the
  robot base frame;
- ``terms``: joint-space error terms (:mod:`calib.model.jointterms`), ``<joint>.compliance`` [rad/(N m)],
  ``<joint>.sin1 .. <joint>.cos2`` [rad], when the problem considers them.

Twists are Pinocchio ``Motion`` coordinates: linear part (tx, ty, tz) [m], then angular (rx, ry, rz)
[rad].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWIST_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
POINT_COMPONENTS = ("x", "y", "z")
#: Parameter groups that are not joints (no prior, no sanity bound on joint errors).
NON_JOINT_GROUPS = ("base", "tool", "points", "camera")
#: The kinds of parameter block.
INSTRUMENT, JOINTS, TOOL, POINTS, JOINT_TERMS = "instrument", "joints", "tool", "points", "terms"
INTRINSICS = "intrinsics"


@dataclass(frozen=True)
class ParameterBlock:
    """One kind of unknown and its place in the full parameter vector.

    Attributes:
        kind: :data:`INSTRUMENT`, :data:`JOINTS`, :data:`TOOL`, :data:`INTRINSICS`, :data:`POINTS` or
            :data:`JOINT_TERMS`.
        start: index of its first parameter in ``x``.
        names, units, groups: per parameter (units ``"m"``, ``"rad"``, or a joint term's; the group is
            ``"base"``, the joint's name (its error frame and its terms), ``"tool"`` or ``"points"``).
        session: the measurement session it belongs to (0 for the first, and for the robot's own
            blocks).
    """

    kind: str
    start: int
    names: tuple[str, ...]
    units: tuple[str, ...]
    groups: tuple[str, ...]
    session: int = 0

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def indices(self) -> np.ndarray:
        return np.arange(self.start, self.start + self.size)

    @property
    def prior(self) -> bool:
        """Whether the prior on joint errors (calib.identification.solver.fit) applies to it: the joint error frames
        and the joint-space terms (deflections of the joints)."""
        return self.kind in (JOINTS, JOINT_TERMS)


def _twist(owner: str, group: str) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    return (tuple(f"{owner}.{c}" for c in TWIST_COMPONENTS), tuple("rad" if c[0] == "r" else "m"
                                                                  for c in TWIST_COMPONENTS), (group,) * 6)


def _tool(suffix: str, tool_rotation: bool, n_markers: int) -> tuple[tuple[str, ...], ...]:
    names = [f"tool{suffix}.{c}" for c in POINT_COMPONENTS]
    units = ["m"] * 3
    if tool_rotation:
        names += [f"tool{suffix}.{c}" for c in ("rx", "ry", "rz")]
        units += ["rad"] * 3
    for k in range(2, n_markers + 1):
        names += [f"marker{k}{suffix}.{c}" for c in POINT_COMPONENTS]
        units += ["m"] * 3
    return tuple(names), tuple(units), ("tool",) * len(names)


@dataclass(frozen=True)
class ParameterLayout:
    """Names, units and groups of the full parameter vector, assembled from its blocks.

    Attributes:
        names: ``base.tx`` ... ``base.rz``, ``<joint>.tx`` ... ``<joint>.rz`` per chain joint, then
            ``tool.x``, ``tool.y``, ``tool.z``, ... (module docstring).
        units: ``"m"`` or ``"rad"`` per parameter.
        is_rotation: True for the rad parameters.
        group: ``"base"``, the joint name, ``"tool"``, or ``"points"``, per parameter.
        point_ids: for fixed-point data, the ids of the unknown fixed points.
        sessions: the measurement sessions' names (docs/error-model.md, "Sessions").
        blocks: the parameter blocks, in the order of ``x``.
        camera: camera data with refined intrinsics: their names (``fx``, ..., :mod:`calib.model.camera`).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    is_rotation: np.ndarray
    group: tuple[str, ...]
    n_joints: int
    tool_rotation: bool = False
    n_markers: int = 1
    point_ids: tuple[int, ...] = ()
    sessions: tuple[str, ...] = ()
    tool_per_session: bool = False
    blocks: tuple[ParameterBlock, ...] = ()
    camera: tuple[str, ...] = ()

    @classmethod
    def for_robot(cls, robot, tool_rotation: bool = False, n_markers: int = 1,
                  point_ids: tuple[int, ...] = (), sessions: tuple[str, ...] = (),
                  tool_per_session: bool = False, terms: tuple[tuple[str, str, str], ...] = (),
                  camera: tuple[tuple[str, str], ...] = ()) -> ParameterLayout:
        """Layout for position data (default), pose data (``tool_rotation``), K markers,
        fixed-point data (``point_ids``: 3 coordinates per fixed point after the tool), several
        measurement ``sessions`` (an instrument frame, and with ``tool_per_session`` a tool, per
        session beyond the first), a camera's intrinsics (``camera``: ``(name, unit)`` each, after the
        tools) and joint-space ``terms`` (``(joint, term, unit)`` each, last)."""
        specs = [(INSTRUMENT, *_twist("base", "base"), 0)]
        joints = [_twist(name, name) for name in robot.chain_names]
        specs.append((JOINTS, *(tuple(v for j in joints for v in j[i]) for i in range(3)), 0))
        specs.append((TOOL, *_tool("", tool_rotation, n_markers), 0))
        for s, name in enumerate(sessions[1:], start=1):
            specs.append((INSTRUMENT, *_twist(f"base@{name}", "base"), s))
            if tool_per_session:
                specs.append((TOOL, *_tool(f"@{name}", tool_rotation, n_markers), s))
        if camera:
            specs.append((INTRINSICS, tuple(f"camera.{n}" for n, _ in camera), tuple(u for _, u in camera),
                          ("camera",) * len(camera), 0))
        if point_ids:
            specs.append((POINTS, tuple(f"point{i}.{c}" for i in point_ids for c in POINT_COMPONENTS),
                          ("m",) * 3 * len(point_ids), ("points",) * 3 * len(point_ids), 0))
        if terms:
            specs.append((JOINT_TERMS, tuple(f"{j}.{t}" for j, t, _ in terms), tuple(u for _, _, u in terms),
                          tuple(j for j, _, _ in terms), 0))
        blocks, start = [], 0
        for kind, names, units, groups, session in specs:
            blocks.append(ParameterBlock(kind, start, names, units, groups, session))
            start += len(names)
        names = tuple(n for b in blocks for n in b.names)
        units = tuple(u for b in blocks for u in b.units)
        return cls(names, units, np.array([u == "rad" for u in units]), tuple(g for b in blocks for g in b.groups),
                   len(robot.chain), tool_rotation, n_markers, tuple(int(i) for i in point_ids),
                   tuple(str(s) for s in sessions), bool(tool_per_session), tuple(blocks),
                   tuple(n for n, _ in camera))

    @property
    def size(self) -> int:
        return len(self.names)

    def block_of(self, i: int) -> ParameterBlock:
        """The block parameter ``i`` belongs to."""
        return next(b for b in self.blocks if b.start <= i < b.start + b.size)

    def of_kind(self, kind: str) -> list[ParameterBlock]:
        """The blocks of one kind, in the order of ``x``."""
        return [b for b in self.blocks if b.kind == kind]

    def base_slice(self) -> slice:
        return slice(0, 6)

    def joint_slice(self, k: int) -> slice:
        """Slice of the k-th chain joint's twist."""
        return slice(6 + 6 * k, 12 + 6 * k)

    def tool_slice(self) -> slice:
        """The (first) measured point in the tool link frame."""
        return slice(6 + 6 * self.n_joints, 9 + 6 * self.n_joints)

    def tool_rotation_slice(self) -> slice:
        """Rotation vector of the measured frame on the tool link (empty without pose data)."""
        s = 9 + 6 * self.n_joints
        return slice(s, s + 3 if self.tool_rotation else s)

    def marker_slice(self, k: int) -> slice:
        """Offset of marker k (0-based; marker 0 is ``tool.x .. tool.z``) in the tool link frame."""
        if k == 0:
            return self.tool_slice()
        s = self.tool_rotation_slice().stop + 3 * (k - 1)
        return slice(s, s + 3)

    def tool_parameters(self) -> np.ndarray:
        """Indices of every tool parameter (points, frame rotation, markers; and the other
        sessions' with ``tool_per_session``)."""
        return np.concatenate([b.indices for b in self.of_kind(TOOL)])

    def session_base(self, s: int) -> np.ndarray:
        """Indices of session ``s``'s instrument twist (0-based among :attr:`sessions`; 0: ``base.*``)."""
        return next(b.indices for b in self.of_kind(INSTRUMENT) if b.session == s)

    def session_tool(self, s: int) -> np.ndarray:
        """Indices of session ``s``'s tool parameters, in the order of the first session's
        (:meth:`tool_slice`, rotation, markers); the first session's without ``tool_per_session``."""
        tools = self.of_kind(TOOL)
        return next((b.indices for b in tools if b.session == s), tools[0].indices)

    def instrument_parameters(self) -> np.ndarray:
        """Indices of every session's instrument twist (``base.*`` first)."""
        return np.concatenate([b.indices for b in self.of_kind(INSTRUMENT)])

    def point_slice(self) -> slice:
        """The fixed points' coordinates (3 per id of :attr:`point_ids`; empty without them)."""
        stop = self.size - len(self.terms_indices())
        return slice(stop - 3 * len(self.point_ids), stop)

    def camera_indices(self) -> np.ndarray:
        """Indices of the camera's intrinsics (empty without them)."""
        blocks = self.of_kind(INTRINSICS)
        return blocks[0].indices if blocks else np.zeros(0, int)

    def terms_indices(self) -> np.ndarray:
        """Indices of the joint-space terms (empty without them)."""
        blocks = self.of_kind(JOINT_TERMS)
        return blocks[0].indices if blocks else np.zeros(0, int)

    @property
    def prior_mask(self) -> np.ndarray:
        """Per parameter, whether the prior on joint errors applies (its block's :attr:`ParameterBlock.prior`)."""
        return np.concatenate([np.full(b.size, b.prior) for b in self.blocks])

    def is_joint(self, i: int) -> bool:
        """Whether parameter ``i`` belongs to a joint (its error frame or its terms: not instrument,
        tool, camera intrinsics or fixed point); a fit of such parameters needs Pinocchio's regressor."""
        return self.group[i] not in NON_JOINT_GROUPS

    def index(self, name: str) -> int:
        return self.names.index(name)
