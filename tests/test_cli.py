"""The command-line frame: one line per user error, exit status 2, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from markovrl import __version__
from markovrl.cli import main


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert __version__ in capsys.readouterr().out


def test_unknown_algorithm_is_one_line(capsys):
    assert main(["train", "q-lerning"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("error: unknown algorithm 'q-lerning'; did you mean q-learning")


def test_planning_is_not_trained(capsys):
    assert main(["train", "dynamic-programming"]) == 2
    assert "markovrl solve" in capsys.readouterr().err


def test_subprocess_error_has_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "markovrl", "train", "nonsense"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("error: ")


def test_a_warning_is_one_warning_line_not_a_source_listing(tmp_path, capsys):
    # the minatar preset's learning_starts (5000) beyond a short budget is shrunk (its
    # short_runs = "shrink"), and the user is told so in one line, not as Python's
    # "file:line: UserWarning" and a line of source
    code = main(["train", "dqn", "--env", "markovrl/MinAtar-Breakout-v0", "--preset", "minatar",
                 "--steps", "500", "--out", str(tmp_path / "run"), "--quiet"])  # fmt: skip
    assert code == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "learning_starts" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: learning_starts 5000 is beyond")
    assert "UserWarning" not in err and ".py:" not in err
