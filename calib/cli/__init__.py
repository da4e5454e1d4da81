"""The command line: ``calib = calib.cli:main`` (:mod:`.entry`), its options as a table
(:mod:`.parser`) and their types (:mod:`.args`), one function per command (:mod:`.commands`), the
demo and fleets."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "main": "entry",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["main"]
