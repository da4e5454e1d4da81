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

__version__ = "0.2.0"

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

#: public name -> the subpackage or module that holds it (each subpackage imports its own on first use)
_LAZY = {
    "CompensationResult": "compensation",
    "compensate": "compensation",
    "KinematicEvaluator": "model",
    "ParameterLayout": "model",
    "Calibration": "calibration",
    "calibrated_urdf": "calibration",
    "load_calibration": "calibration",
    "save_calibration": "calibration",
    "IdentificationProblem": "identification",
    "build_problem": "identification",
    "identify": "identification",
    "Measurements": "data",
    "load_measurements": "data",
    "detect_board": "data",
    "save_measurements": "data",
    "CalibrationResult": "result",
    "ParameterEstimate": "result",
    "Accuracy": "planning",
    "Constraints": "planning",
    "Plan": "planning",
    "plan_poses": "planning",
    "predict_accuracy": "planning",
    "Robot": "robot",
    "known_robots": "robot",
    "load_robot": "robot",
    "robot_from_xml": "robot",
    "simulate": "simulation",
    "summary": "report",
    "Verification": "verification",
    "verify": "verification",
}


def __getattr__(name: str):
    """A public name from the part that holds it, or a module or subpackage itself
    (``calib.robot.ROBOTS_DIR``), on first use."""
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
    "Verification",
    "build_problem",
    "calibrated_urdf",
    "compensate",
    "detect_board",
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
    "verify",
]
