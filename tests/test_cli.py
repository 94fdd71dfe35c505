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
