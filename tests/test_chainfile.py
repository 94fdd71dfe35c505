"""Tests of markovrl.chainfile: chain files are untrusted data, read in bounded time and memory."""

from __future__ import annotations

import json
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from markovrl.chainfile import MAX_CELLS, parse_number, read_chain_file
from markovrl.errors import ChainFileError
from markovrl.markov import MarkovChain


def _write(tmp_path: Path, name: str, data: str | bytes) -> Path:
    f = tmp_path / name
    if isinstance(data, bytes):
        f.write_bytes(data)
    else:
        f.write_text(data)
    return f


@pytest.mark.parametrize(
    ("cell", "needle"),
    [
        ("1e999999999", "'1e999999999' is too large for a float64"),
        ("1e-999999999", "'1e-999999999' is too small for a float64"),
        ("1e400", "'1e400' is too large for a float64"),
        ("-1e-400", "too small for a float64"),
        ("1" + "0" * 100_000, "a number of 100001 characters"),
        ("1/" + "3" * 10_000, "a number of 10002 characters"),
        ("1/0", "a fraction with denominator 0"),
        ("1/2/3", "a fraction is two integers"),
        ("nan", "'nan' is not a finite number"),
        ("-Infinity", "not a finite number"),
        ("1_0", "'1_0' is not a number"),
        ("0x10", "'0x10' is not a number"),
    ],
)
def test_hostile_numbers_are_refused_at_once_naming_the_cell(
    tmp_path: Path, cell: str, needle: str
) -> None:
    f = _write(tmp_path, "c.csv", f"0.5,{cell}\n0,1\n")
    t0 = time.perf_counter()
    with pytest.raises(ChainFileError) as exc:
        read_chain_file(f)
    assert time.perf_counter() - t0 < 1.0
    msg = str(exc.value)
    assert msg.startswith(f"{f}: row 1, column 2: ") and needle in msg
    assert len(msg) < 300  # a long cell is shown cut short


def test_json_numbers_are_bounded_too(tmp_path: Path) -> None:
    for text, needle in (
        ("1e999999999", "'1e999999999' is too large"),
        ("1e400", "'1e400' is too large"),
        ("1e-400", "too small"),
        ("1" * 5000, "a number of 5000 digits"),
        ("NaN", "'NaN' is not a finite number"),
    ):
        f = _write(tmp_path, "c.json", '{"P": [[0.5, ' + text + "], [0, 1]]}")
        t0 = time.perf_counter()
        with pytest.raises(ChainFileError, match=r"c.json: key 'P': row 1, column 2: ") as exc:
            read_chain_file(f)
        assert needle in str(exc.value) and time.perf_counter() - t0 < 1.0


def test_numbers_that_fit_are_read_exactly() -> None:
    assert parse_number("1/3", "x") == 1 / 3
    assert parse_number(" 2.5e-3 ", "x") == 0.0025
    assert parse_number("5e-324", "x") == 5e-324  # the least subnormal is a real number
    assert parse_number("0e999999999", "x") == 0.0  # zero is zero at any exponent
    assert parse_number("-0.0", "x") == 0.0
    assert parse_number(3, "x") == 3.0
    with pytest.raises(ChainFileError, match="x: expected a number, got a list"):
        parse_number([1], "x")
    with pytest.raises(ChainFileError, match="x: expected a number, got true"):
        parse_number(True, "x")


def test_size_limits_are_clear(tmp_path: Path) -> None:
    f = _write(tmp_path, "big.csv", "0.5,0.5\n0.5,0.5\n" * 10)
    with pytest.raises(ChainFileError, match=r"big.csv is larger than 100 bytes, the limit"):
        read_chain_file(f, max_bytes=100)
    # the default cell limit: one row of 5000 columns is refused before any other row
    f = _write(tmp_path, "wide.csv", ",".join(["0"] * 5000) + "\n")
    with pytest.raises(
        ChainFileError,
        match=rf"a 5000 x 5000 matrix has 25000000 entries, more than the limit of {MAX_CELLS}",
    ):
        read_chain_file(f)
    f = _write(tmp_path, "wide.json", json.dumps([[0] * 3] * 3))
    with pytest.raises(
        ChainFileError, match="a 3 x 3 matrix has 9 entries, more than the limit of 4"
    ):
        read_chain_file(f, max_cells=4)
    f = _write(tmp_path, "tall.csv", "1\n1\n")
    with pytest.raises(ChainFileError, match="row 2: more rows than the 1 columns"):
        read_chain_file(f)


def test_memory_is_proportional_to_the_matrix(tmp_path: Path) -> None:
    n = 200
    rng = np.random.default_rng(0)
    P = rng.random((n, n))
    P /= P.sum(axis=1, keepdims=True)
    f = tmp_path / "m.csv"
    f.write_text("\n".join(",".join(repr(float(x)) for x in row) for row in P) + "\n")
    text_bytes = f.stat().st_size  # about 20 bytes a cell
    tracemalloc.start()
    try:
        matrix, _ = read_chain_file(f)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(matrix, P)
    # the bytes and the text (about 2x the file), the matrix and its buffer (16 bytes a
    # cell), one row of cells at a time; never the ~49x the file of a list of lists
    assert peak < 2.5 * text_bytes + 20 * n * n, (peak, text_bytes)
    # JSON is parsed whole, one float object a cell: still a few times the text
    g = tmp_path / "m.json"
    g.write_text(json.dumps({"P": P.tolist()}))
    tracemalloc.start()
    try:
        matrix, _ = read_chain_file(g)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(matrix, P)
    assert peak < 4 * g.stat().st_size + 20 * n * n, (peak, g.stat().st_size)


def test_encoding_bom_and_file_kinds(tmp_path: Path) -> None:
    f = _write(tmp_path, "bom.csv", b"\xef\xbb\xbf0.5,0.5\n0,1\n")
    np.testing.assert_array_equal(read_chain_file(f)[0], [[0.5, 0.5], [0, 1]])
    f = _write(tmp_path, "bomstates.csv", b"\xef\xbb\xbfsun,rain\n0.5,0.5\n0,1\n")
    assert read_chain_file(f)[1] == ["sun", "rain"]
    f = _write(tmp_path, "latin.csv", "0.5,0.5\n0,1 # café\n".encode("latin-1"))
    with pytest.raises(ChainFileError, match=rf"{f} is not UTF-8 text \(byte 0xe9 at offset 17\)"):
        read_chain_file(f)
    with pytest.raises(ChainFileError, match=rf"{tmp_path} is a directory"):
        read_chain_file(tmp_path)
    with pytest.raises(ChainFileError, match=r"no such file: .*nothing.csv"):
        read_chain_file(tmp_path / "nothing.csv")
    with pytest.raises(ChainFileError, match="/proc/self/mem: cannot be read"):
        read_chain_file("/proc/self/mem")
    f = _write(tmp_path, "nul.csv", "0.5,0.5\x00\n0,1\n")
    with pytest.raises(ChainFileError, match=r"nul.csv: "):
        read_chain_file(f)


@pytest.mark.parametrize(
    ("obj", "needle"),
    [
        ({"P": [[1]], "states": "a"}, "key 'states' must be a list of labels .*got a string"),
        ({"P": [[1]], "states": [[1]]}, r"key 'states', item 1: a list is not a label"),
        ({"P": [[1]], "states": [1.5]}, r"key 'states', item 1: 1.5 is not a label"),
        ({"P": [[1]], "states": [True]}, r"key 'states', item 1: true is not a label"),
        ({"P": [[0.5, [0.5]], [0, 1]]}, r"key 'P': row 1, column 2: expected a number, got a list"),
        ({"P": [[0.5, None], [0, 1]]}, r"row 1, column 2: expected a number, got null"),
        ({"P": [[0.5, {}], [0, 1]]}, r"row 1, column 2: expected a number, got an object"),
        ({"P": [1, 2]}, r"key 'P': row 1 must be a list of numbers"),
        ({"P": [[1, 0]]}, r"row 1 has 2 entries; a 1-row matrix needs 1"),
        ({"P": "ab"}, r"key 'P': the matrix must be a non-empty list of rows"),
        ({"P": [[1]], "p": 1}, r"unknown key 'p'"),
        ({"states": [1]}, r"a JSON chain needs a key 'P'"),
        (7, r"the matrix must be a non-empty list of rows"),
    ],
)
def test_json_shapes_are_named(tmp_path: Path, obj: object, needle: str) -> None:
    f = _write(tmp_path, "c.json", json.dumps(obj))
    with pytest.raises(ChainFileError, match=rf"c.json: .*{needle}"):
        read_chain_file(f)


def test_deeply_nested_json_is_one_error(tmp_path: Path) -> None:
    f = _write(tmp_path, "deep.json", "[" * 200_000 + "]" * 200_000)
    with pytest.raises(ChainFileError, match=r"deep.json: JSON nested too deeply"):
        read_chain_file(f)
    f = _write(tmp_path, "bad.json", '{"P": [[1]')
    with pytest.raises(ChainFileError, match=r"bad.json is not valid JSON"):
        read_chain_file(f)


def test_matrix_errors_from_a_file_name_the_file(tmp_path: Path) -> None:
    f = _write(tmp_path, "sum.csv", "0.5,0.5000001\n0,1\n")
    with pytest.raises(
        ChainFileError, match=rf"{f}: every row .* row 1 \(state 0\) sums to 1.0000001, not 1"
    ):
        MarkovChain.from_file(f)
    f = _write(tmp_path, "labels.json", json.dumps({"P": [[1]], "states": ["a", "b"]}))
    with pytest.raises(ChainFileError, match=r"labels.json: 2 state labels for a 1x1 matrix"):
        MarkovChain.from_file(f)


def test_a_labelled_table_as_pandas_writes_it_is_the_same_chain(tmp_path: Path) -> None:
    """pandas' ``DataFrame.to_csv`` of P (an empty corner, each row led by its state)
    reads as the plain matrix with those labels. The text's corrected chain has
    pi_2 = pi_1 / 2 and pi_3 / 2 = pi_1 / 4 + (2/3) pi_2, so pi = (3/8, 3/16, 7/16)."""
    rows = [["1/4", "1/2", "1/4"], ["1/3", "0", "2/3"], ["1/2", "0", "1/2"]]
    plain = _write(
        tmp_path, "plain.csv", "sun,rain,snow\n" + "".join(",".join(r) + "\n" for r in rows)
    )
    table = _write(
        tmp_path,
        "table.csv",
        ",sun,rain,snow\n"
        + "".join(
            f"{s},{','.join(r)}\n" for s, r in zip(("sun", "rain", "snow"), rows, strict=True)
        ),
    )
    p1, l1 = read_chain_file(plain)
    p2, l2 = read_chain_file(table)
    np.testing.assert_array_equal(p1, p2)
    assert l1 == l2 == ["sun", "rain", "snow"]
    pi = MarkovChain.from_file(table).stationary_distribution()
    np.testing.assert_allclose(pi, [3 / 8, 3 / 16, 7 / 16], rtol=1e-14)
    # integer states, as to_csv writes a default index: the corner says the rows are labelled
    ints = _write(tmp_path, "ints.csv", ",0,1\n0,0.5,0.5\n1,0.2,0.8\n")
    p3, l3 = read_chain_file(ints)
    np.testing.assert_array_equal(p3, [[0.5, 0.5], [0.2, 0.8]])
    assert l3 == [0, 1]
    # a header whose corner says "from": the rows still begin with text
    named = _write(tmp_path, "from.csv", "from,a,b\na,0.5,0.5\nb,0.2,0.8\n")
    assert read_chain_file(named)[1] == ["a", "b"]


def test_what_pandas_to_csv_writes_is_read_back(tmp_path: Path) -> None:
    """A transition matrix kept as a pandas DataFrame (states as index and columns),
    saved with ``to_csv``: the file markovrl reads is the same matrix, the same labels."""
    pd = pytest.importorskip("pandas")
    oz = MarkovChain.from_file(
        Path(__file__).resolve().parents[1] / "examples" / "land_of_oz_chain.csv"
    )
    labels = list(oz.states)
    f = tmp_path / "oz_table.csv"
    pd.DataFrame(oz.P, index=labels, columns=labels).to_csv(f)
    P, read = read_chain_file(f)
    np.testing.assert_array_equal(P, oz.P)
    assert read == labels == ["R", "N", "S"]


def test_a_labelled_table_must_list_its_states_alike(tmp_path: Path) -> None:
    f = _write(tmp_path, "swapped.csv", ",a,b\nb,0.5,0.5\na,0.2,0.8\n")
    with pytest.raises(
        ChainFileError, match=r"swapped.csv: row 1 is labelled 'b' but column 1 is 'a'"
    ):
        read_chain_file(f)
    f = _write(tmp_path, "cell.csv", ",a,b\na,0.5,x\nb,0.2,0.8\n")  # the file's own column
    with pytest.raises(ChainFileError, match=r"cell.csv: row 1, column 3: 'x' is not a number"):
        read_chain_file(f)


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ("0.5;0.5\n0.2;0.8\n", "semicolons"),  # read alone, its first line is one label
        ("0,5;0,5\n0,2;0,8\n", "semicolons"),  # decimal commas: the cells 0, 5;0 and 5
        ("0.5\t0.5\n0.2\t0.8\n", "tabs"),
        ("0.5 0.5\n0.2 0.8\n", "spaces"),
    ],
)
def test_a_file_not_separated_by_commas_says_so(tmp_path: Path, text: str, what: str) -> None:
    f = _write(tmp_path, "P.csv", text)
    with pytest.raises(ChainFileError, match=rf"P\.csv: the first line separates .* {what}"):
        read_chain_file(f)
    # a label may hold a semicolon or a space: only numbers so separated are refused
    P, labels = read_chain_file(_write(tmp_path, "L.csv", "a;b,c d\n0.5,0.5\n0.2,0.8\n"))
    assert labels == ["a;b", "c d"] and P.tolist() == [[0.5, 0.5], [0.2, 0.8]]


@settings(max_examples=150, deadline=None)
@given(st.text("0123456789.eE+-", min_size=1, max_size=12))
def test_a_row_read_at_once_agrees_with_the_cell_grammar(cell: str) -> None:
    # whole rows of plain decimals are read in one pass; the result must be the one
    # parse_number gives the cell alone (or the same refusal)
    try:
        expected: float | None = parse_number(cell, "x")
    except ChainFileError:
        expected = None
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "c.csv"
        f.write_text(f"{cell},0\n0,1\n")
        try:
            got: float | None = float(read_chain_file(f)[0][0, 0])
        except ChainFileError as exc:
            assert "row 1, column 1" in str(exc)
            got = None
    assert got == expected
