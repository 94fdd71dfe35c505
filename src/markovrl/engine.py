"""The run engine: one loop of bookkeeping around every learner's own work.

A learner (tabular, DQN, A2C, PPO) supplies its step of work (``learn`` towards a
budget, stopping where ``agent._stop`` is set, at a point its state is consistent), its
state (``save``/``load``: arrays in safetensors and JSON, see :mod:`markovrl.checkpoint`),
its counters (:func:`counters`), the ``metrics.csv`` columns it logs (``metric_columns``,
names of :data:`markovrl.runs.VOCABULARY`), a call of ``on_eval`` after each periodic
evaluation, and its greedy evaluation (``evaluate``). The engine owns the rest, once for
all of them: the run folder (an existing one is refused unless the run is resumed or
replaced), the budget (``--steps``/``--episodes`` are the run's totals, on a fresh run
and on resume; a finished run is not trained again), SIGINT and SIGTERM
(:class:`StopOnSignal`: a request to stop at the learner's next consistent point, never
an exception mid-update), ``metrics.csv`` and TensorBoard (columns fixed when the run
starts, appended on resume), the final checkpoint, the best one (``best/``, the highest
periodic greedy evaluation so far: :class:`BestCheckpoint`), the capped final greedy
evaluation and ``summary.json``, which says whether the run was interrupted and reports
the final and the best policy.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from markovrl.checkpoint import check_replaceable, checkpoint_holding
from markovrl.errors import CheckpointError, ConfigError, RunInUse
from markovrl.runs import LOCK_FILE, Run, atomic_write_json, folder_in_use

__all__ = [
    "BEST",
    "CHECKPOINT",
    "BestCheckpoint",
    "Budget",
    "StopOnSignal",
    "check_new_out",
    "check_own_entries",
    "counters",
    "new_run",
    "read_best",
    "run_learner",
]

CHECKPOINT = "checkpoint"
CHECKPOINT_SECONDS = 300.0  # the longest a run goes without writing its checkpoint
BEST = "best"
BEST_RECORD = "best.json"
#: what a run writes into rather than replacing whole: none may be a symbolic link
WRITTEN_IN_PLACE = ("metrics.csv", "tensorboard", CHECKPOINT, BEST)


@dataclass(frozen=True)
class Budget:
    """A run's totals: environment steps and/or episodes (``None``: no limit of that kind)."""

    steps: int | None = None
    episodes: int | None = None

    def reached(self, done: Mapping[str, int]) -> bool:
        """Whether counters ``done`` (``{"steps", "episodes"}``) have used this budget up."""
        return (self.steps is not None and done["steps"] >= self.steps) or (
            self.episodes is not None and done["episodes"] >= self.episodes
        )

    def describe(self) -> str:
        parts = [f"{v} {k}" for k, v in (("steps", self.steps), ("episodes", self.episodes))]
        return " and ".join(p for p in parts if not p.startswith("None"))


def counters(agent: Any) -> dict[str, int]:
    """``{"steps": ..., "episodes": ...}`` done so far by any learner (over its whole life)."""
    return {"steps": int(agent.steps_done), "episodes": int(agent.episodes_done)}


class _Abandoned(Exception):
    """Raised by :class:`StopOnSignal`'s handler where the work under way may simply be
    dropped: the final evaluation, which runs after the checkpoint is saved."""


class StopOnSignal:
    """While training: SIGINT/SIGTERM set ``agent._stop``; the learner stops at its next
    consistent point (between chunks of episodes, after an env step, between rollouts).

    A repeated signal does the same (it never raises mid-update, so the checkpoint that
    follows is always consistent). :attr:`received` holds the signals seen. Handlers are
    installed only in the main thread and restored on exit; entering twice is harmless.
    Guards given one ``received`` list share it (the runs of a batch of seeds).
    """

    def __init__(self, agent: Any, received: list[int] | None = None) -> None:
        self.agent = agent
        self.old: dict[int, Any] = {}
        self.received: list[int] = [] if received is None else received
        self.abandon = False  # set while nothing needs to end consistently (see _Abandoned)

    def _handler(self, signum: int, frame: Any) -> None:
        self.received.append(signum)
        self.agent._stop = True
        if self.abandon:
            raise _Abandoned

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, h in self.old.items():
            signal.signal(sig, h)
        self.old = {}


# --------------------------------------------------------------------------- run folders
def check_new_out(
    out: str | os.PathLike[str] | None,
    *,
    force: bool = False,
    marker: str = "config.toml",
    what: str = "run",
    resumable: bool = True,
) -> None:
    """Refuse, before any work, an existing ``out`` that this command may not replace.

    An empty or missing folder is always fine. A folder holding ``marker`` (this command's
    own output: a run's ``config.toml``) may be replaced with ``force``; a folder holding
    anything else is never replaced. ``resumable``: the message offers ``--resume``.

    Raises:
        CheckpointError: ``out`` exists (the message says how to continue or replace it).
    """
    if out is None:
        return
    p = Path(out)
    inside = checkpoint_holding(p.absolute().parent)
    if inside is not None:  # its next save would refuse a folder holding more than itself
        raise CheckpointError(f"{p} lies inside the checkpoint {inside}; choose another --out")
    if not p.exists() or (p.is_dir() and not any(x.name != LOCK_FILE for x in p.iterdir())):
        return
    if not p.is_dir() or not (p / marker).exists():
        raise CheckpointError(
            f"{p} exists and is not a markovrl {what} folder; choose another --out"
        )
    busy = folder_in_use(p)
    if busy is not None:
        raise RunInUse(busy)
    if not force:
        resume_with = "--resume"
        if marker == "config.toml":  # name what the folder holds
            there = Run.open(p)
            method, algo = there.planning_method(), _algo_of(there)
            if method is not None:  # a solve folder: nothing in it to continue
                what, resumable = f"{method} run (markovrl solve)", False
            elif algo is not None:
                what, resume_with = f"{algo} run", f"markovrl train {algo} --resume"
        resume = f"continue it with {resume_with} {p}, " if resumable else ""
        raise CheckpointError(
            f"{p} already holds a markovrl {what}; {resume}replace it with --force, "
            "or choose another --out"
        )


def check_own_entries(run: Run) -> None:
    """Refuse, before any work, a run folder in which something the run writes into is a
    symbolic link (its rows, event files or checkpoints would land outside the folder; a
    folder passed around, say as a tarball, can hold one), or whose checkpoint or best
    folder holds files of someone's own, which a save never replaces.

    Raises:
        CheckpointError: the message names the link and where it points.
    """
    for name in WRITTEN_IN_PLACE:
        p = run.path / name
        if p.is_symlink():
            raise CheckpointError(
                f"{p} is a symbolic link (to {os.readlink(p)}); a run writes only inside its "
                "folder: replace the link by a copy of what it points to, or train into a "
                "new --out"
            )
    for name in (CHECKPOINT, BEST):  # what a save would refuse, refused before the training
        check_replaceable(run.path / name)


def _algo_of(run: Run) -> str | None:
    """The algorithm a training run's config names, or None (unreadable, or none named)."""
    try:
        algo = run.read_config().get("run", {}).get("algo")
    except CheckpointError:
        return None
    ok = isinstance(algo, str) and re.fullmatch(r"[a-z0-9][a-z0-9-]{0,39}", algo) is not None
    return algo if ok else None  # a name fit to print, whatever the file says


def new_run(
    algo: str,
    env_id: str,
    out: str | os.PathLike[str] | None = None,
    *,
    force: bool = False,
    base: str | os.PathLike[str] = "runs",
    tensorboard: bool = True,
) -> Run:
    """A fresh run folder; an existing ``out`` is refused unless ``force`` replaces it.

    ``force`` replaces only a markovrl run folder (one holding ``config.toml``) or an
    empty one; a folder holding anything else is never deleted.

    Raises:
        CheckpointError: ``out`` exists (the message says to ``--resume`` or ``--force``).
    """
    check_new_out(out, force=force)
    if out is not None and Path(out).is_dir() and any(Path(out).iterdir()):
        shutil.rmtree(out)
    run = Run.create(algo, env_id, out=out, base=base, tensorboard=tensorboard)
    run.hold()  # before its config is written: a second process cannot write its own
    return run


class PeriodicCheckpoint:
    """A learner callback that saves the checkpoint once ``seconds`` have passed since the
    last save (learners call their callbacks where their state is consistent)."""

    def __init__(self, agent: Any, path: Path, seconds: float) -> None:
        self.agent, self.path, self.seconds = agent, path, float(seconds)
        self.last = time.monotonic()

    def __call__(self, step: int, metrics: Any) -> bool:
        if time.monotonic() - self.last >= self.seconds:
            self.agent.save(self.path)
            self.last = time.monotonic()
        return True


class BestCheckpoint:
    """Keep ``best/``: the learner at its highest periodic greedy evaluation so far.

    The learner calls it (``agent.on_eval(step, result)``) after each periodic
    evaluation, at a point where its state is consistent (as RL Zoo's ``EvalCallback``
    keeps ``best_model``). A learner with ``save_policy`` writes only what evaluating
    its policy needs there (DQN: theta, not its replay memory); the others, ``save``.
    ``best.json`` beside it records the step and evaluation; a resumed run goes on from
    that record, so ``best/`` is the best of the whole run.
    """

    def __init__(self, agent: Any, run: Run) -> None:
        self.agent = agent
        self.path = run.path / BEST
        self.record_path = run.path / BEST_RECORD
        self.record: dict[str, Any] | None = read_best(run)

    def __call__(self, step: int, result: Any) -> None:
        if self.record is not None and not result.mean_return > self.record["mean_return"]:
            return
        # what evaluation needs (a deep learner's parameters), else the learner's checkpoint
        getattr(self.agent, "save_policy", self.agent.save)(self.path)
        self.record = {
            "step": int(step),
            "mean_return": float(result.mean_return),
            "std_return": float(result.std_return),
            "episodes": int(result.episodes),
            "checkpoint": str(self.path),
        }
        atomic_write_json(self.record_path, self.record)


def read_best(run: Run) -> dict[str, Any] | None:
    """The run's ``best.json`` record (``None`` when it has no best checkpoint)."""
    p = run.path / BEST_RECORD
    if not p.exists() or not (run.path / BEST).is_dir():
        return None
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{p} is not a best-checkpoint record: {exc}") from None
    if not isinstance(rec, dict) or not isinstance(rec.get("mean_return"), int | float):
        raise CheckpointError(f"{p} has no mean_return")
    return rec


# --------------------------------------------------------------------------- the loop
def run_learner(
    agent: Any,
    run: Run,
    budget: Budget,
    *,
    show_progress: bool = False,
    eval_episodes: int = 10,
    eval_seed: int = 10_000,
    resumed: bool = False,
    callbacks: list[Any] | None = None,
    checkpoint_seconds: float = CHECKPOINT_SECONDS,
    guard: StopOnSignal | None = None,
) -> dict[str, Any]:
    """Train ``agent`` in ``run`` up to the totals of ``budget``; checkpoint, evaluate, summarise.

    Returns the summary also written to ``summary.json``: ``interrupted`` (a signal
    stopped it), ``finished`` (the budget is used up), the counters and budget, the
    learner's own summary, ``eval`` (the final greedy evaluation; ``None`` when
    interrupted or ``eval_episodes`` is 0) and ``best`` (the record of ``best/``, kept
    when the learner evaluates periodically; ``None`` otherwise). ``callbacks`` go to the
    learner's ``learn``. Every ``checkpoint_seconds`` of training the checkpoint is also
    written at the learner's next callback (a point where its state is consistent), so
    a run killed outright (SIGKILL, a crash) resumes from at most that long ago. A
    resumed run whose budget is already used up is not trained
    again: the previous summary comes back with ``already_finished`` true. ``guard``
    replaces the run's own :class:`StopOnSignal` (a batch of seeds shares its signals).

    Raises:
        ConfigError: a fresh run's budget is already used up.
    """
    run.hold()  # a second process on this folder stops here, before it writes anything
    check_own_entries(run)
    done = counters(agent)
    prev = run.read_summary()
    if budget.reached(done):
        if resumed:  # (a run killed outright has no summary yet)
            run.close()
            budget_dict = {"steps": budget.steps, "episodes": budget.episodes}
            return {**prev, "budget": budget_dict, "already_finished": True}
        raise ConfigError(f"the budget ({budget.describe()}) is already used up: {done}")
    guard = StopOnSignal(agent) if guard is None else guard
    t0 = time.perf_counter()
    run.start_metrics(agent.metric_columns(), upto=done["steps"] if resumed else None)
    cadence = PeriodicCheckpoint(agent, run.path / CHECKPOINT, checkpoint_seconds)
    callbacks = [*(callbacks or []), cadence]
    best = BestCheckpoint(agent, run)
    agent.on_eval = best
    with guard:
        agent._stop = False
        learned = _learn(agent, budget, done, run, show_progress, callbacks)
        interrupted = bool(guard.received)
        seconds = time.perf_counter() - t0
        ckpt = agent.save(run.path / CHECKPOINT)
        result = None
        if not interrupted and eval_episodes > 0:
            result = _final_evaluation(agent, guard, eval_episodes, eval_seed)
        interrupted = interrupted or bool(guard.received)
        agent._stop = False
        agent.on_eval = None
        now = counters(agent)
        summary = {
            "run_dir": str(run.path),
            "checkpoint": str(ckpt),
            "interrupted": interrupted,
            "signal": signal.Signals(guard.received[0]).name if guard.received else None,
            "finished": budget.reached(now),
            "budget": {"steps": budget.steps, "episodes": budget.episodes},
            "steps_done": now["steps"],
            "episodes_done": now["episodes"],
            "train_seconds": seconds,
            "train_seconds_total": float(prev.get("train_seconds_total", 0.0)) + seconds,
            **(learned or {}),
            "eval": result,
            "best": best.record,
        }
        run.write_summary(summary)  # a signal now changes nothing: the run is complete
        run.close()
    return summary


def _final_evaluation(
    agent: Any, guard: StopOnSignal, episodes: int, seed: int
) -> dict[str, Any] | None:
    """The run's closing greedy evaluation, or None when a signal came during it: the
    checkpoint is saved by then, so the evaluation is dropped at once (an Atari one of ten
    capped episodes takes minutes) and the summary says the run was interrupted."""
    guard.abandon = True
    try:
        try:
            result: dict[str, Any] = agent.evaluate(episodes=episodes, seed=seed).as_dict()
        finally:
            guard.abandon = False
    except _Abandoned:
        return None
    return result


def _learn(
    agent: Any,
    budget: Budget,
    done: Mapping[str, int],
    run: Run,
    show_progress: bool,
    callbacks: list[Any] | None,
) -> dict[str, Any]:
    """One ``learn`` call towards the run's totals: what is left of them (every learner's
    ``learn`` counts from where it stands, as Stable-Baselines3's does)."""
    steps = None if budget.steps is None else budget.steps - done["steps"]
    episodes = None if budget.episodes is None else budget.episodes - done["episodes"]
    out: dict[str, Any] = agent.learn(
        total_steps=steps,
        episodes=episodes,
        run=run,
        callbacks=callbacks,
        show_progress=show_progress,
    )
    return out
