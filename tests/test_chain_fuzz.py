"""Fuzz test of ``markovrl chain`` over chain file contents (CSV and JSON).

Every file, however malformed or hostile, ends in exit 0, or exit 2 with exactly one
``error: ...`` line raised on purpose by markovrl (a MarkovRLError, as ``--debug``
shows), within a time bound; never a traceback. Brief by default; the ``slow`` variant
runs many more examples.
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from markovrl.cli import main
from markovrl.errors import MarkovRLError

TIME_BOUND_S = 10.0  # per file, on a loaded 2-core machine; a hang is unbounded

HOSTILE = [
    "1e999999999",
    "1e-999999999",
    "1e400",
    "-1e400",
    "1e-400",
    "nan",
    "inf",
    "-0",
    "1/0",
    "0/0",
    "1/3",
    "9" * 80,
    "1/" + "7" * 70,
    "0x10",
    "1_000",
    "",
    " ",
    "abc",
    "\ufeff0.5",
    "\x00",
    "1e-320",
    "5e-324",
    "-1",
    "2",
    "1.0000001",
    '"0.5"',
    "0.5,0.5",
]


@st.composite
def _stochastic_rows(draw: st.DrawFn) -> list[list[str]]:
    """A genuine transition matrix written with fractions: rows of k/d summing to 1."""
    n = draw(st.integers(1, 5))
    rows = []
    for _ in range(n):
        d = draw(st.integers(1, 6))
        cuts = sorted(draw(st.lists(st.integers(0, d), min_size=n - 1, max_size=n - 1)))
        parts = [b - a for a, b in zip([0, *cuts], [*cuts, d], strict=True)]
        rows.append([str(Fraction(p, d)) for p in parts])
    return rows


_cell = st.one_of(st.sampled_from(HOSTILE), st.sampled_from(["0", "1", "1/2", "0.25"]))
_rows = st.one_of(
    _stochastic_rows(),
    st.lists(st.lists(_cell, min_size=1, max_size=5), min_size=1, max_size=5),
)


@st.composite
def _csv_text(draw: st.DrawFn) -> str | bytes:
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return draw(st.binary(max_size=200))
    if kind == 1:
        return draw(st.text(max_size=200))
    rows = draw(_rows)
    if draw(st.booleans()):  # mutate one cell into a hostile one
        i = draw(st.integers(0, len(rows) - 1))
        j = draw(st.integers(0, len(rows[i]) - 1))
        rows[i][j] = draw(st.sampled_from(HOSTILE))
    lines = [",".join(r) for r in rows]
    if draw(st.booleans()):
        labels = draw(st.lists(st.text("abc12 ,#", max_size=3), max_size=6))
        lines.insert(0, draw(st.sampled_from(["# states: ", ""])) + ",".join(labels))
    text = "\n".join(lines) + draw(st.sampled_from(["", "\n", "\r\n"]))
    return ("\ufeff" + text) if draw(st.booleans()) else text


_json_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.sampled_from(["1/2", "0.5", "1/3", "x", "1e999999999"]),
    st.sampled_from([f"§{i}" for i in range(len(HOSTILE))]),
)
_json_value = st.recursive(
    _json_leaf,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4),
        st.dictionaries(st.sampled_from(["P", "Q", "states", "x"]), kids, max_size=3),
    ),
    max_leaves=20,
)


@st.composite
def _json_text(draw: st.DrawFn) -> str:
    kind = draw(st.integers(0, 5))
    if kind == 0:
        obj: object = draw(_json_value)
    else:
        rows: list[list[object]] = [list(r) for r in draw(_rows)]
        if draw(st.booleans()):
            i = draw(st.integers(0, len(rows) - 1))
            j = draw(st.integers(0, len(rows[i]) - 1))
            rows[i][j] = draw(_json_value)
        obj = {"P": rows}
        if draw(st.booleans()):
            obj["states"] = draw(_json_value)
        if kind == 5:
            obj = rows  # a bare list of rows
    text = json.dumps(obj)
    for i, raw in enumerate(HOSTILE):  # raw (unquoted) number text where a placeholder sits
        if raw and all(c in "0123456789.eE+-" for c in raw):
            text = text.replace(f'"§{i}"', raw)
    if draw(st.booleans()):
        depth = draw(st.sampled_from([10, 5000, 100_000]))
        text = "[" * depth + text + "]" * depth
    return text


_flags = st.lists(
    st.sampled_from(
        ["--classify", "--fundamental", "--first-passage", "--json", "--stationary", "--generator"]
    ),
    max_size=2,
    unique=True,
)


def _run(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


def _check(content: str | bytes, suffix: str, flags: list[str]) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / f"chain{suffix}"
        if isinstance(content, bytes):
            f.write_bytes(content)
        else:
            f.write_bytes(content.encode("utf-8", "surrogatepass"))
        t0 = time.perf_counter()
        rc, out, err = _run(["chain", str(f), *flags])
        assert time.perf_counter() - t0 < TIME_BOUND_S
        assert rc in (0, 2), (rc, err)
        if rc == 0:
            assert err == "" and out
            return
        lines = err.splitlines()
        assert out == "" and len(lines) == 1 and lines[0].startswith("error: "), err
        assert "Traceback" not in err
        # the refusal is one markovrl raises on purpose, not a stray ValueError
        with pytest.raises(MarkovRLError):
            _run(["--debug", "chain", str(f), *flags])


_SETTINGS = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow]}


@settings(max_examples=40, **_SETTINGS)
@given(_csv_text(), _flags)
def test_fuzz_csv_chain_files(content: str | bytes, flags: list[str]) -> None:
    _check(content, ".csv", flags)


@settings(max_examples=40, **_SETTINGS)
@given(_json_text(), _flags)
def test_fuzz_json_chain_files(content: str, flags: list[str]) -> None:
    _check(content, ".json", flags)


@pytest.mark.slow
@settings(max_examples=600, **_SETTINGS)
@given(
    st.one_of(_csv_text().map(lambda c: (c, ".csv")), _json_text().map(lambda c: (c, ".json"))),
    _flags,
)
def test_fuzz_chain_files_long(case: tuple[str | bytes, str], flags: list[str]) -> None:
    _check(case[0], case[1], flags)
