"""``verify.svg``: the check's per-pose errors beside what the calibration promised, one SVG written as
text (matplotlib's import alone costs about 0.6 s, more than the whole of ``calib verify``).

One bar per pose (its 3-D error after the instrument fit [mm]), grey inside what the calibration saw,
orange for a pose outside its joint ranges or payloads; a line at the check's RMS, a dashed one at the
expected RMS. Self-contained (no script, no external reference), readable by any browser.
"""

from __future__ import annotations

from html import escape

import numpy as np

WIDTH, HEIGHT = 720, 360
LEFT, RIGHT, TOP, BOTTOM = 64, 16, 40, 48


def verification_svg(v, title: str) -> str:
    """The SVG text of a :class:`calib.verification.check.Verification` (module docstring)."""
    mm = 1e3 * np.asarray(v.errors, dtype=float)
    top = max(float(mm.max(initial=0.0)), 1e3 * v.expected.rms, 1e3 * v.rms, 1e-9) * 1.1
    w, h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    n = max(len(mm), 1)
    step = w / n
    outside = {o["pose"] for o in v.outside}

    def y(value: float) -> float:
        return TOP + h * (1.0 - value / top)

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" '
             f'viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="12">',
             f'<rect width="{WIDTH}" height="{HEIGHT}" fill="white"/>',
             f'<text x="{LEFT}" y="20" font-size="14">{escape(title)}</text>']
    for i, value in enumerate(mm):
        color = "#e8820c" if i in outside else "#7f7f7f"
        parts.append(f'<rect x="{LEFT + i * step + 0.1 * step:.2f}" y="{y(value):.2f}" width="{0.8 * step:.2f}" '
                     f'height="{TOP + h - y(value):.2f}" fill="{color}"><title>pose {i}: {value:.4g} mm</title></rect>')
    for value, label, dash, color in ((1e3 * v.rms, f"RMS {1e3 * v.rms:.4g} mm", "", "#1f77b4"),
                                      (1e3 * v.expected.rms, f"expected {1e3 * v.expected.rms:.4g} mm", "6,4",
                                       "#2ca02c")):
        parts.append(f'<line x1="{LEFT}" x2="{LEFT + w}" y1="{y(value):.2f}" y2="{y(value):.2f}" stroke="{color}" '
                     f'stroke-width="2"' + (f' stroke-dasharray="{dash}"' if dash else "") + "/>")
        parts.append(f'<text x="{LEFT + w - 4}" y="{y(value) - 4:.2f}" text-anchor="end" fill="{color}">'
                     f"{escape(label)}</text>")
    for k in range(5):  # the error axis
        value = top * k / 4
        parts.append(f'<line x1="{LEFT - 4}" x2="{LEFT}" y1="{y(value):.2f}" y2="{y(value):.2f}" stroke="black"/>')
        parts.append(f'<text x="{LEFT - 6}" y="{y(value) + 4:.2f}" text-anchor="end">{value:.3g}</text>')
    parts += [f'<line x1="{LEFT}" x2="{LEFT}" y1="{TOP}" y2="{TOP + h}" stroke="black"/>',
              f'<line x1="{LEFT}" x2="{LEFT + w}" y1="{TOP + h}" y2="{TOP + h}" stroke="black"/>',
              f'<text x="{LEFT + w / 2:.1f}" y="{HEIGHT - 12}" text-anchor="middle">check pose (orange: outside the '
              "calibrated joint ranges or payloads)</text>",
              f'<text x="16" y="{TOP + h / 2:.1f}" text-anchor="middle" transform="rotate(-90 16 {TOP + h / 2:.1f})">'
              "error after the instrument fit [mm]</text>", "</svg>"]
    return "\n".join(parts) + "\n"
