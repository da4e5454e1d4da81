"""The calibration result: data that can check itself, serialised as ``result.json``."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import InputFileError, UnknownSessionError

SCHEMA = "calib.result/1"


@dataclass(frozen=True)
class ParameterEstimate:
    """One error-model parameter.

    Attributes:
        name: e.g. ``elbow_joint.rz``, ``base.tx``, ``tool.x``.
        value: identified value [unit] (twist coordinate for base/joints; absolute offset for the tool).
        unit: ``"m"`` or ``"rad"``.
        std: standard deviation [unit] from the final Jacobian and the noise estimate; None when
            the parameter is not identifiable (held at its initial value).
        identifiable: False when the data determine it only in combination with others.
        absorbed_by: for a non-identifiable parameter, the identified parameters that absorb it:
            ``{name: coefficient}`` meaning a change ``d`` of this one acts as ``coefficient * d``
            on each of those.
        initial: starting value [unit].
        free: False when the chosen model holds it at its initial value (e.g. joint errors in the
            ``base-tool`` model).
    """

    name: str
    value: float
    unit: str
    std: float | None
    identifiable: bool
    absorbed_by: dict[str, float] = field(default_factory=dict)
    initial: float = 0.0
    free: bool = True


@dataclass(frozen=True)
class WeakDirection:
    """A weakly determined combination of parameters (a small singular value at the solution).

    Attributes:
        relative_singular_value: singular value over the largest (scaled Jacobian).
        std: standard deviation along the direction, in scaled units [m] (rotations times reach).
        components: the largest components of the unit direction, ``{name: weight}``.
    """

    relative_singular_value: float
    std: float
    components: dict[str, float]


@dataclass
class CalibrationResult:
    """Everything an identification produced; ``result.json`` is its serialisation.

    Residuals are Euclidean distances between predicted and measured points over the measured
    components, in the instrument frame [m]. "before" is the nominal model after rigid registration
    of the instrument frame, "after" the identified model. For several markers, the per-pose
    residual is the RMS over the markers seen.

    Model choice and uncertainty: ``model`` (``full``, ``offsets``, ``base-tool``) and ``prior``
    (lambda of the prior on the joint errors) are what was fitted and exported;
    ``model_selection`` holds the cross-validation table when they were chosen automatically.
    ``correlations``: pairs ``{a, b, rho}`` of fitted parameters with |rho| > 0.95.
    ``nfev``: model evaluations of the whole solve (every fit, the model selection), each one
    kinematics pass over the poses; ``solver_*``: the final fit's solver status and message
    (:mod:`calib.identification.gauss_newton` for least squares, scipy's TRF for the robust losses).
    ``prediction_std_rms``: RMS over the measured poses of the model's predicted position std
    ``sigma sqrt(trace(J_i (J^T J)^-1 J_i^T))`` [m]. ``outliers``: indices of poses with a residual
    beyond 4 robust sigmas; ``dropped``: those left out of the fit (``drop_outliers``).
    """

    robot: str
    urdf_path: str | None
    tool: str
    joint_names: list[str]
    components: str
    #: the instrument <- base transform (4 x 4) that goes with ``calibrated.urdf``, to publish beside it
    instrument_T_base: np.ndarray
    parameters: list[ParameterEstimate]
    rms_before: float
    max_before: float
    rms_after: float
    max_after: float
    n_poses: int
    n_identifiable: int
    condition_number: float
    noise_estimate: float
    solver_status: int
    solver_message: str
    solver_success: bool
    nfev: int
    weak_directions: list[WeakDirection] = field(default_factory=list)
    fix_base: bool = False
    measurement: str = "position"
    n_markers: int = 1
    model: str = "full"
    prior: float = 0.0
    loss: str = "linear"
    rotation_rms_before: float | None = None
    rotation_rms_after: float | None = None
    angular_noise_estimate: float | None = None
    correlations: list[dict] = field(default_factory=list)
    prediction_std_rms: float | None = None
    #: the fitted parameters' covariance ``{"parameters": [names], "matrix": n x n}`` (m, rad, rad/(N m); the
    #: fixed points' left out): what predicts the uncertainty at other poses (``calib verify``)
    covariance: dict | None = None
    outliers: list[int] = field(default_factory=list)
    dropped: list[int] = field(default_factory=list)
    model_selection: dict | None = None
    #: what the data determine in the natural order (joint offsets and link lengths before their
    #: aliases): ``{"order", "identifiable": [names], "absorbed_by": {name: {name: coef}}}``
    identifiability: dict | None = None
    #: range [min, max] of every joint of the campaign [rad or m]: a joint the campaign never moved
    #: is not calibrated in its motion (compensation holds it)
    joint_ranges: dict[str, list[float]] = field(default_factory=dict)
    #: how the data were read (``units``, ``angles`` of a CSV and the other
    #: :data:`calib.data.columns.READING_OPTIONS` given): ``calib report`` reads its data the same way by default
    data_options: dict = field(default_factory=lambda: {"units": "m", "angles": "rad"})
    #: False when ``instrument_T_base`` was given, not identified (``fix_base``; fixed-point data,
    #: which have no instrument: the identity)
    instrument_identified: bool = True
    #: fixed-point data: ``[{"id", "xyz" [m], "std" [m]}]`` in the robot base frame
    fixed_points: list[dict] | None = None
    #: fixed-point data: known distances ``[{"a", "b", "known", "before", "after"}]`` [m]
    fixed_point_distances: list[dict] = field(default_factory=list)
    #: chi-square per degree of freedom of the weighted residual, when the noise is stated (the
    #: data's std columns, or ``position_sigma``): ~1 when the stated noise and the model are right
    chi2_per_dof: float | None = None
    #: data with sessions: ``[{"name", "instrument_T_base" (4 x 4, the one that goes with
    #: ``calibrated.urdf``), "n_poses", "rms_before", "rms_after" [m], with ``tool_per_session``
    #: "tool_offset" (x, y, z) [m], and with joint-space terms "instrument_T_base_with_terms"}]`` in the
    #: order of the parameter layout; the first session's transform is ``instrument_T_base``, its tool ``tool.*``
    sessions: list[dict] | None = None
    #: every session had its own tool parameters (``tool@<session>.*``)
    tool_per_session: bool = False
    #: what may make the result wrong without calib being sure (one line each, also printed on
    #: stderr as ``warning: ...``): the campaign's checks and the solver's
    warnings: list[str] = field(default_factory=list)
    #: joint-space error terms of the model (calib.model.jointterms): ``[{"joint", "term", "value", "std",
    #: "unit", "range"}]`` (term ``compliance`` [rad/(N m)], ``sin1 .. cos2`` [rad]; ``range`` [low, high]
    #: of the term's feature over the campaign, N m of -g(q) for a compliance); empty: purely geometric
    joint_terms: list[dict] = field(default_factory=list)
    #: with joint terms: the campaign's payloads ``[{"mass" [kg], "com" [m, tool link frame], "poses"}]``
    #: and the gravity vector [m/s^2] in the robot base frame the compliance's torques were computed with
    payloads: list[dict] = field(default_factory=list)
    gravity: list[float] | None = None
    #: with joint terms: the geometry ``calibrated.urdf`` holds (one value per entry of ``parameters``):
    #: the purely geometric robot closest to the model with terms on the campaign (a URDF cannot hold
    #: the terms), and its RMS residual on the campaign [m] (``rms_after`` is the model's with terms)
    urdf_geometry: list[float] | None = None
    rms_after_urdf: float | None = None
    #: with joint terms, the instrument <- base transform of the model with its terms (4 x 4): what
    #: :meth:`calib.Calibration.positions` predicts in with the terms, *not* the frame of ``calibrated.urdf``
    #: (:attr:`instrument_T_base`); None without terms (the two are one)
    instrument_T_base_with_terms: list | None = None
    #: camera data (measurement ``corners``): the camera's frame and its std, the board's, the intrinsics, the
    #: reprojection RMS [px] overall and per image (calib.identification.camera); ``rms_*`` are then per-image
    #: reprojection RMS [px]
    camera: dict | None = None
    #: the nominal URDF's chain as the calibration was made on it (:meth:`calib.robot.Robot.chain_origins`):
    #: a nominal URDF, a ``calibrated.urdf`` or a robot given later is checked against it
    nominal_origins: dict | None = None
    residuals: np.ndarray | None = None  # per pose, after (N,), not serialised

    # -- checks ---------------------------------------------------------------------------------
    def parameter(self, name: str) -> ParameterEstimate:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def values(self) -> np.ndarray:
        """Full parameter vector (layout of :class:`calib.model.layout.ParameterLayout`)."""
        return np.array([p.value for p in self.parameters])

    @property
    def urdf_values(self) -> np.ndarray:
        """The parameter vector ``calibrated.urdf`` holds: :attr:`values`, or with joint-space terms
        :attr:`urdf_geometry`."""
        return self.values if self.urdf_geometry is None else np.array(self.urdf_geometry, dtype=float)

    @property
    def improvement(self) -> float:
        """Relative reduction of the RMS residual (1 = perfect)."""
        return 1.0 - self.rms_after / self.rms_before if self.rms_before > 0 else 0.0

    def tool_offset(self) -> np.ndarray:
        return np.array([self.parameter(f"tool.{c}").value for c in "xyz"])

    def instrument_T_base_se3(self, session: str | int | None = None, terms: bool = False) -> pin.SE3:
        """The instrument <- base transform of ``calibrated.urdf`` (of ``session``, by name; default the
        first); with ``terms``, the model's with its joint-space terms (the same without terms).

        Raises:
            UnknownSessionError: no such session (a ``KeyError`` too).
        """
        entry = None if session is None else self.session(session)
        T = self.instrument_T_base if entry is None else entry["instrument_T_base"]
        if terms:
            own = self.instrument_T_base_with_terms if entry is None else entry.get("instrument_T_base_with_terms")
            T = T if own is None else own
        T = np.asarray(T, dtype=float)
        return pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())

    def session(self, name: str | int) -> dict:
        """The entry of :attr:`sessions` named ``name`` (compared as text).

        Raises:
            UnknownSessionError: no such session (a ``KeyError`` too); the message lists them.
        """
        for s in self.sessions or []:
            if s["name"] == str(name):
                return s
        raise UnknownSessionError(name, [s["name"] for s in self.sessions or []])

    # -- serialisation --------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("residuals")
        if d["camera"] is None:  # camera data only
            d.pop("camera")
        d["instrument_T_base"] = [[float(v) for v in row] for row in self.instrument_T_base]
        return {"schema": SCHEMA, **d}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")

    @classmethod
    def from_dict(cls, d: dict) -> CalibrationResult:
        """The result from its ``to_dict`` form, every field checked.

        Raises:
            ValueError: a field is missing, of the wrong type or shape, or not finite.
        """
        if not isinstance(d, dict):
            raise ValueError(f"expected a JSON object, got {type(d).__name__}")
        d = dict(d)
        if d.pop("schema", None) != SCHEMA:
            raise ValueError(f"not a {SCHEMA} document")
        if "urdf_instrument_T_base" in d:
            d = _named_frames(d)
        try:
            T = np.array(d["instrument_T_base"], dtype=float)
        except (TypeError, ValueError):
            raise ValueError("instrument_T_base must be a 4 x 4 array of numbers") from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"instrument_T_base must be a finite 4 x 4 array, got shape {T.shape}")
        if np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max() > 1e-6 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-12:
            raise ValueError("instrument_T_base is not a rigid transform")
        d["instrument_T_base"] = T
        params = d.get("parameters")
        if not isinstance(params, list) or not params or not all(isinstance(p, dict) for p in params):
            raise ValueError("parameters must be a non-empty list of objects")
        d["parameters"] = [ParameterEstimate(**p) for p in params]
        for p in d["parameters"]:
            if not isinstance(p.name, str) or p.unit not in ("m", "rad"):
                raise ValueError(f"parameter {p.name!r}: name must be a string and unit 'm' or 'rad'")
            for key in ("value", "initial") + (("std",) if p.std is not None else ()):
                v = getattr(p, key)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                    raise ValueError(f"parameter {p.name!r}: {key} must be a finite number, got {v!r}")
        weak = d.get("weak_directions", [])
        if not isinstance(weak, list) or not all(isinstance(w, dict) for w in weak):
            raise ValueError("weak_directions must be a list of objects")
        d["weak_directions"] = [WeakDirection(**w) for w in weak]
        _check_frames(d)
        r = cls(**d)
        _check_fields(r)
        return r

    @classmethod
    def load(cls, path: str | Path) -> CalibrationResult:
        from ._util.files import read_text

        path = Path(path)
        text = read_text(path)
        try:
            return cls.from_dict(json.loads(text))
        except (OSError, ValueError, TypeError, KeyError, AttributeError) as e:
            raise InputFileError(path, f"not a calib result.json: {' '.join(str(e).split())}") from e


def _check_fields(result: CalibrationResult) -> None:
    """Types of the scalar fields a reader relies on (hand-edited result.json)."""
    def number(name, v, optional=False):
        if optional and v is None:
            return
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")

    for name in ("rms_before", "max_before", "rms_after", "max_after", "condition_number", "noise_estimate",
                 "prior"):
        number(name, getattr(result, name))
    for name in ("rotation_rms_before", "rotation_rms_after", "angular_noise_estimate", "prediction_std_rms",
                 "rms_after_urdf"):
        number(name, getattr(result, name), optional=True)
    for name in ("n_poses", "n_identifiable", "n_markers", "nfev", "solver_status"):
        v = getattr(result, name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{name} must be an integer, got {v!r}")
    if result.n_markers < 1:
        raise ValueError(f"n_markers must be >= 1, got {result.n_markers}")
    for name in ("robot", "tool", "components", "measurement", "model", "loss", "solver_message"):
        if not isinstance(getattr(result, name), str):
            raise ValueError(f"{name} must be a string, got {getattr(result, name)!r}")
    if result.measurement not in ("position", "pose", "fixed-point", "corners"):
        raise ValueError(f"measurement must be 'position', 'pose', 'fixed-point' or 'corners', got "
                         f"{result.measurement!r}")
    if result.fixed_points is not None and not (isinstance(result.fixed_points, list) and all(
            isinstance(p, dict) and len(p.get("xyz", [])) == 3 for p in result.fixed_points)):
        raise ValueError("fixed_points must be a list of {id, xyz, std} objects or null")
    if not result.components or set(result.components) - set("xyz"):
        raise ValueError(f"components must be letters of xyz, got {result.components!r}")
    if result.urdf_path is not None and not isinstance(result.urdf_path, str):
        raise ValueError(f"urdf_path must be a string or null, got {result.urdf_path!r}")
    if not isinstance(result.joint_names, list) or not all(isinstance(n, str) for n in result.joint_names):
        raise ValueError("joint_names must be a list of strings")
    from .data.columns import check_reading_options
    from .exceptions import DataError

    try:
        check_reading_options(result.data_options)
    except DataError as e:
        raise ValueError(f"data_options: {e}") from None
    if not isinstance(result.warnings, list) or not all(isinstance(w, str) for w in result.warnings):
        raise ValueError("warnings must be a list of strings")
    _check_joint_terms(result.joint_terms, result.payloads, result.gravity)
    if result.urdf_geometry is not None and (len(result.urdf_geometry) != len(result.parameters) or not all(
            isinstance(v, (int, float)) and np.isfinite(v) for v in result.urdf_geometry)):
        raise ValueError("urdf_geometry must be one finite number per parameter, or null")
    _check_origins(result.nominal_origins)
    for name in ("outliers", "dropped"):
        v = getattr(result, name)
        if not isinstance(v, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in v):
            raise ValueError(f"{name} must be a list of integers")
    _check_covariance(result.covariance)
    for name in ("model_selection", "identifiability"):
        v = getattr(result, name)
        if v is not None and not isinstance(v, dict):
            raise ValueError(f"{name} must be an object or null")
    if not isinstance(result.joint_ranges, dict) or not all(
        isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                    for x in v)
        for v in result.joint_ranges.values()
    ):
        raise ValueError("joint_ranges must be an object {joint: [min, max]}")
    nat = result.identifiability or {}
    absorbed = nat.get("absorbed_by", {})
    if not isinstance(absorbed, dict) or not all(
        isinstance(c, dict) and all(isinstance(v, (int, float)) for v in c.values()) for c in absorbed.values()
    ):
        raise ValueError("identifiability.absorbed_by must be an object {name: {name: coefficient}}")
    if not isinstance(result.correlations, list):
        raise ValueError("correlations must be a list")


def _check_frames(d: dict) -> None:
    """Types of the sessions and of the instrument frames of a hand-edited result.json.

    Raises:
        ValueError: naming the field.
    """
    sessions = d.get("sessions")
    if sessions is not None:
        if not isinstance(sessions, list) or not all(isinstance(s, dict) and isinstance(s.get("name"), str)
                                                     for s in sessions):
            raise ValueError("sessions must be a list of {name, instrument_T_base, ...} objects or null")
        for s in sessions:
            for key in ("instrument_T_base",) + (("instrument_T_base_with_terms",)
                                                  if s.get("instrument_T_base_with_terms") is not None else ()):
                T = np.array(s.get(key), dtype=float)
                if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                    raise ValueError(f"session {s['name']!r}: {key} must be a finite 4 x 4 array")
    own = d.get("instrument_T_base_with_terms")
    if own is not None and (np.shape(own) != (4, 4) or not np.all(np.isfinite(np.asarray(own, dtype=float)))):
        raise ValueError("instrument_T_base_with_terms must be a finite 4 x 4 array or null")


def _check_covariance(cov) -> None:
    """Raises: ValueError: ``covariance`` is not ``{parameters, matrix}`` of matching, finite sizes."""
    if cov is not None and not (isinstance(cov, dict) and isinstance(cov.get("parameters"), list)
                                and np.shape(cov.get("matrix")) == (len(cov["parameters"]),) * 2
                                and np.all(np.isfinite(np.asarray(cov["matrix"], dtype=float)))):
        raise ValueError("covariance must be {parameters: [names], matrix: n x n finite numbers} or null")


def _named_frames(d: dict) -> dict:
    """A result.json of calib 0.2.0 or before with joint-space terms, whose ``instrument_T_base`` was the
    model's own frame and ``urdf_instrument_T_base`` the one of ``calibrated.urdf``, in today's names:
    ``instrument_T_base`` the URDF's, ``instrument_T_base_with_terms`` the model's (every session's
    likewise: the URDF's ``M exp6(x)^-1 exp6(u)``, M the model's, x and u the session's instrument twist
    in the model and in ``urdf_geometry``).

    Raises:
        ValueError: the fields are not what calib wrote.
    """
    d = dict(d)
    urdf = d.pop("urdf_instrument_T_base")
    if urdf is None:
        return d
    try:
        d["instrument_T_base_with_terms"], d["instrument_T_base"] = d["instrument_T_base"], urdf
        names = [p["name"] for p in d["parameters"]]
        values = np.array([p["value"] for p in d["parameters"]], dtype=float)
        u_all = np.array(d["urdf_geometry"], dtype=float)
        sessions = []
        for k, s in enumerate(d.get("sessions") or []):
            s = dict(s)
            prefix = "base" if k == 0 else f"base@{s['name']}"
            at = [i for i, n in enumerate(names) if n.split(".")[0] == prefix]
            T = np.asarray(s["instrument_T_base"], dtype=float)
            M = pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()) * pin.exp6(values[at]).inverse() * pin.exp6(u_all[at])
            s["instrument_T_base_with_terms"], s["instrument_T_base"] = s["instrument_T_base"], M.homogeneous.tolist()
            sessions.append(s)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise ValueError(f"urdf_instrument_T_base: the joint-space terms' fields are not calib's ({e})") from None
    if sessions:
        d["sessions"] = sessions
    return d


def _check_origins(o) -> None:
    """Types of ``nominal_origins`` (a hand-edited result.json).

    Raises:
        ValueError: naming the field.
    """
    if o is not None and not (isinstance(o, dict) and isinstance(o.get("joints"), dict) and all(
            _six(v) for v in [*o["joints"].values(), o.get("tool")])):
        raise ValueError("nominal_origins must be {joints: {name: [x, y, z, roll, pitch, yaw]}, tool: [...]} or null")


def _six(v) -> bool:
    """``v`` is six finite numbers."""
    return isinstance(v, list) and len(v) == 6 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)


def _check_joint_terms(terms, payloads, gravity) -> None:
    """Types of ``joint_terms``, ``payloads`` and ``gravity`` (a hand-edited result.json).

    Raises:
        ValueError: naming the field.
    """
    from .model.jointterms import UNITS

    if not isinstance(terms, list) or not all(isinstance(t, dict) for t in terms):
        raise ValueError("joint_terms must be a list of {joint, term, value, std, unit} objects")
    for t in terms:
        if not isinstance(t.get("joint"), str) or t.get("term") not in UNITS or t.get("unit") != UNITS[t["term"]]:
            raise ValueError(f"joint_terms: {t!r} needs a joint name, a term among {', '.join(UNITS)} and its unit")
        v = t.get("value")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ValueError(f"joint_terms: {t['joint']}.{t['term']} value must be a finite number, got {v!r}")
        r = t.get("range")
        numbers = isinstance(r, list) and len(r) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in r)
        if r is not None and not (numbers and r[0] <= r[1]):
            raise ValueError(f"joint_terms: {t['joint']}.{t['term']} range must be [low, high] finite numbers")
    if not isinstance(payloads, list) or not all(isinstance(p, dict) and len(p.get("com", [])) == 3 for p in payloads):
        raise ValueError("payloads must be a list of {mass, com, poses} objects")
    if gravity is not None and (not isinstance(gravity, list) or len(gravity) != 3
                                or not all(isinstance(g, (int, float)) and np.isfinite(g) for g in gravity)):
        raise ValueError("gravity must be 3 finite numbers [m/s^2] or null")
