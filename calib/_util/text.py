"""Numbers written for people: a length in the unit its magnitude reads best in."""

from __future__ import annotations

import numpy as np


def length(value: float, digits: int = 4) -> str:
    """A length [m] written in the unit its magnitude reads best in: m, mm, um or nm
    (``length(2.29e-3) == "2.29 mm"``, never "2.29e+03 um")."""
    a = abs(float(value))
    if a == 0 or not np.isfinite(a):
        return f"{value:g} m"
    for scale, unit in ((1.0, "m"), (1e3, "mm"), (1e6, "um")):
        if a * scale >= 1.0:
            return f"{value * scale:.{digits}g} {unit}"
    return f"{value * 1e9:.{digits}g} nm"
