"""Deprecated path: ``calib.measurements`` was a module before 0.2; the campaign files are read and written by
:mod:`calib.data` (``calib.load_measurements``, ``calib.save_measurements``, ``calib.Measurements``).

Importing it warns (:class:`DeprecationWarning`) and every name it had still resolves, for one release.
"""

from __future__ import annotations

import warnings

from ._util.lazy import moved_names

warnings.warn("calib.measurements is deprecated: use calib.data.npz, calib.data.measurements",
              DeprecationWarning, stacklevel=2)

__getattr__ = moved_names(__name__, ("data.npz", "data.measurements"))
