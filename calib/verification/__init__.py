"""Whether a calibration still holds on later measurements (``calib verify``): its own model's
prediction at the check poses (:mod:`.prediction`), the instrument frame fitted on them, the error
against what the calibration promised and the test (:mod:`.check`), and what changed (:mod:`.suspects`)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "Verification": "check",
    "verify": "check",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["Verification", "verify"]
