"""One progress bar per run, with a metric for every family, never past the budget."""

from __future__ import annotations

import pytest

import markovrl.runs as runs
from markovrl.cli import main


@pytest.fixture
def bars(monkeypatch):
    made: list[runs.Progress] = []

    class Recording(runs.Progress):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.seen: list[float] = []
            made.append(self)

        def update(self, completed, info=None):
            super().update(completed, info)
            self.seen.append(self.completed)

    monkeypatch.setattr(runs, "Progress", Recording)
    return made


@pytest.mark.parametrize(
    "algo,env,budget",
    [
        ("q-learning", "FrozenLake-v1", ["--episodes", "300"]),
        (
            "ppo",
            "CartPole-v1",
            [
                "--steps",
                "300",
                "--set",
                "n_steps=128",
                "--set",
                "n_envs=2",
                "--set",
                "batch_size=64",
            ],
        ),
        ("dqn", "CartPole-v1", ["--steps", "1200", "--set", "learning_starts=200"]),
    ],
)
def test_one_bar_per_run_with_a_metric_and_never_past_the_budget(algo, env, budget, bars, tmp_path):
    if algo != "q-learning":
        pytest.importorskip("jax")
    out = tmp_path / algo
    argv = ["train", algo, "--env", env, *budget, "--out", str(out), "--eval-episodes", "1"]
    assert main(argv) == 0
    assert len(bars) == 1
    (bar,) = bars
    total = int(budget[1])
    assert bar.total == total
    assert max(bar.seen) == total  # it ends full, and never beyond (PPO's rollouts end at 512)
    assert bar.info.startswith("return ")


def test_a_resumed_run_bar_starts_where_it_stopped(bars, tmp_path):
    out = tmp_path / "q"
    base = ["train", "q-learning", "--env", "FrozenLake-v1", "--out", str(out), "--quiet"]
    assert main([*base, "--episodes", "100"]) == 0
    bars.clear()
    assert main(["train", "q-learning", "--resume", str(out), "--episodes", "250"]) == 0
    (bar,) = bars
    assert bar.total == 250 and bar.seen[0] == 100 and bar.seen[-1] == 250
