"""A calibration where ROS loads it (``calib export``): the formats (:mod:`.formats`), ur_description's
kinematics file (:mod:`.urkinematics`) and the YAML calib writes itself (:mod:`.yamltext`)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "export_calibration": "formats",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["export_calibration"]
