"""calib: kinematic calibration of serial robots from their URDF, built on Pinocchio.

Typical use::

    import calib
    robot = calib.load_robot("robots/scara.urdf")
    meas = calib.load_measurements("meas.npz")
    result = calib.identify(robot, meas)
    calib.save_calibration("result/", robot, result)

The public names below are imported on first use (PEP 562), so that ``import calib`` and
``calib --help`` do not load Pinocchio and scipy.optimize before they are needed.
"""

from __future__ import annotations

import importlib
import sys
import types

__version__ = "0.1.0"

from .exceptions import (
    ArgumentError,
    CalibError,
    DataError,
    ExportError,
    IdentificationError,
    InputFileError,
    JointLimitError,
    OutputError,
    OutputExistsError,
    UnknownFrameError,
    UnknownJointError,
    UnknownRobotError,
    UnknownSessionError,
    URDFError,
)

#: public name -> the submodule that defines it
_LAZY = {
    "CompensationResult": "compensation",
    "compensate": "compensation",
    "KinematicEvaluator": "errormodel",
    "ParameterLayout": "layout",
    "Calibration": "export",
    "calibrated_urdf": "export",
    "load_calibration": "export",
    "save_calibration": "export",
    "IdentificationProblem": "identification",
    "build_problem": "identification",
    "identify": "identification",
    "Measurements": "measurements",
    "load_measurements": "measurements",
    "save_measurements": "measurements",
    "CalibrationResult": "result",
    "ParameterEstimate": "result",
    "Accuracy": "plan",
    "Constraints": "plan",
    "Plan": "plan",
    "plan_poses": "plan",
    "predict_accuracy": "plan",
    "Robot": "robot",
    "known_robots": "robot",
    "load_robot": "robot",
    "robot_from_xml": "robot",
    "simulate": "simulate",
    "summary": "summary",
}


def __getattr__(name: str):
    """A public name from its submodule, or a submodule itself (``calib.robot.ROBOTS_DIR``), on first use."""
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    if not name.startswith("__"):
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


class _Package(types.ModuleType):
    """``calib.simulate`` and ``calib.summary`` are functions named like their modules: importing
    the module (e.g. ``from calib.simulate import sample_joints``) must not rebind the package
    attribute to the module, as the eager ``from .simulate import simulate`` never did."""

    def __setattr__(self, name: str, value) -> None:
        if isinstance(value, types.ModuleType) and _LAZY.get(name) == name:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = [
    "Accuracy",
    "Calibration",
    "ArgumentError",
    "CalibError",
    "CalibrationResult",
    "CompensationResult",
    "Constraints",
    "DataError",
    "ExportError",
    "IdentificationError",
    "IdentificationProblem",
    "InputFileError",
    "JointLimitError",
    "OutputError",
    "KinematicEvaluator",
    "Measurements",
    "OutputExistsError",
    "ParameterEstimate",
    "ParameterLayout",
    "Plan",
    "Robot",
    "UnknownFrameError",
    "UnknownJointError",
    "UnknownRobotError",
    "UnknownSessionError",
    "URDFError",
    "build_problem",
    "calibrated_urdf",
    "compensate",
    "identify",
    "known_robots",
    "load_calibration",
    "load_measurements",
    "load_robot",
    "plan_poses",
    "predict_accuracy",
    "robot_from_xml",
    "save_calibration",
    "save_measurements",
    "simulate",
    "summary",
]
