"""Runs of many seeds at once: one configuration's seeds trained side by side, a run folder each.

One seed of deep RL is an anecdote (DESIGN.md, Statistics), and N lone runs cost N runs.
:func:`train_seeds` trains the seeds of one :class:`~markovrl.training.TrainSpec` in one
process: each seed is the agent a lone ``markovrl train`` with that seed builds, in its
own run folder ``OUT/seed-<s>/`` (``config.toml``, ``metrics.csv``, ``checkpoint/``,
``best/``, ``summary.json``, TensorBoard), driven by :func:`markovrl.engine.run_learner`
exactly as a lone run is, so that ``markovrl eval``, ``plot`` and ``--resume`` take a
seed's folder like any run's. The seeds' updates run as one batched program
(:mod:`markovrl.deep.seeds`). ``OUT/seeds.json`` lists the batch; SIGINT/SIGTERM stop every
seed after the same update, each with its checkpoint and a summary marked interrupted, and
:func:`resume_seeds` continues them all.
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import os
import re
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from markovrl.config import SEED_MAX
from markovrl.engine import CHECKPOINT_SECONDS, Budget, StopOnSignal, run_learner
from markovrl.errors import CheckpointError, ConfigError, RunInUse
from markovrl.runs import Run, atomic_write_json, folder_in_use, make_folder

__all__ = [
    "MAX_SEEDS",
    "SEEDS_FILE",
    "check_seeds",
    "is_batch",
    "parse_seeds",
    "resume_seeds",
    "seed_dirs",
    "train_seeds",
]

SEEDS_FILE = "seeds.json"
MAX_SEEDS = 1024  # seeds in one batch (each holds its own networks, replay and envs)


def check_seeds(seeds: Iterable[int]) -> tuple[int, ...]:
    """The seeds as a tuple of distinct integers in ``[0, 2^32 - 1]``.

    Raises:
        ConfigError: not integers, none, duplicates, out of range or more than MAX_SEEDS.
    """
    if isinstance(seeds, str):  # iterable, a character at a time
        raise ConfigError(
            f"seeds must be integers such as range(10); got the string {seeds!r} "
            "(parse_seeds reads the command line's --seeds 0-9 form)"
        )
    try:
        items = list(seeds)
    except TypeError:
        raise ConfigError(f"seeds must be integers such as range(10); got {seeds!r}") from None
    out: list[int] = []
    for s in items:
        if isinstance(s, bool) or not isinstance(s, numbers.Integral):  # numpy's too
            raise ConfigError(f"seeds must be integers; got {s!r}")
        if not 0 <= int(s) <= SEED_MAX:
            raise ConfigError(f"seed {s} is outside [0, {SEED_MAX}]")
        out.append(int(s))
    if not out:
        raise ConfigError("seeds is empty: give at least one seed")
    dup = sorted({s for s in out if out.count(s) > 1})
    if dup:
        raise ConfigError(f"seeds has duplicates: {dup}")
    if len(out) > MAX_SEEDS:
        raise ConfigError(f"{len(out)} seeds is more than {MAX_SEEDS} in one batch")
    return tuple(out)


_ITEM = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-9"`` (both ends included), ``"0,3,5"`` or a mix such as ``"0-3,7"``.

    >>> parse_seeds("0-2,7")
    (0, 1, 2, 7)

    Raises:
        ConfigError: naming the item that is not a seed or a range ``LOW-HIGH``.
    """
    seeds: list[int] = []
    for item in str(text).split(","):
        m = _ITEM.match(item.strip())
        if m is None:
            raise ConfigError(
                f"--seeds item {item.strip()!r} is not a seed or a range LOW-HIGH "
                "(e.g. --seeds 0-9 or --seeds 0,3,5)"
            )
        lo = int(m.group(1))
        hi = lo if m.group(2) is None else int(m.group(2))
        if hi < lo:
            raise ConfigError(f"--seeds range {item.strip()!r} ends below its start")
        if hi - lo >= MAX_SEEDS:
            raise ConfigError(f"--seeds range {item.strip()!r} is more than {MAX_SEEDS} seeds")
        seeds.extend(range(lo, hi + 1))
    return check_seeds(seeds)


def is_batch(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a batch of seeds (a folder holding ``seeds.json``)."""
    return (Path(path) / SEEDS_FILE).is_file()


def seed_dirs(path: str | os.PathLike[str]) -> list[Path]:
    """The run folders of the batch at ``path``, in its seeds' order.

    Raises:
        CheckpointError: ``seeds.json`` is not a batch record.
    """
    return [Path(path) / f"seed-{s}" for s in _read_record(Path(path))["seeds"]]


def _read_record(path: Path) -> dict[str, Any]:
    p = path / SEEDS_FILE
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{p} is not a batch record: {exc}") from None
    if not isinstance(rec, dict) or not isinstance(rec.get("seeds"), list):
        raise CheckpointError(f"{p} has no list of seeds")
    try:
        rec["seeds"] = list(check_seeds(rec["seeds"]))
    except ConfigError as exc:
        raise CheckpointError(f"{p}: {exc}") from None
    return rec


def _prepare_out(out: Path, force: bool) -> None:
    """Refuse an ``out`` that holds anything but (with ``force``) a batch, which is removed."""
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return
    if not out.is_dir() or not is_batch(out):
        raise CheckpointError(
            f"{out} exists and is not a markovrl batch of seeds; choose another --out"
        )
    if not force:
        raise CheckpointError(
            f"{out} already holds a batch of seeds; continue it with --resume {out}, "
            "replace it with --force, or choose another --out"
        )
    for d in seed_dirs(out):
        busy = folder_in_use(d)
        if busy is not None:
            raise RunInUse(busy)
    ours = {SEEDS_FILE, *(p.name for p in seed_dirs(out))}
    other = sorted(p.name for p in out.iterdir() if p.name not in ours)
    if other:
        raise CheckpointError(
            f"{out} holds {', '.join(other)} besides its seeds; --force does not remove them"
        )
    shutil.rmtree(out)


def train_seeds(
    spec: Any,
    seeds: Iterable[int],
    out: str | os.PathLike[str] | None = None,
    show_progress: bool = False,
    eval_episodes: int = 10,
    base: str | os.PathLike[str] = "runs",
    force: bool = False,
    checkpoint_seconds: float = CHECKPOINT_SECONDS,
    update: str = "auto",
) -> dict[str, Any]:
    """Train ``spec`` once per seed, side by side, into ``out/seed-<s>/``; the batch's summary.

    The summary holds ``run_dir`` (``out``), ``seeds``, ``runs`` (each seed's own summary,
    as ``summary.json`` in its folder), ``interrupted`` (any seed) and ``finished``
    (every seed). ``update``: how the seeds' updates run
    (:func:`markovrl.deep.seeds.update_mode`).

    Raises:
        ConfigError: bad seeds, or an algorithm without a batched update.
        CheckpointError: ``out`` already holds something (see ``force``).
    """
    from markovrl.training import build_agent, start_run

    seeds = check_seeds(seeds)
    specs = [
        dataclasses.replace(spec, config=dataclasses.replace(spec.config, seed=s)) for s in seeds
    ]
    agents = [build_agent(sp) for sp in specs]  # before --force removes anything
    batch = _batch_of(agents, spec.info.name, update)
    if out is None:
        root = Run.create(spec.info.name, f"{spec.env_id}-seeds", base=base).path
    else:
        root = Path(out)
        _prepare_out(root, force)
    make_folder(root)
    record = {"algo": spec.info.name, "env": spec.env_id, "seeds": list(seeds)}
    atomic_write_json(root / SEEDS_FILE, record)
    runs = [start_run(sp, out=root / f"seed-{s}") for sp, s in zip(specs, seeds, strict=True)]
    budgets = [Budget(spec.steps, spec.episodes)] * len(seeds)
    return _train_batch(
        root, seeds, batch, runs, budgets, False, show_progress, eval_episodes, checkpoint_seconds
    )


def resume_seeds(
    out: str | os.PathLike[str],
    algo: str | None = None,
    steps: int | None = None,
    episodes: int | None = None,
    show_progress: bool = False,
    eval_episodes: int = 10,
    checkpoint_seconds: float = CHECKPOINT_SECONDS,
    update: str = "auto",
) -> dict[str, Any]:
    """Continue every seed of the batch at ``out`` (see :func:`markovrl.training.resume`)."""
    from markovrl.training import reopen

    root = Path(out)
    rec = _read_record(root)
    seeds = tuple(rec["seeds"])
    opened = [reopen(d, algo, steps, episodes) for d in seed_dirs(root)]
    batch = _batch_of([a for a, _, _ in opened], str(rec.get("algo", algo)), update)
    runs = [r for _, r, _ in opened]
    budgets = [b for _, _, b in opened]
    return _train_batch(
        root, seeds, batch, runs, budgets, True, show_progress, eval_episodes, checkpoint_seconds
    )


def _batch_of(agents: list[Any], algo: str, update: str) -> Any:
    from markovrl.deep.seeds import UpdateBatch, batchable

    if not all(batchable(a) for a in agents):
        raise ConfigError(
            f"--seeds trains the seeds of dqn, a2c and ppo (on an MLP) as one batched "
            f"program; {algo} has no batched path (train one seed per command, or use "
            "markovrl sweep)"
        )
    return UpdateBatch(agents, update)


class _StopAll:
    """What the batch's signal guard stops: every seed, after the same batched update."""

    def __init__(self, batch: Any) -> None:
        self.batch = batch

    @property
    def _stop(self) -> bool:
        return bool(self.batch.stop_requested)

    @_stop.setter
    def _stop(self, value: bool) -> None:
        if value:
            self.batch.request_stop()


def _train_batch(
    root: Path,
    seeds: tuple[int, ...],
    batch: Any,
    runs: list[Run],
    budgets: list[Budget],
    resumed: bool,
    show_progress: bool,
    eval_episodes: int,
    checkpoint_seconds: float,
) -> dict[str, Any]:
    """Each seed's :func:`run_learner` in its own thread; the signals are the batch's."""
    from markovrl.deep.seeds import side_by_side

    received: list[int] = []  # one record of signals for the batch and each of its runs

    def job(i: int) -> Any:
        agent = batch.agents[i]
        guard = StopOnSignal(agent, received=received)
        return lambda: run_learner(
            agent,
            runs[i],
            budgets[i],
            show_progress=show_progress and i == 0,
            eval_episodes=eval_episodes,
            resumed=resumed,
            checkpoint_seconds=checkpoint_seconds,
            guard=guard,
        )

    with StopOnSignal(_StopAll(batch), received=received):
        summaries = side_by_side(batch, [job(i) for i in range(len(seeds))])
    return {
        "run_dir": str(root),
        "seeds": list(seeds),
        "runs": summaries,
        "interrupted": any(bool(s.get("interrupted")) for s in summaries),
        "finished": all(bool(s.get("finished")) for s in summaries),
        "already_finished": all(bool(s.get("already_finished")) for s in summaries),
        "budget": summaries[0].get("budget"),
    }
