"""Measurement campaigns: the :class:`Measurements` class (:mod:`.measurements`), npz files
(:mod:`.npz`), CSV reading and writing (:mod:`.csvread`, :mod:`.columns`, :mod:`.dialect`,
:mod:`.csvwrite`, :mod:`.tables`), ball-in-socket files (:mod:`.sockets`) and the checks of a
campaign against its robot (:mod:`.checks`)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "Measurements": "measurements",
    "load_measurements": "npz",
    "save_measurements": "npz",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["Measurements", "load_measurements", "save_measurements"]
