"""Reporting: the text summary ``calib identify`` prints (:func:`summary`, :mod:`.text`), the data a
report shows (:mod:`.data`) and its plots and self-contained page (:func:`write_report`,
:mod:`.page`).

``calib.report`` was one module before 0.2; its other names (``PLOTS``, ``plot_accuracy_map``,
``compute``, ...) still resolve here, with a :class:`DeprecationWarning` naming their new module,
for one release.
"""

from __future__ import annotations

from .._util.lazy import lazy_names, moved_names

#: public name -> the module that defines it
_PUBLIC = {
    "summary": "text",
    "write_report": "page",
}

_public_getattr, __dir__ = lazy_names(__name__, _PUBLIC)
#: the old module's other names, in the modules they now live in
_moved_getattr = moved_names(__name__, ("report.page", "report.data"), warn_each=True)


def __getattr__(name: str):
    try:
        return _public_getattr(name)
    except AttributeError:
        return _moved_getattr(name)


__all__ = ["summary", "write_report"]
