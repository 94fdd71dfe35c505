"""Tabular runs under the engine: the last partial logging interval gets exactly one row.

Rows fall on a grid of ``log_every`` episodes over the learner's life; the end of a run
adds the row of the episodes since the last grid row (never a second row when the
budget is on the grid). A run whose budget ends before its ``horizon`` adds none, so a
run split by its budget, or by a stop request (what SIGINT and SIGTERM set), ends with
the unbroken run's rows. Every run, however short, writes metrics.csv and TensorBoard
events that ``markovrl plot`` accepts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.engine import Budget, new_run, run_learner
from markovrl.envs.make import make_env
from markovrl.runs import TIMING_COLUMNS, Run, read_metrics
from markovrl.training import resolve, resume, train

FL = ["--env", "FrozenLake-v1", "--seed", "3", "--quiet", "--eval-episodes", "1"]

# every learner on both paths
ALGOS = ["q-learning", "sarsa", "expected-sarsa", "double-q-learning", "monte-carlo"]
PATHS = [(a, b) for a in ALGOS for b in ("compiled", "generic")]


def _episodes(run) -> list[int]:
    """The episode counts of the training rows (an eval-only row has none)."""
    return [int(e) for r in read_metrics(run) if not math.isnan(e := r["train/episodes"])]


def _rows(run) -> list[dict[str, float]]:
    """metrics.csv's rows without their timing columns."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in read_metrics(run)]


def _same_rows(a, b) -> None:
    rows_a, rows_b = _rows(a), _rows(b)
    assert len(rows_a) == len(rows_b), (_episodes(a), _episodes(b))
    for want, got in zip(rows_a, rows_b, strict=True):
        assert want.keys() == got.keys()
        for k in want:
            same_nan = isinstance(want[k], float) and math.isnan(want[k]) and math.isnan(got[k])
            assert want[k] == got[k] or same_nan, (k, want, got)


def _same_q(a, b) -> None:
    qa, _ = load_checkpoint(a / "checkpoint")
    qb, _ = load_checkpoint(b / "checkpoint")
    assert sorted(qa) == sorted(qb)
    for k in qa:
        assert qa[k].tobytes() == qb[k].tobytes(), k


@pytest.mark.parametrize(
    "algo,backend,episodes,want",
    [
        *((a, b, 250, [100, 200, 250]) for a, b in PATHS),  # off the grid
        ("q-learning", "compiled", 200, [100, 200]),  # on it: logged once
        ("monte-carlo", "generic", 200, [100, 200]),
    ],
)
def test_an_episode_budget_ends_with_one_row_of_its_last_partial_interval(
    algo, backend, episodes, want, tmp_path
):
    run = tmp_path / "r"
    argv = ["train", algo, *FL, "--episodes", str(episodes), "--log-every", "100",
            "--set", f"backend={backend}", "--out", str(run)]  # fmt: skip
    assert main(argv) == 0
    assert _episodes(run) == want
    rows = read_metrics(run)
    _, state = load_checkpoint(run / "checkpoint")
    assert int(rows[-1]["step"]) == state["steps_done"]  # the last row is at the run's end
    # the last row averages the episodes of its own interval only (50 or 100 of them):
    # their mean length times their number is the steps since the row before
    steps = [int(r["step"]) for r in rows]
    gaps = np.diff([0, *steps])
    counts = np.diff([0, *want])
    lengths = [r["train/episode_length"] for r in rows]
    assert np.allclose(np.asarray(lengths) * counts, gaps)


@pytest.mark.parametrize("backend", ["compiled", "generic"])
def test_a_step_budget_ends_with_one_row_at_its_last_step(backend, tmp_path):
    run = tmp_path / "s"
    argv = ["train", "q-learning", *FL, "--steps", "2500", "--log-every", "100",
            "--set", f"backend={backend}", "--out", str(run)]  # fmt: skip
    assert main(argv) == 0
    rows = read_metrics(run)
    episodes = _episodes(run)
    _, state = load_checkpoint(run / "checkpoint")
    done = state["episodes_done"]
    assert int(rows[-1]["step"]) == state["steps_done"] == 2500
    grid = list(range(100, done + 1, 100))
    assert episodes == (grid if done % 100 == 0 else [*grid, done])


def test_the_compiled_and_generic_paths_log_the_same_last_row(tmp_path):
    for backend in ("compiled", "generic"):
        argv = ["train", "q-learning", *FL, "--episodes", "130", "--log-every", "50",
                "--set", f"backend={backend}", "--out", str(tmp_path / backend)]  # fmt: skip
        assert main(argv) == 0
    assert _episodes(tmp_path / "compiled") == [50, 100, 130]
    _same_rows(tmp_path / "compiled", tmp_path / "generic")


@pytest.mark.parametrize(
    "algo,backend",
    [("q-learning", "compiled"), ("sarsa", "generic"), ("monte-carlo", "generic")],
)
@pytest.mark.parametrize("first", [50, 150, 187])  # a first budget on the grid, and off it
def test_a_run_split_by_its_budget_off_the_grid_keeps_the_unbroken_rows(
    algo, backend, first, tmp_path
):
    # 310 episodes, a row every 40: rows at 40, ..., 280 and the last one at 310
    kw = {"backend": backend, "log_every": 40, "eval_every": 70, "periodic_eval_episodes": 3}
    train(resolve(algo, "FrozenLake-v1", episodes=310, seed=5, overrides=kw),
          out=tmp_path / "whole", eval_episodes=0)  # fmt: skip
    assert _episodes(tmp_path / "whole")[-2:] == [280, 310]
    part = resolve(algo, "FrozenLake-v1", episodes=first, seed=5, overrides={**kw, "horizon": 310})
    train(part, out=tmp_path / "split", eval_episodes=0)
    assert _episodes(tmp_path / "split")[-1] == first // 40 * 40  # no row of its own
    before = (tmp_path / "split" / "metrics.csv").read_bytes()
    resume(tmp_path / "split", episodes=260, eval_episodes=0)  # a second split, off the grid
    resume(tmp_path / "split", episodes=310, eval_episodes=0)
    assert (tmp_path / "split" / "metrics.csv").read_bytes().startswith(before)  # appended
    _same_rows(tmp_path / "whole", tmp_path / "split")
    _same_q(tmp_path / "whole", tmp_path / "split")


def test_a_run_resumed_past_its_horizon_logs_its_end(tmp_path):
    kw = {"log_every": 40, "horizon": 100}
    train(resolve("q-learning", "FrozenLake-v1", episodes=90, seed=5, overrides=kw),
          out=tmp_path / "r", eval_episodes=0)  # fmt: skip
    assert _episodes(tmp_path / "r") == [40, 80]
    resume(tmp_path / "r", episodes=130, eval_episodes=0)
    assert _episodes(tmp_path / "r") == [40, 80, 120, 130]


def test_the_default_grid_of_a_split_run_is_its_horizons(tmp_path):
    # log_every 0: about 100 rows over the horizon, a row every 3 episodes of 300
    kw = {"backend": "generic", "horizon": 300}
    train(resolve("sarsa", "FrozenLake-v1", episodes=300, seed=1, overrides=kw),
          out=tmp_path / "whole", eval_episodes=0)  # fmt: skip
    assert _episodes(tmp_path / "whole") == list(range(3, 301, 3))
    train(resolve("sarsa", "FrozenLake-v1", episodes=151, seed=1, overrides=kw),
          out=tmp_path / "split", eval_episodes=0)  # fmt: skip
    assert _episodes(tmp_path / "split")[-1] == 150
    resume(tmp_path / "split", episodes=300, eval_episodes=0)
    _same_rows(tmp_path / "whole", tmp_path / "split")
    _same_q(tmp_path / "whole", tmp_path / "split")


def test_a_callback_ending_the_run_at_an_evaluation_logs_its_episodes(tmp_path):
    from markovrl.tabular import QLearning
    from markovrl.tabular.config import TabularConfig

    agent = QLearning(make_env("FrozenLake-v1"), TabularConfig(log_every=100, eval_every=30))
    run = Run(tmp_path / "r", tensorboard=False)
    run.start_metrics(agent.metric_columns())
    agent.learn(episodes=200, run=run, callbacks=[lambda step, row: False])  # stop at once
    run.close()
    rows = read_metrics(tmp_path / "r")
    # the evaluation's row at episode 30, then the row of those 30 episodes
    assert [math.isnan(r["eval/mean_return"]) for r in rows] == [False, True]
    assert rows[1]["train/episodes"] == 30 == agent.episodes_done
    assert rows[0]["step"] == rows[1]["step"] == agent.steps_done


def _stop_at(agent, step: int):
    """A callback that requests a stop at ``step`` exactly as the SIGINT/SIGTERM handler does."""

    def cb(s: int, _m: object) -> bool:
        if s >= step:
            agent._stop = True
        return True

    return cb


@pytest.mark.parametrize("backend", ["compiled", "generic"])
def test_a_run_split_by_a_stop_keeps_the_unbroken_rows(backend, tmp_path):
    kw = {"backend": backend, "log_every": 40}
    spec = resolve("q-learning", "FrozenLake-v1", episodes=250, seed=2, overrides=kw)
    train(spec, out=tmp_path / "whole", eval_episodes=0)
    assert _episodes(tmp_path / "whole")[-2:] == [240, 250]
    run = new_run("q-learning", "FrozenLake-v1", out=tmp_path / "split")
    run.write_config(Run.open(tmp_path / "whole").read_config())
    agent = spec.agent_cls(make_env("FrozenLake-v1"), spec.config)
    # stopped at the first row past step 500, mid-run: no row of its own at the stop
    summary = run_learner(agent, run, Budget(episodes=250), eval_episodes=0,
                          callbacks=[_stop_at(agent, 500)])  # fmt: skip
    assert not summary["finished"] and summary["episodes_done"] % 40 == 0
    assert _episodes(tmp_path / "split")[-1] == summary["episodes_done"]
    resume(tmp_path / "split", eval_episodes=0)
    _same_rows(tmp_path / "whole", tmp_path / "split")
    _same_q(tmp_path / "whole", tmp_path / "split")


event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


@pytest.mark.parametrize("algo,backend", [("q-learning", "compiled"), ("sarsa", "generic")])
def test_a_run_shorter_than_its_log_interval_has_one_row_events_and_figures(
    algo, backend, tmp_path, capsys
):
    run = tmp_path / "short"
    argv = ["train", algo, *FL, "--episodes", "30", "--log-every", "100",
            "--set", f"backend={backend}", "--out", str(run)]  # fmt: skip
    assert main(argv) == 0
    rows = read_metrics(run)
    assert len(rows) == 1 and rows[0]["train/episodes"] == 30
    _, state = load_checkpoint(run / "checkpoint")
    assert int(rows[0]["step"]) == state["steps_done"]
    acc = event_accumulator.EventAccumulator(str(run / "tensorboard"))
    acc.Reload()
    for tag in ("train/episode_return", "train/episode_length", "truth/q_error_inf"):
        (event,) = acc.Scalars(tag)
        assert event.step == state["steps_done"]
        assert event.value == pytest.approx(rows[0][tag], rel=1e-6)
    # 30 episodes' mean length is the steps they took
    assert rows[0]["train/episode_length"] * 30 == pytest.approx(state["steps_done"])
    capsys.readouterr()
    assert main(["plot", str(run), "--out", str(tmp_path / "figs")]) == 0
    assert sorted(p.suffix for p in (tmp_path / "figs").iterdir()) and all(
        p.stat().st_size > 0 for p in (tmp_path / "figs").iterdir()
    )
