"""Sweeps: expansion, checks, state, retries, resume and the t-interval over seeds."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from markovrl import sweep as sw
from markovrl.distributed import LocalBackend
from markovrl.errors import ConfigError

sys.path.insert(0, str(Path(__file__).parent))  # so spawned workers can import the trials
import test_sweep_trials as trials

GRIDMAZE = "markovrl/GridMaze-v0"


def spec(**over: object) -> sw.SweepSpec:
    base: dict[str, object] = {
        "algo": "q-learning",
        "env": GRIDMAZE,
        "episodes": 20,
        "eval_episodes": 3,
        "seeds": [0, 1],
        "grid": {"gamma": [0.5, 0.9]},
    }
    base.update(over)
    return sw.sweep_from_mapping({k: v for k, v in base.items() if v is not None})


def test_grid_times_seeds_expands_in_order() -> None:
    s = spec(grid={"alpha": [0.1, 0.5], "epsilon": [0.05, 0.3]}, seeds=[0, 1, 2])
    ts = sw.expand(s)
    assert len(ts) == 2 * 2 * 3
    assert [t["id"] for t in ts[:4]] == ["c00-seed0", "c00-seed1", "c00-seed2", "c01-seed0"]
    assert ts[3]["params"] == {"alpha": 0.1, "epsilon": 0.3}
    assert {t["run_dir"] for t in ts} == {f"trials/{t['id']}" for t in ts}
    assert all(t["status"] == "pending" and t["attempts"] == 0 for t in ts)
    # n_seeds = 4 means seeds 0..3; no grid means one configuration
    s2 = spec(grid=None, seeds=None, n_seeds=4)
    assert [t["id"] for t in sw.expand(s2)] == [f"c00-seed{k}" for k in range(4)]


def test_random_search_is_reproducible_and_respects_bounds() -> None:
    rnd = {
        "n_samples": 200,
        "seed": 7,
        "alpha": {"low": 1e-3, "high": 1.0, "log": True},
        "epsilon": {"low": 0.0, "high": 0.5},
        "max_episode_steps": {"low": 10, "high": 12},
        "tie_break": {"choices": ["random", "first"]},
    }
    a = sw.configurations(spec(grid=None, random=rnd))
    b = sw.configurations(spec(grid=None, random=dict(rnd)))
    assert a == b and len(a) == 200
    alphas = np.array([c["alpha"] for c in a])
    assert alphas.min() >= 1e-3 and alphas.max() <= 1.0
    # log-uniform on [1e-3, 1]: about a third of the draws fall below 1e-2
    assert 0.2 < np.mean(alphas < 1e-2) < 0.45
    assert {c["max_episode_steps"] for c in a} == {10, 11, 12}
    assert {c["tie_break"] for c in a} == {"random", "first"}


@pytest.mark.parametrize(
    ("over", "needle"),
    [
        ({"grid": {}}, "[grid] is empty"),
        ({"grid": {"alpha": []}}, "grid.alpha is an empty list"),
        ({"grid": {"alpha": 0.1}}, "grid.alpha must be a list"),
        ({"grid": {"alpha": [0.1, 0.5, 0.1]}}, "grid.alpha lists 0.1 twice"),
        ({"grid": {"max_episode_steps": [10, 10.0]}}, "grid.max_episode_steps lists 10.0 twice"),
        ({"seeds": "0,1"}, "seeds must be a non-empty list"),
        ({"seeds": [0, 0]}, "duplicates"),
        ({"episodes": -5}, "episodes must be >= 1"),
        ({"episodes": None}, "must give a budget"),
        ({"algo": None}, "must name algo"),
        ({"grd": {"alpha": [0.1]}}, "did you mean grid"),
        ({"grid": None, "random": {"n_samples": 2, "alpha": {"low": 1}}}, "needs numbers"),
        ({"grid": None, "random": {"alpha": {"low": 0.1, "high": 1}}}, "needs n_samples"),
        ({"config": {"gamma": 0.9}}, "gamma is in both [config] and [grid]"),
    ],
)
def test_bad_sweep_files_are_refused_by_name(over: dict[str, object], needle: str) -> None:
    base: dict[str, object] = {
        "algo": "q-learning",
        "env": GRIDMAZE,
        "episodes": 20,
        "grid": {"gamma": [0.5, 0.9]},
    }
    base.update(over)
    with pytest.raises(ConfigError) as exc:
        sw.sweep_from_mapping({k: v for k, v in base.items() if v is not None})
    assert needle in str(exc.value)


def test_validate_names_unknown_algorithm_and_config_key_before_running() -> None:
    with pytest.raises(ConfigError, match=r"unknown algorithm 'q-lerning'.*q-learning"):
        sw.validate(spec(algo="q-lerning"))
    with pytest.raises(
        ConfigError, match=r"c00: alphaa=0.1.*unknown config key 'alphaa'.*did you mean alpha"
    ):
        sw.validate(spec(grid={"alphaa": [0.1, 0.5]}))
    with pytest.raises(ConfigError, match=r"c01: alpha=2.*alpha"):
        sw.validate(spec(grid={"alpha": [0.5, 2.0]}))  # alpha must lie in (0, 1]


def test_t_interval_matches_student_t() -> None:
    mean, lo, hi = sw.t_interval([1.0, 2.0, 3.0])
    half = stats.t.ppf(0.975, 2) * 1.0 / math.sqrt(3)  # s = 1 for (1, 2, 3)
    assert mean == 2.0
    assert (lo, hi) == pytest.approx((2.0 - half, 2.0 + half))
    assert half == pytest.approx(2.4841, abs=1e-4)
    m1, lo1, hi1 = sw.t_interval([5.0])
    assert m1 == 5.0 and math.isnan(lo1) and math.isnan(hi1)


def _closed_form(gamma: float, seed: int, horizon: int = 10) -> float:
    r = 1.0 + 0.1 * seed
    return r * (1 - gamma**horizon) / (1 - gamma)


@pytest.fixture(scope="module")
def pool() -> LocalBackend:
    backend = LocalBackend(2)
    yield backend
    backend.close()


def test_local_sweep_ranks_configs_by_the_closed_form_return(
    tmp_path: Path, pool: LocalBackend
) -> None:
    s = spec(grid={"gamma": [0.5, 0.9, 0.99]}, seeds=[0, 1, 2])
    state = sw.create_state(s, tmp_path / "sw")
    sw.execute(state, pool, trials.closed_form_trial)
    saved = json.loads((tmp_path / "sw" / sw.STATE_FILE).read_text())
    assert [t["status"] for t in saved["trials"]] == ["done"] * 9
    rows = sw.aggregate(sw.load_state(tmp_path / "sw"))
    # a larger gamma discounts less, so (1 - g^H)/(1 - g) ranks 0.99 > 0.9 > 0.5
    assert [r["params"]["gamma"] for r in rows] == [0.99, 0.9, 0.5]
    for r in rows:
        want = [_closed_form(r["params"]["gamma"], k) for k in (0, 1, 2)]
        assert r["returns"] == pytest.approx(want)
        m, lo, hi = sw.t_interval(want)
        assert (r["mean"], r["ci_low"], r["ci_high"]) == pytest.approx((m, lo, hi))
    assert [r["rank"] for r in rows] == [1, 2, 3]


def test_crashing_trial_is_retried_once_reported_and_isolated(
    tmp_path: Path, pool: LocalBackend
) -> None:
    state = sw.create_state(spec(), tmp_path / "sw")
    events: list[tuple[str, str]] = []
    sw.execute(state, pool, trials.crash_trial, on_event=lambda k, r: events.append((k, r["id"])))
    by_id = {t["id"]: t for t in state.trials}
    for k in (0, 1):
        bad = by_id[f"c00-seed{k}"]  # gamma = 0.5 crashes
        assert bad["status"] == "failed" and bad["attempts"] == 2
        assert "RuntimeError: simulated crash in c00-seed" in bad["error"]
        assert ("retry", bad["id"]) in events and ("failed", bad["id"]) in events
        good = by_id[f"c01-seed{k}"]
        assert good["status"] == "done" and good["attempts"] == 1
        assert good["result"]["eval"]["mean_return"] == pytest.approx(_closed_form(0.9, k))
    out = sw.summarize(state)
    assert out["trials"] == {"total": 4, "done": 2, "failed": 2, "pending": 0}
    assert out["best"]["config_id"] == "c01"
    assert {f["id"] for f in out["failed"]} == {"c00-seed0", "c00-seed1"}


def test_transient_failure_succeeds_on_the_retry(tmp_path: Path, pool: LocalBackend) -> None:
    state = sw.create_state(spec(), tmp_path / "sw")
    sw.execute(state, pool, trials.flaky_trial)
    assert [(t["status"], t["attempts"]) for t in state.trials] == [("done", 2)] * 4


def test_interrupted_sweep_resumes_without_rerunning_finished_trials(
    tmp_path: Path, pool: LocalBackend
) -> None:
    d = tmp_path / "sw"
    s = spec(grid={"gamma": [0.5, 0.9, 0.99]})
    sw.execute(sw.create_state(s, d), pool, trials.closed_form_trial, max_trials=3)
    first = sw.load_state(d)
    done = {t["id"] for t in first.trials if t["status"] == "done"}
    assert len(done) == 3 and first.counts()["pending"] == 3
    stamps = {i: (d / "trials" / i / "summary.json").stat().st_mtime_ns for i in done}
    starts: list[str] = []
    sw.execute(
        first,
        pool,
        trials.closed_form_trial,
        on_event=lambda k, r: starts.append(r["id"]) if k == "start" else None,
    )
    assert set(starts) == {t["id"] for t in first.trials} - done  # only the pending ones ran
    assert {i: (d / "trials" / i / "summary.json").stat().st_mtime_ns for i in done} == stamps
    assert sw.load_state(d).counts() == {"total": 6, "done": 6, "failed": 0, "pending": 0}
    with pytest.raises(ConfigError, match="already holds a sweep"):
        sw.create_state(s, d)


def test_gathered_run_directories_come_back_whole(tmp_path: Path, pool: LocalBackend) -> None:
    pool.gather = True  # as on a cluster without shared storage
    try:
        state = sw.create_state(spec(), tmp_path / "sw")
        sw.execute(state, pool, trials.closed_form_trial)
    finally:
        pool.gather = False
    for t in state.trials:
        assert json.loads((tmp_path / "sw" / t["run_dir"] / "summary.json").read_text()) == {
            "ok": True
        }
