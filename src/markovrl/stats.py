"""Statistics for learning claims over seeds: IQM, mean and median with bootstrap intervals.

A learning result is a score per run (seed) and task. One seed is an anecdote; markovrl
reports what Agarwal et al. (2021, "Deep Reinforcement Learning at the Edge of the
Statistical Precipice") recommend: the interquartile mean (IQM, the mean of the middle 50%
of all runs' scores, robust to a few outliers yet less noisy than the median) beside the
mean and median, each with a 95% *stratified* bootstrap confidence interval (runs are
resampled with replacement within each task, so every resample keeps every task), and the
performance profile: the fraction of runs whose score exceeds each threshold tau.

``scores`` is an array of shape ``(runs,)`` for one task or ``(runs, tasks)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from markovrl.errors import ConfigError

__all__ = [
    "Interval",
    "aggregate",
    "iqm",
    "performance_profile",
    "stratified_bootstrap_ci",
]

Statistic = Literal["iqm", "mean", "median"]


def _scores(scores: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ConfigError(f"scores must be (runs,) or (runs, tasks) with a run; got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ConfigError("scores must be finite numbers")
    return x


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """The interquartile mean: the mean of the middle 50% of all scores (25% cut each side).

    As scipy's ``trim_mean(x, 0.25)`` (and rliable's IQM): ``int(0.25 n)`` scores are
    dropped from each end of the sorted scores.

    >>> iqm([1.0, 2.0, 3.0, 4.0, 100.0, 6.0, 7.0, 8.0])
    5.0
    """
    x = np.sort(_scores(scores).ravel())
    cut = int(0.25 * x.size)
    return float(np.mean(x[cut : x.size - cut]))


_STATS: dict[str, Callable[[np.ndarray], float]] = {
    "iqm": iqm,
    "mean": lambda x: float(np.mean(x)),
    "median": lambda x: float(np.median(x)),
}


@dataclass(frozen=True)
class Interval:
    """A point estimate and its bootstrap confidence interval ``[low, high]``."""

    statistic: str
    value: float
    low: float
    high: float
    confidence: float
    runs: int

    def __str__(self) -> str:
        return f"{self.value:.1f} [{self.low:.1f}, {self.high:.1f}]"


def stratified_bootstrap_ci(
    scores: Sequence[float] | np.ndarray,
    statistic: Statistic = "iqm",
    *,
    confidence: float = 0.95,
    reps: int = 10_000,
    seed: int = 0,
) -> Interval:
    """The ``statistic`` of ``scores`` with a percentile stratified-bootstrap interval.

    Each of ``reps`` resamples draws, for every task (column) separately, as many runs as
    it has, with replacement; the interval is the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` quantiles of the statistic over the resamples. The draws come
    from ``np.random.default_rng(seed)``, so an interval is reproducible.
    """
    if statistic not in _STATS:
        raise ConfigError(f"statistic must be one of {sorted(_STATS)}; got {statistic!r}")
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"confidence must be in (0, 1); got {confidence}")
    if reps < 1:
        raise ConfigError(f"reps must be >= 1; got {reps}")
    x = _scores(scores)
    fn = _STATS[statistic]
    runs, tasks = x.shape
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, runs, size=(reps, runs, tasks))
    resampled = np.take_along_axis(x[None, :, :], idx, axis=1)
    values = np.array([fn(r) for r in resampled])
    lo, hi = np.quantile(values, [(1 - confidence) / 2, (1 + confidence) / 2])
    return Interval(statistic, fn(x), float(lo), float(hi), confidence, runs)


def aggregate(
    scores: Sequence[float] | np.ndarray, *, reps: int = 10_000, seed: int = 0
) -> dict[str, Interval]:
    """IQM, mean and median of ``scores``, each with its 95% stratified bootstrap interval."""
    return {
        s: stratified_bootstrap_ci(scores, s, reps=reps, seed=seed)  # type: ignore[arg-type]
        for s in ("iqm", "mean", "median")
    }


def performance_profile(
    scores: Sequence[float] | np.ndarray, taus: Sequence[float] | np.ndarray
) -> np.ndarray:
    """The fraction of runs (over all tasks) whose score is above each ``tau``.

    >>> performance_profile([10.0, 200.0, 500.0, 500.0], [0.0, 100.0, 475.0]).tolist()
    [1.0, 0.75, 0.5]
    """
    x = _scores(scores).ravel()
    t = np.asarray(taus, dtype=np.float64)
    return np.mean(x[None, :] > t[:, None], axis=1)
