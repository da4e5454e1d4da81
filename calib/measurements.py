"""Deprecated path: ``calib.measurements`` was a module before 0.2; the campaign files are read and written by
:mod:`calib.data` (``calib.load_measurements``, ``calib.save_measurements``, ``calib.Measurements``).

Importing it warns (:class:`DeprecationWarning`) and every name it had still resolves, for one release.
"""

from __future__ import annotations

import importlib
import warnings

#: where the old module's names now live, searched in order
_MODULES = ("data.npz", "data.measurements")

warnings.warn("calib.measurements is deprecated: use calib.data.npz, calib.data.measurements",
              DeprecationWarning, stacklevel=2)


def __getattr__(name: str):
    for module in _MODULES:
        mod = importlib.import_module(f"calib.{module}")
        if hasattr(mod, name):
            return getattr(mod, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
