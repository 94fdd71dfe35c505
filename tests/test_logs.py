"""Real training runs write TensorBoard events beside metrics.csv, and the two agree.

The events are read back with tensorboard's own reader (``EventAccumulator``), so what a
person sees in TensorBoard is exactly what ``metrics.csv`` (and ``markovrl plot``) holds.
The tabular run is on the text's robot maze, whose exact model is known: it must log
``||Q - Q*||`` and the greedy policy's gap to ``V*``, and the last ``||Q - Q*||`` logged
must be the error of the Q-table it saved.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.runs import read_metrics

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def _events(run_dir):
    acc = event_accumulator.EventAccumulator(
        str(run_dir / "tensorboard"), size_guidance={event_accumulator.SCALARS: 0}
    )
    acc.Reload()
    return acc


def _assert_events_equal_csv(run_dir):
    rows = read_metrics(run_dir)
    assert rows, "no metrics logged"
    acc = _events(run_dir)
    tags = set(acc.Tags()["scalars"])
    columns = [c for c in rows[0] if c != "step"]
    numeric = [c for c in columns if any(isinstance(r[c], float) for r in rows)]
    assert set(numeric) == tags
    for tag in numeric:
        want = [
            (int(r["step"]), r[tag])
            for r in rows
            if isinstance(r[tag], float) and math.isfinite(r[tag])
        ]
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        assert [s for s, _ in got] == [s for s, _ in want], tag
        # TensorBoard stores float32
        np.testing.assert_allclose([v for _, v in got], [v for _, v in want], rtol=1e-6, atol=0)
    return rows, tags


def test_tabular_run_logs_match_and_measure_q_star(tmp_path):
    run = tmp_path / "ql"
    argv = ["train", "q-learning", "--env", "markovrl/GridMaze-v0", "--episodes", "300"]
    assert main([*argv, "--seed", "0", "--out", str(run), "--quiet", "--eval-episodes", "1"]) == 0
    rows, tags = _assert_events_equal_csv(run)
    assert {
        "train/epsilon",
        "train/episode_return",
        "train/episode_length",
        "truth/q_error_inf",
        "truth/greedy_gap",
    } <= tags
    # the last logged ||Q - Q*|| is the error of the saved table against DP's Q*
    from markovrl.envs.make import make_env
    from markovrl.planning import value_iteration

    arrays, _ = load_checkpoint(run / "checkpoint")
    mdp = make_env("markovrl/GridMaze-v0").unwrapped.model(0.9)
    q_star = value_iteration(mdp, tol=1e-10).Q
    live = ~mdp.terminal
    err = float(np.max(np.abs(arrays["q"][live] - q_star[live])))
    assert rows[-1]["truth/q_error_inf"] == pytest.approx(err, rel=1e-6, abs=1e-6)
    # the greedy gap is V*(s0) - V^greedy(s0) >= 0
    gap = "truth/greedy_gap"
    assert all(r[gap] >= -1e-9 for r in rows if math.isfinite(r[gap]))


@pytest.mark.slow
def test_dqn_run_logs_match(tmp_path):
    pytest.importorskip("jax")
    from markovrl.training import resolve, train

    overrides = {"learning_starts": 100, "log_interval": 200, "eval_every": 400}
    spec = resolve("dqn", "CartPole-v1", steps=1000, seed=0, overrides=overrides)
    train(spec, out=tmp_path / "dqn", eval_episodes=1)
    _, tags = _assert_events_equal_csv(tmp_path / "dqn")
    assert {"train/loss", "train/epsilon", "time/steps_per_second", "eval/mean_return"} <= tags


def test_dqn_logs_mean_q_and_its_distance_to_q_star(tmp_path):
    """On the maze, DQN rows carry mean Q, ||Q - Q*||_inf and the greedy policy's gap, measured at every state."""
    from markovrl.runs import read_metrics
    from markovrl.training import resolve, train

    pytest.importorskip("jax")
    spec = resolve("dqn", preset="gridmaze", steps=1500, seed=0, overrides={"learning_starts": 200})
    train(spec, out=tmp_path / "r", eval_episodes=1)
    rows = [
        r
        for r in read_metrics(tmp_path / "r")
        if "truth/q_error_inf" in r and r["truth/q_error_inf"] == r["truth/q_error_inf"]
    ]
    assert rows
    last = rows[-1]
    assert last["truth/q_error_inf"] >= 0.0
    gap = last["truth/greedy_gap"]
    assert last["truth/v_star_s0"] == pytest.approx(last["truth/v_greedy_s0"] + gap)
    assert last["train/episode_length"] >= 1.0
