"""How a CSV file is written: its delimiter, its decimal mark, and which of its columns are which.

Spreadsheets and instrument software write the same table in several dialects: ``,`` between
cells and ``.`` in numbers (the default), ``;`` with decimal commas (a German or French locale
spreadsheet, the laser-tracker file of ``data/ur10-laser-tracker/``), tabs. A :class:`Dialect`
is either given or sniffed from the header and the first rows (:func:`sniff`).

A column mapping names, for calib's column keys (``x``, ``y``, ``z``, ``rx``, ``ry``, ``rz``, ...,
see :mod:`calib.data.csvread`), the header names a file uses instead (``{"x": "measurement_x"}``). It
is a dict, or a small text file read by :func:`read_column_map`::

    # laser tracker export: calib key = header name
    x = measurement_x
    y = measurement_y

one ``key = name`` per line (spaces around ``=`` are dropped; blank lines and lines starting
with ``#`` are skipped).
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

from ..exceptions import DataError, InputFileError

#: Delimiters sniffed, in order of preference when several fit.
DELIMITERS = (",", ";", "\t")
#: Rows after the header that the sniffer reads.
SNIFF_ROWS = 5
_COMMA_NUMBER = re.compile(r"^[+-]?\d+,\d*([eE][+-]?\d+)?$")
_NAMES = {",": "','", ";": "';'", "\t": "tab"}


@dataclass(frozen=True)
class Dialect:
    """A CSV dialect: ``delimiter`` among :data:`DELIMITERS`, ``decimal`` ``"."`` or ``","``."""

    delimiter: str = ","
    decimal: str = "."

    def __post_init__(self) -> None:
        if self.delimiter not in DELIMITERS:
            raise DataError(f"delimiter must be one of ',', ';' or a tab, got {self.delimiter!r}")
        if self.decimal not in (".", ","):
            raise DataError(f"decimal must be '.' or ',', got {self.decimal!r}")
        if self.decimal == self.delimiter:
            raise DataError("a decimal comma needs another delimiter (';' or a tab)")

    def number(self, cell: str) -> float:
        """The cell as a float (empty: NaN). With a decimal comma, a ``.`` in a number is refused
        (``1.234`` may be a thousands separator there).

        Raises:
            ValueError: not a number in this dialect.
        """
        s = cell.strip()
        if not s:
            return float("nan")
        if self.decimal == ",":
            if "." in s:
                raise ValueError(f"{s!r} has a '.' but the decimal mark is ','")
            s = s.replace(",", ".")
        return float(s)

    def describe(self) -> str:
        return f"delimiter {_NAMES[self.delimiter]}, decimal {self.decimal!r}"


def parse_delimiter(s: str) -> str:
    """``,``, ``;``, a tab or the words ``comma``, ``semicolon``, ``tab`` (``\\t`` too) as the
    delimiter character.

    Raises:
        DataError: anything else.
    """
    words = {"comma": ",", "semicolon": ";", "tab": "\t", "\\t": "\t"}
    d = words.get(s.lower(), s)
    if d not in DELIMITERS:
        raise DataError(f"delimiter must be ',', ';' or tab, got {s!r}")
    return d


def sniff(lines: list[str], delimiter: str | None = None, decimal: str | None = None) -> Dialect:
    """The dialect of a table from its header and first rows (``lines``: data lines, comments and
    blank lines already left out). A given ``delimiter`` or ``decimal`` is kept.

    The delimiter is the one of :data:`DELIMITERS` that splits the header into the most cells
    (at least 2) with every sniffed row the same length (``,`` when none does: the reader then
    reports the row that differs). The decimal mark is ``,`` when the delimiter is not ``,`` and
    a sniffed cell is a number written with a comma (``-0,5``, ``1,2e-3``), else ``.``.
    """
    head = lines[: SNIFF_ROWS + 1]
    if delimiter is None:
        best, width = ",", 1
        for d in DELIMITERS:
            rows = list(csv.reader(io.StringIO("\n".join(head)), delimiter=d))
            n = len(rows[0]) if rows else 0
            if n > width and all(len(r) == n for r in rows):
                best, width = d, n
        delimiter = best
    if decimal is None:
        decimal = "."
        if delimiter != ",":
            rows = list(csv.reader(io.StringIO("\n".join(head[1:])), delimiter=delimiter))
            if any(_COMMA_NUMBER.match(c.strip()) for r in rows for c in r):
                decimal = ","
    return Dialect(delimiter, decimal)


def parse_column_map(text: str, source: str = "column map") -> dict[str, str]:
    """``key = name`` lines (module docstring) as a dict.

    Raises:
        DataError: a line without ``=``, an empty key or name, a key given twice (naming the line).
    """
    out: dict[str, str] = {}
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        key, eq, name = (p.strip() for p in s.partition("="))
        if not eq or not key or not name:
            raise DataError(f"{source}: line {i}: expected 'key = column name', got {s!r}")
        if key in out:
            raise DataError(f"{source}: line {i}: key {key!r} given twice")
        out[key] = name
    return out


def read_column_map(path: str | Path) -> dict[str, str]:
    """A column mapping file (module docstring).

    Raises:
        InputFileError: missing, unreadable, not a regular file, not UTF-8.
        DataError: see :func:`parse_column_map`.
    """
    from .._util.files import MAX_TEXT_BYTES, read_text

    return parse_column_map(read_text(path, MAX_TEXT_BYTES), str(path))


def read_rows(path: Path, delimiter: str | None = None, decimal: str | None = None):
    """A CSV file's non-blank, non-``#`` rows (cells as text), their file lines (1-based) and its
    dialect (``delimiter``, ``decimal`` kept when given, else sniffed).

    Raises:
        InputFileError: unreadable, not UTF-8, or not CSV.
    """
    from .._util.files import MAX_DATA_BYTES, read_text

    text = read_text(path, MAX_DATA_BYTES)
    data = [s for s in text.splitlines() if s.strip() and not s.lstrip().startswith("#")]
    dialect = sniff(data, delimiter, decimal)
    rows, lines = [], []
    try:
        reader = csv.reader(io.StringIO(text, newline=""), delimiter=dialect.delimiter)
        for r in reader:
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#"):
                rows.append(r)
                lines.append(reader.line_num)
    except csv.Error as e:
        raise InputFileError(path, f"not a readable CSV file: {e}") from e
    return rows, lines, dialect
