"""The calibration result: data that can check itself, serialised as ``result.json``."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import InputFileError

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
    ``prediction_std_rms``: RMS over the measured poses of the model's predicted position std
    ``sigma sqrt(trace(J_i (J^T J)^-1 J_i^T))`` [m]. ``outliers``: indices of poses with a residual
    beyond 4 robust sigmas; ``dropped``: those left out of the fit (``drop_outliers``).
    """

    robot: str
    urdf_path: str | None
    tool: str
    joint_names: list[str]
    components: str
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
    outliers: list[int] = field(default_factory=list)
    dropped: list[int] = field(default_factory=list)
    model_selection: dict | None = None
    #: what the data determine in the natural order (joint offsets and link lengths before their
    #: aliases): ``{"order", "identifiable": [names], "absorbed_by": {name: {name: coef}}}``
    identifiability: dict | None = None
    #: range [min, max] of every joint of the campaign [rad or m]: a joint the campaign never moved
    #: is not calibrated in its motion (compensation holds it)
    joint_ranges: dict[str, list[float]] = field(default_factory=dict)
    residuals: np.ndarray | None = None  # per pose, after (N,), not serialised

    # -- checks ---------------------------------------------------------------------------------
    def parameter(self, name: str) -> ParameterEstimate:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def values(self) -> np.ndarray:
        """Full parameter vector (layout of :class:`calib.errormodel.ParameterLayout`)."""
        return np.array([p.value for p in self.parameters])

    @property
    def improvement(self) -> float:
        """Relative reduction of the RMS residual (1 = perfect)."""
        return 1.0 - self.rms_after / self.rms_before if self.rms_before > 0 else 0.0

    def tool_offset(self) -> np.ndarray:
        return np.array([self.parameter(f"tool.{c}").value for c in "xyz"])

    def instrument_T_base_se3(self) -> pin.SE3:
        return pin.SE3(self.instrument_T_base[:3, :3].copy(), self.instrument_T_base[:3, 3].copy())

    # -- serialisation --------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("residuals")
        d["instrument_T_base"] = [[float(v) for v in row] for row in self.instrument_T_base]
        return {"schema": SCHEMA, **d}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")

    @classmethod
    def from_dict(cls, d: dict) -> CalibrationResult:
        d = dict(d)
        if d.pop("schema", None) != SCHEMA:
            raise ValueError(f"not a {SCHEMA} document")
        d["instrument_T_base"] = np.array(d["instrument_T_base"], dtype=float)
        d["parameters"] = [ParameterEstimate(**p) for p in d["parameters"]]
        d["weak_directions"] = [WeakDirection(**w) for w in d.get("weak_directions", [])]
        return cls(**d)

    @classmethod
    def load(cls, path: str | Path) -> CalibrationResult:
        path = Path(path)
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except FileNotFoundError:
            raise InputFileError(path, "no such file") from None
        except (OSError, ValueError, TypeError, KeyError) as e:
            raise InputFileError(path, f"not a calib result.json: {e}") from e
