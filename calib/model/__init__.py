"""The kinematic error model: the parameter layout (:mod:`.layout`), the evaluator of the calibrated
kinematics and its identification Jacobian from Pinocchio (:mod:`.evaluator`), joint-space terms
(:mod:`.jointterms`), SO(3) helpers, the complete parametrisation and its identifiability, the
closed-form registration and the joint samplers."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "KinematicEvaluator": "evaluator",
    "ParameterLayout": "layout",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["KinematicEvaluator", "ParameterLayout"]
