"""calib: kinematic calibration of serial robots from their URDF, built on Pinocchio.

Typical use::

    import calib
    robot = calib.load_robot("robots/scara.urdf")
    meas = calib.load_measurements("meas.npz")
    result = calib.identify(robot, meas)
    calib.save_calibration("result/", robot, result)
"""

__version__ = "0.1.0"

from .compensation import CompensationResult, compensate
from .errormodel import KinematicEvaluator, ParameterLayout
from .exceptions import (
    CalibError,
    DataError,
    IdentificationError,
    InputFileError,
    JointLimitError,
    OutputError,
    OutputExistsError,
    UnknownFrameError,
    UnknownJointError,
    UnknownRobotError,
    URDFError,
)
from .export import Calibration, calibrated_urdf, load_calibration, save_calibration
from .identification import IdentificationProblem, build_problem, identify
from .measurements import Measurements, load_measurements, save_measurements
from .plan import Accuracy, Constraints, Plan, plan_poses, predict_accuracy
from .result import CalibrationResult, ParameterEstimate
from .robot import Robot, known_robots, load_robot, robot_from_xml
from .simulate import simulate
from .summary import summary

__all__ = [
    "Accuracy",
    "Calibration",
    "CalibError",
    "CalibrationResult",
    "CompensationResult",
    "Constraints",
    "DataError",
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
