"""Deprecated path: ``calib.plan`` was a module before 0.2; planning is :mod:`calib.planning`
(``calib.plan_poses``, ``calib.Plan``, ``calib.predict_accuracy``).

Importing it warns (:class:`DeprecationWarning`) and every name it had still resolves, for one release.
"""

from __future__ import annotations

import importlib
import warnings

#: where the old module's names now live, searched in order
_MODULES = ("planning.plan", "planning.accuracy", "planning.design")

warnings.warn("calib.plan is deprecated: use calib.planning.plan, calib.planning.accuracy, calib.planning.design",
              DeprecationWarning, stacklevel=2)


def __getattr__(name: str):
    for module in _MODULES:
        mod = importlib.import_module(f"calib.{module}")
        if hasattr(mod, name):
            return getattr(mod, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
