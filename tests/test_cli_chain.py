"""Tests of ``markovrl chain``: the text's matrix refused, the corrected one analysed."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from markovrl.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TEXT = str(EXAMPLES / "text_chain.csv")
CORRECTED = str(EXAMPLES / "text_chain_corrected.csv")
CORRECTED_JSON = str(EXAMPLES / "text_chain_corrected.json")
_MAIN = "import sys; from markovrl.cli import main; sys.exit(main())"


def test_text_matrix_is_refused_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chain", TEXT]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("error: ")
    assert "row 3 (state 2) sums to 0.75, not 1" in lines[0]
    assert "Traceback" not in err


def test_text_matrix_refused_with_text_labels(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chain", TEXT, "--states", "1", "2", "3"]) == 2
    assert "row 3 sums to 0.75, not 1" in capsys.readouterr().err


def test_refusal_as_a_subprocess() -> None:
    script = Path(sys.executable).parent / "markovrl"  # the installed entry point
    cmd = [str(script)] if script.exists() else [sys.executable, "-c", _MAIN]
    proc = subprocess.run(
        [*cmd, "chain", TEXT],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("error: ") and "row 3" in proc.stderr and "0.75" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_reader_that_leaves_early_ends_the_command_quietly() -> None:
    """``markovrl chain FILE --walk N | head -1``: the pipe closes under a long walk's
    output; the command ends as a Unix tool ended by SIGPIPE (status 141), no error line."""
    script = Path(sys.executable).parent / "markovrl"
    cmd = [str(script)] if script.exists() else [sys.executable, "-c", _MAIN]
    proc = subprocess.Popen(
        [*cmd, "chain", CORRECTED, "--walk", "100000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()  # what head does after its line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert first.startswith(b"P (3 states")
    assert err == ""


def test_stationary_names_the_transient_states_it_gives_no_mass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # state a is left at once and never re-entered: pi = (0, 1/2, 1/2), and the output
    # says where the missing mass went rather than leave pi(a) out without a word
    f = tmp_path / "leave.csv"
    f.write_text("a,b,c\n0,1,0\n0,1/2,1/2\n0,1/2,1/2\n")
    assert main(["chain", str(f), "--stationary"]) == 0
    out = capsys.readouterr().out
    assert "pi(b) = 0.5  pi(c) = 0.5" in out and "pi(a)" not in out
    assert "pi = 0 on the transient state a" in out
    # gambler's ruin: two absorbing classes, each with its own pi; both leave 1 and 2 empty
    f.write_text("1,0,0,0\n1/2,0,1/2,0\n0,1/2,0,1/2\n0,0,0,1\n")
    assert main(["chain", str(f)]) == 0
    out = capsys.readouterr().out
    assert "one per recurrent class" in out
    assert "pi = 0 on the 2 transient states: 1, 2" in out
    # an irreducible chain has no such line
    assert main(["chain", CORRECTED]) == 0
    assert "transient" not in capsys.readouterr().out


def test_stationary_of_the_corrected_chain(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chain", CORRECTED, "--stationary"]) == 0
    out = capsys.readouterr().out
    # pi = (6/16, 3/16, 7/16), labelled with the text's states
    assert "pi(1) = 0.375" in out and "pi(2) = 0.1875" in out and "pi(3) = 0.4375" in out
    assert "0.6667" in out  # the matrix table


def test_json_is_one_object_with_everything(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["chain", CORRECTED_JSON, "--json", "--walk", "20", "--start", "1", "--seed", "5"]
    assert main([*args, "--stationary", "--n-step", "2", "--classify"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    obj = json.loads(out)
    assert obj["states"] == [1, 2, 3]
    np.testing.assert_allclose(obj["stationary"][0]["pi"], [6 / 16, 3 / 16, 7 / 16], atol=1e-12)
    P = np.array(obj["P"])
    np.testing.assert_allclose(obj["n_step"]["P"], P @ P)
    walk = obj["walk"]["states"]
    assert len(walk) == 21 and walk[0] == 1
    # the walk only takes possible transitions and its reported probability is their product
    prob = np.prod([P[a - 1, b - 1] for a, b in itertools.pairwise(walk)])
    assert obj["walk"]["probability"] == pytest.approx(prob) and prob > 0
    assert obj["classification"]["irreducible"] is True
    # the same seed gives the same walk
    assert main([*args]) == 0
    assert json.loads(capsys.readouterr().out)["walk"]["states"] == walk


def test_walk_is_printed_as_the_text_writes_it(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chain", CORRECTED, "--walk", "4", "--start", "1", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    line = next(ln.strip() for ln in out.splitlines() if "->" in ln)
    states = [int(s) for s in line.split(" -> ")]
    assert len(states) == 5 and states[0] == 1


def test_classify_absorbing_chain(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "ruin.csv"
    f.write_text("1,0,0,0\n1/2,0,1/2,0\n0,1/2,0,1/2\n0,0,0,1\n")
    assert main(["chain", str(f), "--classify", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["classification"]["absorbing_states"] == [0, 3]
    assert obj["classification"]["transient_states"] == [1, 2]
    assert obj["classification"]["classes"][1] == {
        "states": [1, 2],
        "recurrent": False,
        "period": 2,
        "cyclic_classes": [[1], [2]],
    }


def test_bad_start_and_missing_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chain", CORRECTED, "--walk", "3", "--start", "9"]) == 2
    assert "'9' is not a state" in capsys.readouterr().err
    assert main(["chain", "no/such/chain.csv"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "chain.png"
    assert main(["chain", CORRECTED, "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------- untrusted files: one line
def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _MAIN, *args], capture_output=True, text=True, timeout=timeout
    )


def _one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("huge.csv", "1e999999999,0\n0,1\n", "row 1, column 1: '1e999999999' is too large"),
        ("tiny.csv", "1e-999999999,1\n0,1\n", "row 1, column 1: '1e-999999999' is too small"),
        ("over.csv", "1e400,0\n0,1\n", "row 1, column 1: '1e400' is too large for a float64"),
        ("sum.csv", "0.5,0.5000001\n0,1\n", "row 1 (state 0) sums to 1.0000001, not 1"),
        ("latin.csv", b"0.5,0.5\n\xe9,1\n", "is not UTF-8 text (byte 0xe9 at offset 8)"),
        ("deep.json", "[" * 100_000 + "]" * 100_000, "JSON nested too deeply"),
        ("ab.json", '{"P": [[1, 0], [0, 1]], "states": "ab"}', "key 'states' must be a list"),
        (
            "list.json",
            '{"P": [[[1], 0], [0, 1]]}',
            "row 1, column 1: expected a number, got a list",
        ),
        ("int.json", '{"P": [[1, 0], [0, 1]], "states": [1, 2.5]}', "item 2: 2.5 is not a label"),
    ],
)
def test_bad_chain_files_get_one_line_in_a_subprocess(
    tmp_path: Path, name: str, content: str | bytes, needle: str
) -> None:
    f = tmp_path / name
    if isinstance(content, bytes):
        f.write_bytes(content)
    else:
        f.write_text(content)
    line = _one_error_line(_cli("chain", str(f), timeout=30))
    assert str(f) in line and needle in line


def test_bad_paths_and_flags_get_one_line_in_a_subprocess(tmp_path: Path) -> None:
    assert "is a directory" in _one_error_line(_cli("chain", str(tmp_path)))
    assert "/proc/self/mem: cannot be read" in _one_error_line(_cli("chain", "/proc/self/mem"))
    line = _one_error_line(_cli("chain", CORRECTED, "--plot", str(tmp_path)))
    assert f"--plot {tmp_path} is a directory" in line
    line = _one_error_line(_cli("chain", CORRECTED, "--walk", "100000000000"))
    assert "--walk 100000000000: a walk has 0 to 1000000 steps" in line
    assert "--seed -1: a seed is an integer >= 0" in _one_error_line(
        _cli("chain", CORRECTED, "--walk", "3", "--seed", "-1")
    )


def test_bom_is_stripped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "bom.csv"
    f.write_bytes(b"\xef\xbb\xbfsun,rain\n0.9,0.1\n0.5,0.5\n")
    assert main(["chain", str(f), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["states"] == ["sun", "rain"]
    np.testing.assert_allclose(obj["stationary"][0]["pi"], [5 / 6, 1 / 6])


# ----------------------------------------------------------------- the new analyses
def test_fundamental_of_the_drunkards_walk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "drunk.csv"
    f.write_text("1,0,0,0,0\n1/2,0,1/2,0,0\n0,1/2,0,1/2,0\n0,0,1/2,0,1/2\n0,0,0,0,1\n")
    assert main(["chain", str(f), "--fundamental", "--json"]) == 0
    fm = json.loads(capsys.readouterr().out)["fundamental"]
    assert fm["transient"] == [1, 2, 3]
    np.testing.assert_allclose(fm["N"], [[1.5, 1, 0.5], [1, 2, 1], [0.5, 1, 1.5]], atol=1e-14)
    np.testing.assert_allclose(fm["time_to_absorption"], [3, 4, 3], atol=1e-14)
    np.testing.assert_allclose(fm["absorption"]["B"], [[0.75, 0.25], [0.5, 0.5], [0.25, 0.75]])
    assert main(["chain", str(f), "--fundamental"]) == 0
    out = capsys.readouterr().out
    assert "fundamental matrix N = (I - Q)^-1" in out and "t(2) = 4" in out


def test_first_passage_and_z_of_the_land_of_oz(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "oz.csv"
    f.write_text("R,N,S\n1/2,1/4,1/4\n1/2,0,1/2\n1/4,1/4,1/2\n")
    assert main(["chain", str(f), "--first-passage", "--fundamental", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    M = [[0, 4, 10 / 3], [8 / 3, 0, 8 / 3], [10 / 3, 4, 0]]
    np.testing.assert_allclose(obj["first_passage"]["M"], M, atol=1e-12)
    np.testing.assert_allclose(obj["first_passage"]["recurrence"], [2.5, 5, 2.5])
    Z = np.array([[86, 3, -14], [6, 63, 6], [-14, 3, 86]]) / 75
    np.testing.assert_allclose(obj["fundamental"]["Z"], Z, atol=1e-12)
    assert main(["chain", str(f), "--hitting", "S", "--json"]) == 0
    hit = json.loads(capsys.readouterr().out)["hitting"]
    assert hit["target"] == ["S"] and hit["probability"] == [1.0, 1.0, 1.0]
    np.testing.assert_allclose(hit["expected_time"], [10 / 3, 8 / 3, 0])


def test_classify_shows_cyclic_classes_and_the_period(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    f = tmp_path / "cyc.csv"  # QuantEcon's: classes {0, 1} (period 2), {2}, {3, 4, 5} (period 3)
    f.write_text(
        "0,1,0,0,0,0\n1,0,0,0,0,0\n1/2,0,0,1/2,0,0\n0,0,0,0,1,0\n0,0,0,0,0,1\n0,0,0,1,0,0\n"
    )
    assert main(["chain", str(f), "--classify"]) == 0
    out = capsys.readouterr().out
    assert "{3, 4, 5}: recurrent, period 3; cyclic classes {3} -> {4} -> {5}" in out
    assert "period of the chain: 6" in out


def test_generator_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "q.json"
    f.write_text(json.dumps({"Q": [[-3, 3], [4, -4]], "states": ["up", "down"]}))
    assert main(["chain", str(f), "--generator", "--time", "0.5", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(obj["stationary"][0]["pi"], [4 / 7, 3 / 7])
    e = np.exp(-7 * 0.5)
    np.testing.assert_allclose(obj["P_t"][0], [(4 + 3 * e) / 7, (3 - 3 * e) / 7], atol=1e-14)
    assert obj["jump_chain"] == [[0.0, 1.0], [1.0, 0.0]]
    assert main(["chain", str(f), "--generator"]) == 0
    assert "pi(up) = 0.571429" in capsys.readouterr().out
    assert main(["chain", CORRECTED, "--generator"]) == 2  # rows sum to 1, not 0
    assert "every row of a generator Q must sum to 0" in capsys.readouterr().err
    assert main(["chain", str(f), "--generator", "--walk", "3"]) == 2
    assert "--walk applies to a discrete-time chain" in capsys.readouterr().err
    assert main(["chain", CORRECTED, "--time", "1"]) == 2
    assert "--time T needs --generator" in capsys.readouterr().err


def test_help_shows_every_new_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["chain", "--help"])
    out = capsys.readouterr().out
    for flag in ("--fundamental", "--first-passage", "--hitting", "--generator", "--time"):
        assert flag in out
    assert "default: 0" in out  # defaults are shown
