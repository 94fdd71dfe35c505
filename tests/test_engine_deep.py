"""The engine's promises for the deep learners: the budget is exact, the last partial
interval is logged, and best/ holds only what evaluating the policy needs."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("jax")

from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.runs import read_metrics
from markovrl.training import resolve, train

SMALL = {
    "dqn": {"net_arch": (16,), "learning_starts": 100, "buffer_size": 2000, "batch_size": 16},
    "ppo": {"net_arch": (16,), "n_envs": 2, "n_steps": 128, "batch_size": 64, "n_epochs": 2},
    "a2c": {"net_arch": (16,), "n_envs": 4, "n_steps": 8},
}


def _train_rows(run) -> list[int]:
    return [int(r["step"]) for r in read_metrics(run) if r["train/episodes"] == r["train/episodes"]]


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_an_on_policy_run_stops_at_its_budget_with_a_shorter_last_rollout(algo, tmp_path):
    # 1000 = 3 rollouts of 2 x 128 and one of 2 x 116 (PPO); 31 of 4 x 8 and one of 4 x 2 (A2C)
    spec = resolve(algo, "CartPole-v1", steps=1000, seed=1, overrides=SMALL[algo])
    summary = train(spec, out=tmp_path / algo, eval_episodes=0)
    assert summary["steps_done"] == 1000 and summary["finished"]
    updates = 4 if algo == "ppo" else 32
    assert summary["updates"] == updates
    _, state = load_checkpoint(tmp_path / algo / "checkpoint")
    assert state["steps"] == 1000
    assert _train_rows(tmp_path / algo)[-1] == 1000  # the last row is at the budget


def test_the_cli_ppo_run_of_1000_steps_ends_at_1000(tmp_path, capsys):
    argv = ["train", "ppo", "--env", "CartPole-v1", "--steps", "1000", "--set", "n_steps=256",
            "--set", "n_epochs=1", "--out", str(tmp_path / "p"), "--quiet", "--json",
            "--eval-episodes", "1"]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["steps_done"] == 1000


@pytest.mark.parametrize(
    "algo,steps,every,want",
    [
        ("dqn", 1050, 200, [200, 400, 600, 800, 1000, 1050]),
        ("dqn", 1000, 200, [200, 400, 600, 800, 1000]),  # on the grid: logged once
        ("ppo", 1100, 512, [512, 1024, 1100]),  # rows every 2 rollouts, then the last
        ("ppo", 1024, 512, [512, 1024]),
    ],
)
def test_the_last_partial_interval_gets_one_row(algo, steps, every, want, tmp_path):
    spec = resolve(algo, "CartPole-v1", steps=steps, seed=2,
                   overrides={**SMALL[algo], "log_interval": every})  # fmt: skip
    train(spec, out=tmp_path / "r", eval_episodes=0)
    assert _train_rows(tmp_path / "r") == want


def test_dqn_best_holds_the_policy_only_and_eval_reads_it(tmp_path, capsys):
    run = tmp_path / "d"
    argv = ["train", "dqn", "--env", "CartPole-v1", "--steps", "1200", "--set", "eval_every=400",
            "--set", "periodic_eval_episodes=2", "--set", "learning_starts=200", "--set",
            "net_arch=[16]", "--out", str(run), "--quiet", "--eval-episodes", "1"]  # fmt: skip
    assert main(argv) == 0
    best, state = load_checkpoint(run / "best")
    whole, _ = load_checkpoint(run / "checkpoint")
    # theta alone: 4 -> 16 -> 2 is 4*16 + 16 + 16*2 + 2 = 114 floats
    assert len(best) == 4 and all(k.startswith("params/") for k in best)  # 2 kernels, 2 biases
    assert sum(a.size for a in best.values()) == 114
    assert state["policy_only"] is True and "replay" not in state and "rng" not in state
    assert any(k.startswith("replay/") or k.startswith("target/") for k in whole)
    size = (run / "best" / "arrays.safetensors").stat().st_size
    assert size < (run / "checkpoint" / "arrays.safetensors").stat().st_size / 20
    record = json.loads((run / "best.json").read_text())
    assert state["counters"]["num_timesteps"] == record["step"]
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "2", "--seed", "10000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["checkpoint"] == "best"
    # the same start seeds as the periodic evaluation: the best evaluation's mean return
    assert out["mean_return"] == record["mean_return"]
    assert main(["eval", str(run), "--final", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["checkpoint"] == "checkpoint"


def test_a2c_best_holds_the_policy_and_observation_statistics_only(tmp_path, capsys):
    run = tmp_path / "a"
    argv = ["train", "a2c", "--env", "CartPole-v1", "--steps", "1200", "--set", "eval_every=400",
            "--set", "periodic_eval_episodes=2", "--set", "normalize_obs=true", "--set",
            "net_arch=[16]", "--out", str(run), "--quiet", "--eval-episodes", "1"]  # fmt: skip
    assert main(argv) == 0
    best, state = load_checkpoint(run / "best")
    whole, _ = load_checkpoint(run / "checkpoint")
    assert {k for k in whole if not k.startswith("params/")} >= {"rng/key", "opt/0", "env/obs"}
    assert {k for k in best if not k.startswith("params/")} == {"obs_rms/mean", "obs_rms/var"}
    assert state["policy_only"] is True and "envs" not in state and "act_rng" not in state
    record = json.loads((run / "best.json").read_text())
    assert state["steps"] == record["step"]
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "2", "--seed", "10000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["checkpoint"] == "best" and out["mean_return"] == record["mean_return"]
