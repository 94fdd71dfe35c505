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
