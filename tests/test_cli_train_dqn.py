"""``markovrl train dqn``: bad input refused before training, by name; train, eval, resume."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from markovrl.cli import main

FAST = ["--env", "CartPole-v1", "--quiet", "--set", "learning_starts=50", "--set", "net_arch=[16]"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--set", "learning_rate=-1", "--steps", "200"], "learning_rate"),
        (["--set", "learning_rate=0", "--steps", "200"], "learning_rate"),
        (
            ["--set", "batch_size=64", "--set", "buffer_size=32", "--steps", "200"],
            "batch_size 64 is larger than buffer_size 32",
        ),
        (
            ["--set", "learning_starts=1000", "--steps", "500"],
            "learning_starts 1000 is beyond the run of 500 steps",
        ),
        (
            ["--preset", "cartpol", "--steps", "200"],
            "unknown preset 'cartpol'; did you mean cartpole",
        ),
        (["--set", "lerning_rate=0.1", "--steps", "200"], "did you mean learning_rate"),
        (["--set", "learning_rate", "--steps", "200"], "--set expects key=value"),
        (["--set", "batch_size=many", "--steps", "200"], "batch_size must be an integer"),
    ],
)
def test_bad_input_is_refused_with_the_key_named(argv, needle, capsys, tmp_path: Path) -> None:
    out = tmp_path / "run"
    rc = main(["train", "dqn", "--env", "CartPole-v1", "--quiet", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err, err
    assert "Traceback" not in err
    assert not (out / "checkpoint").exists()


def test_config_file_with_a_wrong_type(capsys, tmp_path: Path) -> None:
    cfg = tmp_path / "dqn.toml"
    cfg.write_text('[dqn]\ngamma = "high"\n')
    rc = main(["train", "dqn", "--env", "CartPole-v1", "--config", str(cfg), "--steps", "200"])
    assert rc == 2 and "gamma must be a number" in capsys.readouterr().err


def test_box_actions_refused(capsys) -> None:
    rc = main(["train", "dqn", "--env", "Pendulum-v1", "--steps", "200", "--quiet"])
    assert rc == 2
    assert "DQN needs a Discrete action space; Pendulum-v1 has Box(-2.0, 2.0, (1,), float32)" in (
        capsys.readouterr().err
    )


def test_train_eval_resume(capsys, tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(["train", "dqn", *FAST, "--steps", "300", "--out", str(run), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 300 and (run / "checkpoint" / "state.json").exists()
    assert main(["eval", str(run), "--episodes", "2", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["episodes"] == 2 and ev["mean_return"] >= 8  # CartPole pays 1 a step
    assert main(["train", "dqn", "--resume", str(run), "--steps", "600", "--quiet", "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out)
    assert resumed["steps"] == 600 and resumed["n_updates"] > summary["n_updates"]


ZOO_DQN = {
    "learning_rate": 2.3e-3,
    "batch_size": 64,
    "buffer_size": 100_000,
    "learning_starts": 1000,
    "gamma": 0.99,
    "target_update_interval": 10,
    "train_freq": 256,
    "gradient_steps": 128,
    "exploration_fraction": 0.16,
    "exploration_final_eps": 0.04,
    "net_arch": [256, 256],
}


def test_preset_cartpole_zoo_is_the_rl_zoo_setting() -> None:
    from markovrl.config import load_preset

    p = load_preset("dqn", "cartpole-zoo")
    assert p["__env__"]["id"] == "CartPole-v1" and p["__run__"]["steps"] == 50_000
    assert {k: p[k] for k in ZOO_DQN} == ZOO_DQN
    assert "double_q" not in p


def test_preset_cartpole_departs_from_the_zoo_in_double_q_final_epsilon_and_network() -> None:
    from markovrl.config import load_preset

    p = load_preset("dqn", "cartpole")
    zoo = load_preset("dqn", "cartpole-zoo")
    changed = {k for k in p.keys() | zoo.keys() if p.get(k) != zoo.get(k)}
    assert changed == {"double_q", "exploration_final_eps", "net_arch"}
    assert p["double_q"] is True and p["exploration_final_eps"] == 0.0
    assert p["net_arch"] == [512] and zoo["net_arch"] == [256, 256]
