"""Measurement campaigns: the :class:`Measurements` class (:mod:`.measurements`), npz files
(:mod:`.npz`), CSV reading and writing (:mod:`.csvread`, :mod:`.columns`, :mod:`.dialect`,
:mod:`.csvwrite`, :mod:`.tables`), ball-in-socket files (:mod:`.sockets`), camera data (:mod:`.corners`; the
boards, intrinsics files and the detection in images: :mod:`.boards`, :mod:`.intrinsics`, :mod:`.detection`)
and the checks of a campaign against its robot (:mod:`.checks`)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "Measurements": "measurements",
    "detect_board": "detection",
    "load_measurements": "npz",
    "save_measurements": "npz",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["Measurements", "detect_board", "load_measurements", "save_measurements"]
