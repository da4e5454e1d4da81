"""The model choice by cross-validation: folds (:mod:`.folds`), the scoring of candidates
(:mod:`.crossval`), the choice of model and prior (:mod:`.choice`) and of joint-space terms
(:mod:`.terms`)."""

from __future__ import annotations

from ..._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "Selection": "choice",
    "select_model": "choice",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["Selection", "select_model"]
