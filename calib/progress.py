"""A small, dependency-free progress bar on stderr, drawn only when stderr is a terminal.

    for item in progress(items, label="plots"):
        ...

Nothing is written when the stream is not a TTY (pipes, files, CI logs, tests), so output that
is captured stays clean. The bar is redrawn at most every ``interval`` seconds and erased at the end.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar("T")


def progress(
    items: Iterable[T],
    total: int | None = None,
    label: str = "",
    stream: TextIO | None = None,
    width: int = 30,
    interval: float = 0.1,
) -> Iterator[T]:
    """Yield ``items``, drawing ``label [#####.....] k/n`` on ``stream`` (default ``sys.stderr``).

    Args:
        items: what to iterate over.
        total: number of items (default ``len(items)`` when it has one).
        label: text before the bar.
        stream: where to draw; nothing is drawn unless ``stream.isatty()`` is true.
        width: bar width in characters.
        interval: minimum time between redraws [s].
    """
    stream = sys.stderr if stream is None else stream
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            total = None
    try:
        draw = bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or file-like without isatty
        draw = False
    if not draw:
        yield from items
        return

    last = 0.0
    done = 0

    def render(k: int) -> None:
        if total:
            filled = int(width * min(k, total) / total)
            text = f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {k}/{total}"
        else:
            text = f"\r{label} {k}"
        stream.write(text)
        stream.flush()

    try:
        render(0)
        for item in items:
            yield item
            done += 1
            now = time.monotonic()
            if now - last >= interval or done == total:
                render(done)
                last = now
    finally:
        stream.write("\r" + " " * (len(label) + width + 30) + "\r")  # erase the bar
        stream.flush()
