"""Campaigns with a known truth: :func:`simulate` (:mod:`.campaigns`: random or the seed paper's
errors, narrow spans, joint-space terms, payloads, fixed points) and rendered camera campaigns
(:mod:`.rendering`: a printed board seen through a camera model, for ``calib simulate --camera``)."""

from __future__ import annotations

from .._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "simulate": "campaigns",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC)

__all__ = ["simulate"]
