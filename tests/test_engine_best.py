"""best/: the policy at the highest periodic greedy evaluation, kept by the engine for every learner."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from markovrl.cli import main
from markovrl.runs import read_metrics
from markovrl.tabular import QLearning

ARGS = ["--env", "FrozenLake-v1", "--seed", "1", "--set", "eval_every=300",
        "--set", "periodic_eval_episodes=20", "--quiet"]  # fmt: skip


def _evals(run):
    return [(int(r["step"]), r["eval/mean_return"]) for r in read_metrics(run)
            if not np.isnan(r["eval/mean_return"])]  # fmt: skip


def test_best_is_the_highest_periodic_evaluation_and_eval_uses_it(tmp_path, capsys):
    run = tmp_path / "B1"
    assert main(["train", "q-learning", *ARGS, "--episodes", "3000", "--out", str(run),
                 "--json"]) == 0  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    evals = _evals(run)
    assert len(evals) == 10
    top = max(v for _, v in evals)
    first_top = next(s for s, v in evals if v == top)  # a tie keeps the earlier policy
    best = summary["best"]
    assert best["mean_return"] == top and best["step"] == first_top
    assert summary["eval"] is not None  # and the final policy's evaluation beside it
    # best/ holds the learner as it was at that evaluation
    agent = QLearning.load(run / "best", env=gym.make("FrozenLake-v1"))
    assert agent.steps_done == first_top
    assert main(["eval", str(run), "--episodes", "20", "--seed", "1000000"]) == 0
    out = capsys.readouterr().out
    assert "evaluating best/" in out and f"at step {first_top}" in out
    # the same 20 start seeds as the periodic evaluation: the same mean return
    assert f"mean return {top:.2f}" in out
    assert main(["eval", str(run), "--final", "--json"]) == 0
    final = json.loads(capsys.readouterr().out)
    assert final["checkpoint"] == "checkpoint" and final["best"] is None


def test_best_spans_a_resumed_run(tmp_path, capsys):
    run = tmp_path / "B1"
    assert main(["train", "q-learning", *ARGS, "--episodes", "900", "--out", str(run)]) == 0
    first = json.loads((run / "best.json").read_text())
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "3000", "--quiet"]) == 0
    best = json.loads((run / "best.json").read_text())
    evals = _evals(run)
    assert len(evals) == 10 and best["mean_return"] == max(v for _, v in evals)
    assert best["mean_return"] >= first["mean_return"]


def test_without_periodic_evaluation_there_is_no_best(tmp_path, capsys):
    run = tmp_path / "Q"
    argv = ["train", "q-learning", "--env", "FrozenLake-v1", "--episodes", "50", "--out",
            str(run), "--quiet", "--json"]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["best"] is None
    assert not (run / "best").exists()
    assert main(["eval", str(run)]) == 0
    assert "best" not in capsys.readouterr().out


@pytest.mark.parametrize("algo", ["dqn", "a2c"])
def test_deep_learners_keep_best_too(algo, tmp_path, capsys):
    pytest.importorskip("jax")
    run = tmp_path / algo
    extra = ["--set", "learning_starts=200"] if algo == "dqn" else []
    argv = ["train", algo, "--env", "CartPole-v1", "--steps", "1200", "--set", "eval_every=400",
            "--set", "periodic_eval_episodes=3", *extra, "--out", str(run), "--quiet",
            "--eval-episodes", "1", "--json"]  # fmt: skip
    assert main(argv) == 0
    best = json.loads(capsys.readouterr().out)["best"]
    evals = _evals(run)
    assert evals and best["mean_return"] == max(v for _, v in evals)
    assert (run / "best" / "state.json").exists()
