"""IQM, bootstrap intervals and performance profiles (Agarwal et al. 2021) on hand-made scores."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import trim_mean

from markovrl.errors import ConfigError
from markovrl.stats import aggregate, iqm, performance_profile, stratified_bootstrap_ci


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    # sorted 1 2 3 4 6 7 8 100: two cut from each end, (3 + 4 + 6 + 7) / 4 = 5
    assert iqm([1, 2, 3, 4, 100, 6, 7, 8]) == 5.0
    rng = np.random.default_rng(3)
    for n in (4, 5, 10, 13):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25), abs=1e-12)


def test_an_outlier_moves_the_mean_not_the_iqm() -> None:
    solved = [500.0] * 9
    assert iqm([*solved, 9.0]) == 500.0
    assert np.mean([*solved, 9.0]) == pytest.approx(450.9)


def test_two_runs_give_the_whole_range_as_the_mean_interval() -> None:
    # resampled means of [0, 1] are 0, 1/2, 1 with probability 1/4, 1/2, 1/4
    ci = stratified_bootstrap_ci([0.0, 1.0], "mean", reps=4000, seed=1)
    assert (ci.value, ci.low, ci.high) == (0.5, 0.0, 1.0)


def test_equal_scores_have_no_spread() -> None:
    for stat in ("iqm", "mean", "median"):
        ci = stratified_bootstrap_ci([475.0] * 10, stat)  # type: ignore[arg-type]
        assert (ci.value, ci.low, ci.high) == (475.0, 475.0, 475.0)


def test_resampling_is_within_each_task() -> None:
    # task 0 always scores 0, task 1 always 10: a resample within tasks always has mean 5;
    # pooling the runs would not
    scores = np.array([[0.0, 10.0]] * 6)
    ci = stratified_bootstrap_ci(scores, "mean", reps=500)
    assert (ci.low, ci.high) == (5.0, 5.0)


def test_the_interval_holds_the_estimate_and_is_reproducible() -> None:
    x = [28.1, 43.6, 110.7, 164.2, 204.9, 340.1, 458.3, 500.0, 500.0, 500.0]
    a, b = aggregate(x, seed=7), aggregate(x, seed=7)
    assert a == b
    assert a["mean"].value == pytest.approx(np.mean(x))
    assert a["median"].value == pytest.approx(np.median(x))
    for ci in a.values():
        assert ci.low <= ci.value <= ci.high
        assert ci.runs == 10


def test_performance_profile_counts_runs_above_tau() -> None:
    assert performance_profile([10, 200, 500, 500], [0, 200, 475, 500]).tolist() == [
        1.0,
        0.5,
        0.5,
        0.0,
    ]


@pytest.mark.parametrize(
    ("scores", "kwargs"),
    [([], {}), ([1.0, float("nan")], {}), ([1.0], {"confidence": 1.0}), ([1.0], {"reps": 0})],
)
def test_bad_input_is_refused(scores: list[float], kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        stratified_bootstrap_ci(scores, **kwargs)  # type: ignore[arg-type]
