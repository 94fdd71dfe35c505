"""Chain files (CSV and JSON) read as untrusted data, in bounded time and memory.

A chain file holds a transition matrix ``P`` (text section 1.2: rows are "from",
columns are "to") or, for a continuous-time chain, a generator ``Q``. Users pass such
files around, so reading one never does more work than its size warrants: the file is
refused above :data:`MAX_FILE_BYTES` and the matrix above :data:`MAX_CELLS` entries
before either is built; every number is checked against a small grammar (decimal,
``a/b`` with integers of at most :data:`MAX_NUMBER_CHARS` characters) before it is
converted, so ``1e999999999`` is refused at once instead of building a billion-digit
``Fraction``; a number that does not fit a float64 (``1e400``, or ``1e-400``, which would
silently become an impossible transition) is refused naming its row and column; and the
CSV matrix is accumulated as 8-byte floats row by row, so memory is proportional to the
matrix. Every refusal is a :class:`~markovrl.errors.ChainFileError` naming the file and
the row, column or key.

CSV: one row per line, numbers or fractions such as ``1/3``; lines starting with ``#``
are comments, except ``# states: 1, 2, 3``, which labels the states (a first line of
non-numeric cells, such as ``sun,rain``, does too). A labelled table, as pandas'
``DataFrame.to_csv`` writes one (a header line with an empty corner cell, each row
beginning with its state's label), is read too; its row labels must be its column
labels. JSON: ``{"P": [[...]], "states": [...]}`` (``"Q"`` for a generator) or a bare
list of rows; entries are numbers or fraction strings, labels are strings or integers.
"""

from __future__ import annotations

import codecs
import csv
import json
import math
import os
import re
import stat
from array import array
from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.errors import ChainFileError

__all__ = [
    "JSON_KEYS",
    "MAX_CELLS",
    "MAX_FILE_BYTES",
    "MAX_NUMBER_CHARS",
    "label_from_text",
    "parse_labels",
    "parse_number",
    "read_chain_file",
]

MAX_FILE_BYTES = 64 * 2**20
"""The largest chain file read (64 MiB)."""
MAX_CELLS = 2**24
"""The most matrix entries a chain file may hold (a 4096 x 4096 matrix: 128 MiB as floats)."""
MAX_NUMBER_CHARS = 64
"""The longest number accepted in one cell."""
JSON_KEYS = ("P", "Q", "states", "comment", "description", "name")
"""The keys a JSON chain object may have."""

_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INTEGER = re.compile(r"[+-]?\d+")
_NONZERO_DIGIT = re.compile(r"[1-9]")


def _number(text: str) -> float | str:
    """``text`` as a float, or the reason it is not one (a string)."""
    t = text.strip()
    if len(t) > MAX_NUMBER_CHARS:
        return f"a number of {len(t)} characters (at most {MAX_NUMBER_CHARS} are read)"
    if "/" in t:
        num, _, den = t.partition("/")
        num, den = num.strip(), den.strip()
        if not (_INTEGER.fullmatch(num) and _INTEGER.fullmatch(den)):
            return "not a number (a fraction is two integers, such as 1/3)"
        if int(den) == 0:
            return "a fraction with denominator 0"
        return float(Fraction(int(num), int(den)))  # both under 65 digits: exact, bounded
    if not _DECIMAL.fullmatch(t):
        if t.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            return "not a finite number"
        return "not a number"
    value = float(t)  # correctly rounded, linear in the (bounded) length
    if not math.isfinite(value):
        return "too large for a float64 (at most about 1.8e308)"
    mantissa = t.lower().partition("e")[0]
    if value == 0.0 and _NONZERO_DIGIT.search(mantissa):
        return "too small for a float64 (it would be read as 0, about 5e-324 is the least)"
    return value


def parse_number(cell: Any, where: str) -> float:
    """One matrix entry: a JSON/Python number or text (decimal or ``a/b``), as a float.

    Raises :class:`ChainFileError` naming ``where`` and the value when the cell is not a
    finite number that fits a float64.

    >>> parse_number("1/3", "row 1, column 2") == 1 / 3
    True
    >>> parse_number("1e999999999", "row 1, column 2")
    Traceback (most recent call last):
    ...
    markovrl.errors.ChainFileError: row 1, column 2: '1e999999999' is too large for a float64 (at most about 1.8e308)
    """
    if isinstance(cell, _BadJsonNumber):
        raise ChainFileError(f"{where}: {cell.text[:40]!r} is {cell.reason}")
    if isinstance(cell, bool) or cell is None:
        raise ChainFileError(f"{where}: expected a number, got {json.dumps(cell)}")
    if isinstance(cell, int | float):
        value = float(cell)
        if not math.isfinite(value):
            raise ChainFileError(f"{where}: {cell!r} is not a finite number")
        return value
    if isinstance(cell, list | dict):
        kind = "a list" if isinstance(cell, list) else "an object"
        raise ChainFileError(f"{where}: expected a number, got {kind}")
    if not isinstance(cell, str):
        raise ChainFileError(f"{where}: expected a number, got {type(cell).__name__}")
    got = _number(cell)
    if isinstance(got, str):
        shown = cell.strip()
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        raise ChainFileError(f"{where}: {shown!r} is {got}")
    return got


def _is_number(text: str) -> bool:
    return not isinstance(_number(text), str)


def label_from_text(text: str) -> Any:
    """A state label from its text: an ``int`` where it reads as one, else the stripped text."""
    t = text.strip()
    if _INTEGER.fullmatch(t) and len(t) <= MAX_NUMBER_CHARS:
        return int(t)
    return t


def parse_labels(values: Iterable[str]) -> list[Any]:
    """Split ``["1,2", "3"]`` into labels ``[1, 2, 3]`` (ints where they read as ints).

    >>> parse_labels(["sun,rain", "snow"])
    ['sun', 'rain', 'snow']
    """
    parts = [p.strip() for v in values for p in str(v).split(",") if p.strip()]
    return [label_from_text(p) for p in parts]


# --------------------------------------------------------------------------- reading
def _read_bytes(path: Path, max_bytes: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            info = os.fstat(fh.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise ChainFileError(f"{path} is not a regular file")
            if info.st_size > max_bytes:
                raise ChainFileError(
                    f"{path} is larger than {max_bytes} bytes, the limit for a chain file"
                )
            data = _read_at_most(fh, info.st_size, max_bytes)
    except ChainFileError:
        raise
    except FileNotFoundError:
        raise ChainFileError(f"no such file: {path}") from None
    except IsADirectoryError:
        raise ChainFileError(f"{path} is a directory, not a chain file") from None
    except OSError as exc:
        raise ChainFileError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ChainFileError(f"{path} is larger than {max_bytes} bytes, the limit for a chain file")
    return data


def _read_at_most(fh: Any, size: int, max_bytes: int) -> bytes:
    """The file's bytes, one more than ``max_bytes`` at most, in one buffer of their size."""
    data = fh.read(size + 1) if size > 0 else b""
    if len(data) <= size and size > 0:
        return bytes(data)
    chunks = [data]  # a file that grows, or one whose size stat does not know (/proc)
    total = len(data)
    while total <= max_bytes:
        chunk = fh.read(min(2**20, max_bytes + 1 - total))
        if not chunk:
            break
        chunks.append(chunk)
        total += len(chunk)
    return b"".join(chunks)


def _decode(data: bytes, path: Path) -> str:
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ChainFileError(
            f"{path} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
        ) from None


def read_chain_file(
    path: str | os.PathLike[str],
    max_bytes: int = MAX_FILE_BYTES,
    max_cells: int = MAX_CELLS,
    key: str = "P",
) -> tuple[np.ndarray, list[Any] | None]:
    """The matrix (a float64 array) and the state labels (or None) of a chain file.

    CSV unless the suffix is ``.json``. ``key`` is the JSON key of the matrix (``"P"``
    for a transition matrix, ``"Q"`` for a generator). Raises :class:`ChainFileError`
    naming the file and the offending row, column, key or value.
    """
    p = Path(path)
    text = _decode(_read_bytes(p, max_bytes), p)
    if p.suffix.lower() == ".json":
        return _parse_json(text, str(p), max_cells, key)
    return _parse_csv(text, str(p), max_cells)


def _square_limit(name: str, n: int, max_cells: int) -> None:
    if n * n > max_cells:
        raise ChainFileError(
            f"{name}: a {n} x {n} matrix has {n * n} entries, more than the limit of "
            f"{max_cells} for a chain file"
        )


_PLAIN_CHARS = re.compile(r"[0-9.eE+-]*")


def _plain_decimals(cells: list[str]) -> list[float] | None:
    """A row of plain decimals, read in one pass; None where any cell needs a closer look.

    On the characters ``0-9 . e E + -`` Python's ``float`` reads exactly the decimal
    grammar of :func:`parse_number`, in time linear in the (bounded) length; a result
    that is infinite, or 0 from a cell with a non-zero digit, sends the row to
    :func:`parse_number`, which names the cell.
    """
    if not _PLAIN_CHARS.fullmatch("".join(cells)):
        return None
    if any(len(c) > MAX_NUMBER_CHARS for c in cells):
        return None
    try:
        row = [float(c) for c in cells]
    except ValueError:
        return None
    for c, x in zip(cells, row, strict=True):
        if x == 0.0:
            if c != "0" and _NONZERO_DIGIT.search(c.lower().partition("e")[0]):
                return None
        elif not math.isfinite(x):
            return None
    return row


def _lines(text: str) -> Iterator[str]:
    """The lines of ``text`` one at a time (``io.StringIO`` would hold a 4-byte-a-char copy)."""
    start = 0
    size = len(text)
    while start < size:
        end = text.find("\n", start)
        end = size if end < 0 else end + 1
        yield text[start:end]
        start = end


def _check_separator(cells: list[str], name: str) -> None:
    """Refuse a first line whose entries are separated by ``;``, a tab or spaces: a chain
    CSV separates them with commas (and writes decimals with a point), so ``0.5;0.5``
    would otherwise be read as one label, and ``0,5;0,5`` as the cells ``0``, ``5;0``, ``5``."""
    for sep, what in ((";", "semicolons"), ("\t", "tabs")):
        split = [c.split(sep) for c in cells if sep in c]
        if split and (len(cells) == 1 or all(_is_number(p) for parts in split for p in parts)):
            raise ChainFileError(
                f"{name}: the first line separates its entries with {what}; a chain CSV "
                "separates them with commas and writes decimals with a point (0.5,0.5)"
            )
    if len(cells) == 1 and len(cells[0].split()) > 1:
        raise ChainFileError(
            f"{name}: the first line separates its entries with spaces; a chain CSV "
            "separates them with commas (0.5,0.5)"
        )


def _is_header(cells: list[str]) -> bool:
    """A first line of labels: no cell is a number (``sun,rain``), or its first cell is
    empty (the corner of a labelled table, as pandas' ``DataFrame.to_csv`` writes it)."""
    return not any(_is_number(c) for c in cells) or (len(cells) > 1 and cells[0] == "")


def _labels_rows(header: list[str], first_row: list[str]) -> bool:
    """Whether the rows of a table under ``header`` each begin with their state's label:
    the header has a corner cell (empty) or a row begins with text, and the first row is
    as long as the header."""
    if len(first_row) != len(header) or len(header) < 2:
        return False
    return header[0] == "" or not _is_number(first_row[0])


def _table_labels(header: list[str], row_labels: list[Any] | None, name: str) -> list[Any]:
    """The states' labels from a header (and a labelled table's first column, which must
    name the same states in the same order: the matrix is square in its states)."""
    if row_labels is None:
        return [label_from_text(c) for c in header]
    columns = [label_from_text(c) for c in header[1:]]
    for i, (r, c) in enumerate(zip(row_labels, columns, strict=False)):
        if r != c:
            raise ChainFileError(
                f"{name}: row {i + 1} is labelled {r!r} but column {i + 1} is {c!r}: "
                "the rows and the columns must list the same states in the same order"
            )
    return columns


def _parse_csv(text: str, name: str, max_cells: int) -> tuple[np.ndarray, list[Any] | None]:
    labels: list[Any] | None = None

    def lines() -> Iterator[str]:
        nonlocal labels
        for ln in _lines(text):
            stripped = ln.strip()
            if stripped.startswith("#"):
                body = stripped.lstrip("#").strip()
                if body.lower().startswith("states:"):
                    labels = parse_labels([body.split(":", 1)[1]])
                continue
            if stripped:
                yield ln

    values = array("d")
    n_cols = 0
    n_rows = 0
    reader = csv.reader(lines())
    header: list[str] | None = None  # the first line, when it holds labels
    row_labels: list[Any] | None = None  # a labelled table's first column
    try:
        for raw in reader:
            cells = [c.strip() for c in raw]
            if n_rows == 0 and header is None:
                _check_separator(cells, name)
            if n_rows == 0 and header is None and _is_header(cells):
                header = cells
                continue
            if n_rows == 0 and header is not None and _labels_rows(header, cells):
                row_labels = []
            if row_labels is not None:
                row_labels.append(label_from_text(cells[0]))
                cells = cells[1:]
            if n_rows == 0:
                n_cols = len(cells)
                _square_limit(name, n_cols, max_cells)
            elif len(cells) != n_cols:
                raise ChainFileError(
                    f"{name}: row {n_rows + 1} has {len(cells)} entries, row 1 has {n_cols}"
                )
            if n_rows == n_cols:
                raise ChainFileError(
                    f"{name}: row {n_rows + 1}: more rows than the {n_cols} columns "
                    "(P must be square)"
                )
            n_rows += 1
            row = _plain_decimals(cells)
            if row is None:  # fractions, or a cell to refuse: cell by cell, with its place
                first = 2 if row_labels is not None else 1  # the file's own column numbers
                row = [
                    parse_number(c, f"{name}: row {n_rows}, column {j + first}")
                    for j, c in enumerate(cells)
                ]
            values.extend(row)
    except csv.Error as exc:
        raise ChainFileError(f"{name}: line {reader.line_num} is not CSV: {exc}") from None
    if n_rows == 0:
        raise ChainFileError(f"{name} holds no matrix rows")
    if header is not None:
        labels = _table_labels(header, row_labels, name)
    matrix = np.frombuffer(values, dtype=np.float64).reshape(n_rows, n_cols)
    return matrix, labels


class _BadJsonNumber:
    """A JSON number that does not fit a float64 (kept to be reported with its row)."""

    __slots__ = ("reason", "text")

    def __init__(self, text: str, reason: str) -> None:
        self.text = text
        self.reason = reason


def _json_number(text: str) -> float | _BadJsonNumber:
    got = _number(text)
    return _BadJsonNumber(text, got) if isinstance(got, str) else got


def _json_int(text: str) -> int | _BadJsonNumber:
    if len(text) > MAX_NUMBER_CHARS:
        return _BadJsonNumber(text, f"a number of {len(text)} digits")
    return int(text)


def _json_constant(text: str) -> _BadJsonNumber:
    return _BadJsonNumber(text, "not a finite number")


def _parse_json(
    text: str, name: str, max_cells: int, key: str
) -> tuple[np.ndarray, list[Any] | None]:
    try:
        obj = json.loads(
            text,
            parse_float=_json_number,
            parse_int=_json_int,
            parse_constant=_json_constant,
        )
    except json.JSONDecodeError as exc:
        raise ChainFileError(f"{name} is not valid JSON: {exc}") from None
    except RecursionError:
        raise ChainFileError(f"{name}: JSON nested too deeply for a chain file") from None
    labels: list[Any] | None = None
    where = name
    if isinstance(obj, dict):
        unknown = [k for k in obj if k not in JSON_KEYS]
        if unknown:
            raise ChainFileError(
                f"{name}: unknown key {unknown[0]!r} (a JSON chain has keys "
                + ", ".join(repr(k) for k in JSON_KEYS)
                + ")"
            )
        if key not in obj:
            hint = ""
            if key == "P" and "Q" in obj:
                hint = " ('Q' holds a generator: read it as one, markovrl chain --generator)"
            elif key == "Q" and "P" in obj:
                hint = " ('P' holds a transition matrix: read it without --generator)"
            raise ChainFileError(f"{name}: a JSON chain needs a key {key!r}{hint}")
        if "states" in obj:
            labels = _json_labels(obj["states"], name)
        where = f"{name}: key {key!r}"
        obj = obj[key]
    if not isinstance(obj, list) or not obj:
        raise ChainFileError(f"{where}: the matrix must be a non-empty list of rows (lists)")
    n = len(obj)
    _square_limit(name, n, max_cells)
    out = np.empty((n, n))
    for i, row in enumerate(obj):
        if not isinstance(row, list):
            raise ChainFileError(f"{where}: row {i + 1} must be a list of numbers")
        if len(row) != n:
            raise ChainFileError(
                f"{where}: row {i + 1} has {len(row)} entries; a {n}-row matrix needs {n} "
                "(P must be square)"
            )
        for j, cell in enumerate(row):
            out[i, j] = parse_number(cell, f"{where}: row {i + 1}, column {j + 1}")
    return out, labels


def _json_labels(value: Any, name: str) -> list[Any]:
    if not isinstance(value, list):
        kind = type(value).__name__ if not isinstance(value, str) else "a string"
        raise ChainFileError(
            f"{name}: key 'states' must be a list of labels (strings or integers); got {kind}"
        )
    for i, lab in enumerate(value):
        if isinstance(lab, bool) or not isinstance(lab, int | str):
            raise ChainFileError(
                f"{name}: key 'states', item {i + 1}: {_show(lab)} is not a label "
                "(a string or an integer)"
            )
    return list(value)


def _show(value: Any) -> str:
    if isinstance(value, _BadJsonNumber):
        return value.text[:40]
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return json.dumps(value)[:40]
