"""Identification: the assembled problem (parameter blocks, residual blocks, whitening, the gauge), the
solvers, the pipeline (:func:`build_problem`, :func:`identify`), the analysis at the solution, the
checked pipeline ``calib identify`` runs (:func:`identify_checked`) and the diagnosis of what is
likely wrong; the model choice in :mod:`.selection`."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "IdentificationProblem": "pipeline",
    "build_problem": "pipeline",
    "identify": "pipeline",
    "identify_checked": "checked",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["IdentificationProblem", "build_problem", "identify", "identify_checked"]
