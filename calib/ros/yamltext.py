"""YAML scalars written by hand (calib export's files are a few dozen lines: no YAML library needed).

Floats are written at full precision (``repr``: the shortest text that reads back as the same double)
in a form that YAML 1.1 readers (PyYAML, which xacro uses) and YAML 1.2 readers (yaml-cpp) both take
for a float: with a decimal point in the mantissa (PyYAML reads ``1e-05`` as a *string*) and a signed
exponent, so ``1e-05`` is written ``1.0e-05``. Keys that are not plain identifiers and every string
value are written double-quoted with JSON escapes, which both YAML versions read as written.
"""

from __future__ import annotations

import json
import math
import re

_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
#: YAML 1.1 words a plain key must not be (they would read as booleans or null)
_RESERVED = {"y", "n", "yes", "no", "on", "off", "true", "false", "null"}


def yaml_float(v: float) -> str:
    """``v`` as a YAML float that reads back bit for bit (e.g. ``0.0``, ``-0.612``, ``1.0e-05``).

    Raises:
        ValueError: ``v`` is not finite (nothing calib exports may be).
    """
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"not a finite number: {v!r}")
    text = repr(v)
    mantissa, e, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + (e + exponent if e else "")


def yaml_string(s: str) -> str:
    """``s`` as a double-quoted YAML scalar (JSON escapes)."""
    return json.dumps(str(s))


def yaml_key(s: str) -> str:
    """``s`` as a mapping key: plain when it is an identifier YAML reads as that string, else quoted."""
    s = str(s)
    return s if _PLAIN_KEY.match(s) and s.lower() not in _RESERVED else yaml_string(s)


def yaml_list(values) -> str:
    """A flow sequence of floats, ``[x, y, z]``."""
    return "[" + ", ".join(yaml_float(v) for v in values) + "]"
