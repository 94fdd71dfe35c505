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
    # config.toml keeps the 5000 asked for, the checkpoint the 500 // 10 the run used: a
    # setting the learner fits to its run (RUN_ADJUSTED) is no edit, and the run resumes
    assert "learning_starts = 5000" in (tmp_path / "run" / "config.toml").read_text()
    code = main(["train", "dqn", "--resume", str(tmp_path / "run"), "--steps", "700", "--quiet"])
    assert code == 0, capsys.readouterr().err


def test_a_gymnasium_warning_loses_its_colour_codes(capsys):
    # Gymnasium colours its logger's warnings; on a warning: line they are noise
    assert main(["solve", "Taxi-v3"]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err
    assert "warning: The environment Taxi-v3 is out of date" in err
    assert "did you mean Taxi-v4" in err


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        # a flag is never abbreviated: --lr is not --lr-schedule
        (["train", "dqn", "--env", "CartPole-v1", "--lr", "1e-3"],
         "markovrl train dqn: unrecognized arguments: --lr 1e-3; did you mean --learning-rate"),
        (["train", "ppo", "--total-timesteps", "100"], "did you mean --steps?"),
        (["eval", "RUN", "--episode", "3"], "did you mean --episodes?"),
        # a flag after a subcommand is answered by that subcommand, not by `markovrl`
        (["solve", "FrozenLake-v1", "--gama", "0.9"],
         "markovrl solve: unrecognized arguments: --gama 0.9; did you mean --gamma? "
         "(see: markovrl solve --help)"),
        (["chain", "P.csv", "--statonary"], "did you mean --stationary?"),
        (["solve", "FrozenLake-v1", "extra"], "markovrl solve: unrecognized arguments: extra ("),
    ],
)  # fmt: skip
def test_an_unknown_flag_is_named_with_the_flags_it_is_close_to(capsys, argv, says):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err


def test_env_kwargs_written_as_key_value_pairs_are_shown_as_json(capsys):
    assert main(["solve", "FrozenLake-v1", "--env-kwargs", "map_name=8x8,is_slippery=false"]) == 2
    err = capsys.readouterr().err
    assert """write it as JSON: --env-kwargs '{"map_name": "8x8", "is_slippery": false}'""" in err
