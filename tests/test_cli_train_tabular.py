"""``markovrl train`` and ``markovrl eval`` with the tabular learners, and their bad input."""

from __future__ import annotations

import json

import pytest

from markovrl.cli import main
from markovrl.runs import read_metrics


def test_train_q_learning_on_the_maze_then_eval_reaches_the_goal(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "q-learning", "--env", "markovrl/GridMaze-v0", "--episodes", "5000",
            "--seed", "0", "--out", str(out), "--quiet", "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["backend"] == "compiled" and summary["episodes"] == 5000
    assert (out / "checkpoint" / "arrays.safetensors").exists()
    rows = read_metrics(out)
    assert "truth/q_error_inf" in rows[-1] and "truth/v_greedy_s0" in rows[-1]
    assert main(["eval", str(out), "--episodes", "5", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["success_rate"] == 1.0 and ev["mean_return"] > 1000  # the goal's +1000


@pytest.mark.parametrize("algo", ["sarsa", "expected-sarsa", "monte-carlo", "double-q-learning"])
def test_every_tabular_algorithm_trains_from_the_cli(algo, tmp_path, capsys):
    out = tmp_path / algo
    argv = ["train", algo, "--env", "FrozenLake-v1", "--env-kwargs", '{"is_slippery": false}',
            "--steps", "3000", "--alpha", "0.3", "--gamma", "0.95", "--epsilon", "0.2",
            "--epsilon-schedule", "linear", "--out", str(out), "--quiet", "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 3000
    assert main(["eval", str(out), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev) >= {"mean_return", "std_return", "success_rate"}


def test_preset_runs_the_generic_path_when_asked(tmp_path, capsys):
    out = tmp_path / "g"
    argv = ["train", "q-learning", "--preset", "gridmaze", "--episodes", "50", "--backend",
            "generic", "--out", str(out), "--quiet", "--json"]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["backend"] == "generic"


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--alpha", "1.5"], "alpha=1.5 is outside (0, 1]"),
        (["--alpha", "0"], "alpha=0.0 is outside (0, 1]"),
        (["--epsilon", "-0.2"], "epsilon=-0.2 is outside [0, 1]"),
        (["--gamma", "1.01"], "gamma=1.01 is outside [0, 1]"),
        (["--episodes", "0"], "must be >= 1"),
        (["--epsilon-schedule", "cosine"], "epsilon_schedule"),
    ],
)
def test_bad_settings_are_one_line(extra, needle, tmp_path, capsys):
    argv = ["train", "q-learning", "--env", "markovrl/GridMaze-v0", "--out", str(tmp_path / "x")]
    if "--episodes" not in extra:
        argv += ["--episodes", "10"]
    assert main(argv + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0]


def test_box_observations_are_refused_pointing_to_dqn(tmp_path, capsys):
    argv = ["train", "q-learning", "--env", "CartPole-v1", "--episodes", "5",
            "--out", str(tmp_path / "c")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Box" in err[0] and "dqn" in err[0]


def test_unknown_algorithm_lists_the_known_ones(capsys):
    assert main(["train", "q-learnin", "--env", "FrozenLake-v1", "--episodes", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown algorithm" in err and "q-learning" in err and "monte-carlo" in err


def test_a_runs_config_toml_trains_that_run_again_to_the_bit(tmp_path, capsys):
    # the README: train ALGO --config RUN_DIR/config.toml --out NEW (env, budget and
    # settings from the file; flags beside it win; another algorithm's run is refused)
    first = tmp_path / "first"
    argv = ["train", "sarsa", "--preset", "gridmaze", "--episodes", "300", "--seed", "4",
            "--set", "alpha=0.3", "--quiet", "--eval-episodes", "0"]  # fmt: skip
    assert main([*argv, "--out", str(first)]) == 0
    config = str(first / "config.toml")
    assert main(["train", "sarsa", "--config", config, "--out", str(tmp_path / "again"),
                 "--quiet", "--eval-episodes", "0"]) == 0  # fmt: skip
    for name in ("config.toml", "checkpoint/arrays.safetensors"):
        assert (first / name).read_bytes() == (tmp_path / "again" / name).read_bytes()
    assert main(["train", "sarsa", "--config", config, "--episodes", "50", "--quiet",
                 "--out", str(tmp_path / "shorter"), "--eval-episodes", "0"]) == 0  # fmt: skip
    assert read_metrics(tmp_path / "shorter")[-1]["train/episodes"] == 50
    capsys.readouterr()
    assert main(["train", "q-learning", "--config", config, "--out", str(tmp_path / "x")]) == 2
    assert "is a sarsa run's; train it with markovrl train sarsa" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('[run]\nenv = "FrozenLake-v1"\nepisodes = "many"\n[agent]\n')
    assert 'preset = "gridmaze"' in (first / "config.toml").read_text()
    assert main(["train", "sarsa", "--config", str(bad), "--out", str(tmp_path / "y")]) == 2
    assert "[run] episodes must be an integer" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_a_presets_file_as_config_trains_as_the_preset_does(tmp_path, capsys):
    # the README: `markovrl presets show gridmaze > mine.toml` and --config mine.toml; its
    # [env] table was ignored ("name an environment") and its [q-learning.run] budget
    # read as a setting ("unknown config key 'run'")
    assert main(["presets", "show", "gridmaze"]) == 0
    mine = tmp_path / "mine.toml"
    mine.write_text(capsys.readouterr().out)
    runs = {}
    for name, how in (("preset", ["--preset", "gridmaze"]), ("file", ["--config", str(mine)])):
        runs[name] = tmp_path / name
        argv = ["train", "q-learning", *how, "--quiet", "--eval-episodes", "0"]
        assert main([*argv, "--out", str(runs[name])]) == 0
    ckpt = "checkpoint/arrays.safetensors"
    assert (runs["file"] / ckpt).read_bytes() == (runs["preset"] / ckpt).read_bytes()
    assert read_metrics(runs["file"])[-1]["train/episodes"] == 10_000  # [q-learning.run]
    mine.write_text(mine.read_text().replace("alpha = 0.5", "alpha = 0.2"))  # an edit counts
    assert main(["train", "q-learning", "--config", str(mine), "--episodes", "50", "--quiet",
                 "--eval-episodes", "0", "--out", str(tmp_path / "edited")]) == 0  # fmt: skip
    assert "alpha = 0.2\n" in (tmp_path / "edited" / "config.toml").read_text()


def test_device_gpu_for_a_table_says_it_runs_on_the_cpu(tmp_path, capsys):
    # it was told to install JAX's CUDA backend, which a tabular learner never uses
    for flag in (["--device", "gpu"], ["--device=gpu"]):
        argv = ["train", "q-learning", "--env", "FrozenLake-v1", "--episodes", "5", *flag]
        assert main([*argv, "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "q-learning runs on the CPU" in err
        assert "dqn, a2c and ppo" in err and "CUDA" not in err
    assert not (tmp_path / "r").exists()
