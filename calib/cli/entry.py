"""Command line: ``calib identify``, ``simulate``, ``sockets``, ``compensate``, ``report``, ``plan``,
``export``, ``demo``, ``robots``.

A thin layer over the Python API: :mod:`calib.cli.parser` (the options, as a table),
:mod:`calib.cli.commands` (each command: parse, call, print). Errors derived from
:class:`calib.exceptions.CalibError` become one line ``error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings
from collections.abc import Sequence

from .._util.output import Terminated
from ..exceptions import CalibError, CalibWarning
from .parser import build_parser


def _terminate(signum, frame):
    raise Terminated


_SHOW_WARNING = warnings.showwarning


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A :class:`calib.exceptions.CalibWarning` as one line ``warning: ...`` on stderr; others as Python shows them."""
    if issubclass(category, CalibWarning):
        print(f"warning: {' '.join(str(message).splitlines())}", file=sys.stderr)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """The option strings of every subcommand that take a value."""
    found = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= _value_options(sub)
        if action.option_strings and action.nargs != 0:
            found |= set(action.option_strings)
    return found


def _negative_values(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[str]:
    """``--opt -0.03,0.02,0.05`` as ``--opt=-0.03,0.02,0.05`` for an option that takes a value:
    argparse takes a value starting with ``-`` for an option unless it is a single number, so
    negative first values of a list (``--tool-offset``, ``--home``, ``--box``) were refused with
    "expected one argument". No calib option starts with ``-`` and a digit or a point."""
    import re

    takes_value = _value_options(parser)
    out: list[str] = []
    for a in argv:
        if out and out[-1] in takes_value and re.match(r"^-\.?\d", a):
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input or failed calibration, 130
    Ctrl-C, 143 SIGTERM: both leave nothing written)."""
    parser = build_parser()
    args = parser.parse_args(_negative_values(parser, sys.argv[1:] if argv is None else list(argv)))
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)  # clean up like Ctrl-C
    try:
        with warnings.catch_warnings():  # the API's CalibWarning is the command line's "warning: ..." line
            warnings.simplefilter("always", CalibWarning)
            warnings.showwarning = _show_warning
            return args.func(args)
    except CalibError as e:
        from ..exceptions import OutputExistsError

        text = e.for_command_line() if isinstance(e, OutputExistsError) else str(e)
        print(f"error: {' '.join(text.splitlines())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing written", file=sys.stderr)
        return 130
    except Terminated:
        print("terminated; nothing written", file=sys.stderr)
        return 143
    except BrokenPipeError:  # stdout closed early (| head): outputs are complete or absent, stay quiet
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        except (OSError, ValueError, AttributeError):
            pass
        return 141
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


