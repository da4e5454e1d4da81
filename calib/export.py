"""Deprecated path: ``calib.export`` was a module before 0.2; the calibration (``calib.Calibration``,
``calib.save_calibration``, ``calib.load_calibration``, ``calib.calibrated_urdf``) is
:mod:`calib.calibration`'s.

Importing it warns (:class:`DeprecationWarning`) and every name it had still resolves, for one release.
"""

from __future__ import annotations

import importlib
import warnings

#: where the old module's names now live, searched in order
_MODULES = ("calibration",)

warnings.warn("calib.export is deprecated: use calib.calibration", DeprecationWarning, stacklevel=2)


def __getattr__(name: str):
    for module in _MODULES:
        mod = importlib.import_module(f"calib.{module}")
        if hasattr(mod, name):
            return getattr(mod, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
