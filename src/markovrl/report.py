"""Learning results over seeds, as Agarwal et al. (2021) ask them to be reported.

A run's score is its greedy evaluation: the *final* one (the policy at the end, from
``summary.json``'s ``eval``) and the *best* one (the highest periodic evaluation, the policy
``best/`` delivers). :func:`read_scores` collects them from run folders (a batch of seeds,
``OUT/seeds.json``, stands for its seeds' runs) and :func:`summarize` gives the IQM, mean and
median of each with 95% stratified bootstrap intervals (:mod:`markovrl.stats`; runs are
resampled within each environment, the task), beside the performance profile: the
fraction of runs scoring above each threshold tau (:func:`profiles`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from markovrl.errors import CheckpointError, ConfigError
from markovrl.runs import Run, each_once
from markovrl.stats import Interval, aggregate, performance_profile

__all__ = [
    "RunScore",
    "by_algorithm",
    "profiles",
    "read_scores",
    "run_dirs",
    "score_matrix",
    "summarize",
]

Which = Literal["final", "best"]


@dataclass(frozen=True)
class RunScore:
    """One run's final and best greedy evaluation (``None`` where the run has none)."""

    run_dir: str
    algo: str
    env: str
    seed: int | None
    steps: int | None
    final: float | None
    best: float | None
    interrupted: bool

    def score(self, which: Which) -> float | None:
        return self.final if which == "final" else self.best


def run_dirs(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The run folders named by ``paths``, each once; a batch of seeds stands for its seeds'
    runs (see :func:`markovrl.runs.each_once`).

    Raises:
        CheckpointError: a path that is neither a run folder nor a batch of seeds.
    """
    from markovrl.batch_runs import is_batch, seed_dirs

    out: list[Path] = []
    for p in map(Path, paths):
        if is_batch(p):
            out.extend(seed_dirs(p))
        elif (p / "config.toml").is_file():
            out.append(p)
        else:
            raise CheckpointError(
                f"{p} is neither a markovrl run folder (config.toml) nor a batch of seeds "
                "(seeds.json)"
            )
    return each_once(out)


def read_scores(paths: Iterable[str | os.PathLike[str]]) -> list[RunScore]:
    """Every named run's :class:`RunScore`, read from its ``config.toml`` and ``summary.json``.

    Raises:
        CheckpointError: a folder that is not a run, or a run without a summary yet.
    """
    scores = []
    for d in run_dirs(paths):
        run = Run.open(d)
        conf = run.read_config()
        method = run.planning_method()
        if method is not None:
            raise CheckpointError(
                f"{d} is a {method} run of markovrl solve: it has no learning to report "
                f"(markovrl eval {d} plays its policy, the learners' yardstick)"
            )
        summary = run.read_summary()
        if not summary:
            raise CheckpointError(f"{d} has no summary.json yet (the run has not ended)")
        ev, best = summary.get("eval"), summary.get("best")
        seed = conf.get("agent", {}).get("seed")
        steps = summary.get("steps_done")
        scores.append(
            RunScore(
                run_dir=str(d),
                algo=str(conf.get("run", {}).get("algo", "?")),
                env=str(conf.get("run", {}).get("env", "?")),
                seed=int(seed) if isinstance(seed, int) else None,
                steps=int(steps) if isinstance(steps, int) else None,
                final=_number(ev.get("mean_return")) if isinstance(ev, dict) else None,
                best=_number(best.get("mean_return")) if isinstance(best, dict) else None,
                interrupted=bool(summary.get("interrupted")),
            )
        )
    return scores


def _number(x: Any) -> float | None:
    """A summary's return, or None: not a number, or not a finite one (JSON's NaN)."""
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def score_matrix(runs: Sequence[RunScore], which: Which) -> np.ndarray | None:
    """Scores as ``(runs, tasks)``, one column per environment; ``None`` if a run has none.

    Raises:
        ConfigError: the environments have different numbers of runs (a stratified
            bootstrap resamples as many runs as each task has).
    """
    if not runs or any(r.score(which) is None for r in runs):
        return None
    envs = sorted({r.env for r in runs})
    cols = [[r.score(which) for r in runs if r.env == e] for e in envs]
    if len({len(c) for c in cols}) > 1:
        counts = ", ".join(f"{e}: {len(c)}" for e, c in zip(envs, cols, strict=True))
        raise ConfigError(f"every environment needs as many runs for a report; got {counts}")
    return np.array(cols, dtype=np.float64).T


def summarize(
    runs: Sequence[RunScore], *, reps: int = 10_000, seed: int = 0
) -> dict[str, dict[str, Interval] | None]:
    """``{"final": ..., "best": ...}``: IQM, mean and median with 95% stratified bootstrap
    intervals (``None`` where some run lacks that score)."""
    out: dict[str, dict[str, Interval] | None] = {}
    for which in ("final", "best"):
        x = score_matrix(runs, which)  # type: ignore[arg-type]
        out[which] = None if x is None else aggregate(x, reps=reps, seed=seed)
    return out


def by_algorithm(runs: Sequence[RunScore]) -> dict[str, list[RunScore]]:
    """The runs of each algorithm, in the order the algorithms first appear: statistics
    pool the seeds of one method, never two methods' runs (an IQM of q-learning's and
    DQN's scores together describes neither)."""
    out: dict[str, list[RunScore]] = {}
    for r in runs:
        out.setdefault(r.algo, []).append(r)
    return out


def profiles(runs: Sequence[RunScore], n_taus: int = 201) -> dict[str, Any]:
    """The performance profile of each score the runs have: ``{"taus", "final", "best"}``.

    ``taus`` span the scores' range (a little beyond each end); each profile is the fraction
    of runs scoring above each tau (:func:`markovrl.stats.performance_profile`).
    """
    mats = {w: score_matrix(runs, w) for w in ("final", "best")}  # type: ignore[arg-type]
    have = [m for m in mats.values() if m is not None]
    if not have:
        raise ConfigError("no run has a final or best evaluation to draw a profile of")
    lo = min(float(m.min()) for m in have)
    hi = max(float(m.max()) for m in have)
    pad = 0.05 * (hi - lo) if hi > lo else 1.0
    taus = np.linspace(lo - pad, hi + pad, n_taus)
    out: dict[str, Any] = {"taus": taus}
    for w, m in mats.items():
        if m is not None:
            out[w] = performance_profile(m, taus)
    return out
