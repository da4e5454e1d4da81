"""Deprecated path: ``calib.plan`` was a module before 0.2; planning is :mod:`calib.planning`
(``calib.plan_poses``, ``calib.Plan``, ``calib.predict_accuracy``).

Importing it warns (:class:`DeprecationWarning`) and every name it had still resolves, for one release.
"""

from __future__ import annotations

import warnings

from ._util.lazy import moved_names

warnings.warn("calib.plan is deprecated: use calib.planning.plan, calib.planning.accuracy, calib.planning.design",
              DeprecationWarning, stacklevel=2)

__getattr__ = moved_names(__name__, ("planning.plan", "planning.accuracy", "planning.design"))
