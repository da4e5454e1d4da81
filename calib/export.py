"""Deprecated path: ``calib.export`` was a module before 0.2; the calibration (``calib.Calibration``,
``calib.save_calibration``, ``calib.load_calibration``, ``calib.calibrated_urdf``) is
:mod:`calib.calibration`'s.

Importing it warns (:class:`DeprecationWarning`) and every name it had still resolves, for one release.
"""

from __future__ import annotations

import warnings

from ._util.lazy import moved_names

warnings.warn("calib.export is deprecated: use calib.calibration", DeprecationWarning, stacklevel=2)

__getattr__ = moved_names(__name__, ("calibration",))
