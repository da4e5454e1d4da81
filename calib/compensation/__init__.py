"""Compensation: corrected joint commands by IK on the calibrated model (:func:`compensate`): the IK of
a point (:mod:`.ik`), its batched steps (:mod:`.ikbatch`), the correction (:mod:`.correction`) and
the files of targets and commands (:mod:`.files`)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "compensate": "correction",
    "CompensationResult": "files",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["CompensationResult", "compensate"]
