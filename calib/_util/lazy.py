"""Public names of a package imported on first use (PEP 562), so that importing a package, and
``calib --help``, loads no numerical stack before a name that needs it is asked for; and the old
paths of names that moved, which forward to their new modules."""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Callable


def lazy_names(package: str, names: dict[str, str]) -> tuple[Callable, Callable]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` whose public ``names`` (name -> the
    submodule, relative to the package, that defines it) are imported on first use.

    A name that is not public raises AttributeError as a module does."""

    def __getattr__(name: str):
        if name in names:
            value = getattr(importlib.import_module(f"{package}.{names[name]}"), name)
            setattr(sys.modules[package], name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__


def moved_names(old: str, modules: tuple[str, ...], warn_each: bool = False) -> Callable:
    """The ``__getattr__`` of the old path ``old`` (a module of an earlier layout) whose names now
    live in ``modules`` (dotted under calib, searched in order): each name resolves to its new
    module's object; with ``warn_each``, with a :class:`DeprecationWarning` naming that module."""

    def __getattr__(name: str):
        if not name.startswith("__"):
            for module in modules:
                mod = importlib.import_module(f"calib.{module}")
                if hasattr(mod, name):
                    if warn_each:
                        warnings.warn(f"{old}.{name} is deprecated: use {mod.__name__}.{name}", DeprecationWarning,
                                      stacklevel=2)
                    return getattr(mod, name)
        raise AttributeError(f"module {old!r} has no attribute {name!r}")

    return __getattr__
