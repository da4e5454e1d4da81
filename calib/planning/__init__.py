"""Planning measurement campaigns: D-optimal and workspace-optimal pose selection (:func:`plan_poses`),
the Cramér-Rao prediction of the accuracy they give (:func:`predict_accuracy`), the workspace
constraints and the design Jacobian (:mod:`.design`), targets (:mod:`.targets`)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "plan_poses": "plan",
    "Plan": "plan",
    "Constraints": "design",
    "Accuracy": "accuracy",
    "predict_accuracy": "accuracy",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["Accuracy", "Constraints", "Plan", "plan_poses", "predict_accuracy"]
