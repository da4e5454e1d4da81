"""Reporting: the text summary ``calib identify`` prints (:func:`summary`, :mod:`.text`), the data a
report shows (:mod:`.data`) and its plots and self-contained page (:func:`write_report`,
:mod:`.page`).

``calib.report`` was one module before 0.2; its other names (``PLOTS``, ``plot_accuracy_map``,
``compute``, ...) still resolve here, with a :class:`DeprecationWarning` naming their new module,
for one release.
"""

from __future__ import annotations

import importlib
import warnings

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "summary": "text",
    "write_report": "page",
}
#: the modules the old ``calib.report`` module's other names now live in, searched in order
_MOVED_FROM = ("page", "data")

_public_getattr, __dir__ = lazy_names(__name__, _PUBLIC)


def __getattr__(name: str):
    try:
        return _public_getattr(name)
    except AttributeError:
        if name.startswith("__"):
            raise
    for module in _MOVED_FROM:
        mod = importlib.import_module(f"{__name__}.{module}")
        if hasattr(mod, name):
            warnings.warn(f"calib.report.{name} is deprecated: use {mod.__name__}.{name}", DeprecationWarning,
                          stacklevel=2)
            return getattr(mod, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["summary", "write_report"]
