"""Progress on stderr: a bar on a terminal, log lines elsewhere.

    for item in progress(items, label="plots"):
        ...
    with stage("solving"):
        ...

On a terminal the bar is redrawn at most every ``interval`` seconds and erased at the end. When
the stream is not a terminal (a log file, CI, a pipe), nothing is written for work that ends
within :data:`LOG_AFTER` seconds, so captured output of short runs stays clean; longer work
writes one line ``calib: <label>: running, <k>/<n> after <t> s`` every :data:`LOG_INTERVAL`
seconds and ``calib: <label>: done in <t> s`` at its end (a line per stage, with elapsed time).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import TextIO, TypeVar

T = TypeVar("T")

#: Work shorter than this [s] writes no log line when stderr is not a terminal.
LOG_AFTER = 5.0
#: Seconds between two "running" log lines of the same work.
LOG_INTERVAL = 30.0


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or file-like without isatty
        return False


def _log(stream, text: str) -> None:
    try:
        stream.write(f"calib: {text}\n")
        stream.flush()
    except (OSError, ValueError):  # closed stream: progress is never worth an error
        pass


@contextmanager
def stage(label: str, stream: TextIO | None = None):
    """Log a stage of work when stderr is not a terminal: ``calib: <label>: running for <t> s``
    every :data:`LOG_INTERVAL` seconds once it has run :data:`LOG_AFTER` seconds, and ``calib:
    <label>: done in <t> s`` at its end if it ran that long. Nothing on a terminal (the bars of
    :func:`progress` are there)."""
    stream = sys.stderr if stream is None else stream
    if _is_tty(stream):
        yield
        return
    start = time.monotonic()
    stop = threading.Event()
    logged = threading.Event()

    def heartbeat() -> None:
        wait = LOG_AFTER
        while not stop.wait(wait):
            logged.set()
            _log(stream, f"{label}: running for {time.monotonic() - start:.0f} s")
            wait = max(LOG_INTERVAL, 1e-3)

    t = threading.Thread(target=heartbeat, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()
        elapsed = time.monotonic() - start
        if logged.is_set() or elapsed >= LOG_AFTER:
            _log(stream, f"{label}: done in {elapsed:.1f} s")


def progress(
    items: Iterable[T],
    total: int | None = None,
    label: str = "",
    stream: TextIO | None = None,
    width: int = 30,
    interval: float = 0.1,
) -> Iterator[T]:
    """Yield ``items``, drawing ``label [#####.....] k/n`` on ``stream`` (default ``sys.stderr``),
    or, when ``stream`` is not a terminal, log lines (module docstring) for work that lasts.

    Args:
        items: what to iterate over.
        total: number of items (default ``len(items)`` when it has one).
        label: text before the bar.
        stream: where to draw; the bar is drawn only when ``stream.isatty()`` is true.
        width: bar width in characters.
        interval: minimum time between redraws [s].
    """
    stream = sys.stderr if stream is None else stream
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            total = None
    if not _is_tty(stream):
        start = last = time.monotonic()
        done = 0
        of = f"/{total}" if total else ""
        for item in items:
            yield item
            done += 1
            now = time.monotonic()
            if now - start >= LOG_AFTER and (last == start or now - last >= LOG_INTERVAL):
                _log(stream, f"{label}: running, {done}{of} after {now - start:.0f} s")
                last = now
        elapsed = time.monotonic() - start
        if elapsed >= LOG_AFTER:
            _log(stream, f"{label}: done, {done}{of} in {elapsed:.1f} s")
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
