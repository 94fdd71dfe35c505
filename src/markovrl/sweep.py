"""Sweeps: many seeds and many settings of one algorithm, each trial an ordinary run.

RL results need repeats: one seed of Q-learning or DQN says little about the algorithm
(text sections 4-5 quote single curves; a sweep turns them into a mean and an interval).
A sweep file names the algorithm, the environment, the budget, a fixed ``[config]`` table
and either a ``[grid]`` (every combination of the listed values) or a ``[random]`` search
(``n_samples`` draws, each key ``{low, high, log}`` or ``{choices}``), times a list of
seeds. :func:`load_sweep` parses and checks it, :func:`expand` makes the trials,
:func:`validate` resolves every trial's config through :func:`markovrl.training.resolve`
before any runs, :func:`execute` runs the trials on a backend (a local process pool or Ray,
see :mod:`markovrl.distributed`), writing ``sweep.json`` atomically after every trial so an
interrupted sweep resumes where it stopped, and :func:`aggregate` reduces the final greedy
evaluation returns to a mean and a 95% t-interval per configuration, ranked.
"""

from __future__ import annotations

import base64
import contextlib
import datetime as _dt
import difflib
import itertools
import json
import math
import os
import shutil
import signal
import tempfile
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from markovrl.config import INT_MAX, SEED_MAX, load_toml
from markovrl.envs.make import check_env_id, env_packages, import_env_package
from markovrl.errors import CheckpointError, ConfigError, RunInUse
from markovrl.runs import atomic_write_bytes, atomic_write_json, hold_folder, make_folder

__all__ = [
    "MAX_ATTEMPTS",
    "STATE_FILE",
    "Backend",
    "SweepSpec",
    "SweepState",
    "aggregate",
    "check_new_dir",
    "create_state",
    "execute",
    "expand",
    "inside",
    "load_state",
    "load_sweep",
    "plot_sweep",
    "run_trial",
    "sweep_from_mapping",
    "t_interval",
    "validate",
]

STATE_FILE = "sweep.json"
MAX_ATTEMPTS = 2  # a crashing trial is retried once
MAX_TRIALS = 10_000  # configurations x seeds in one sweep
FORMAT = "markovrl-sweep"

TOP_KEYS = (
    "name",
    "algo",
    "env",
    "env_kwargs",
    "preset",
    "steps",
    "episodes",
    "eval_episodes",
    "seeds",
    "n_seeds",
    "config",
    "grid",
    "random",
)


# --------------------------------------------------------------------------- the sweep file
@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file: what to train, on what, for how long, over which settings."""

    algo: str
    env: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    steps: int | None = None
    episodes: int | None = None
    eval_episodes: int = 10
    seeds: tuple[int, ...] = (0, 1, 2)
    config: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] | None = None
    random: dict[str, Any] | None = None
    preset: str | None = None
    name: str = "sweep"

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "algo": self.algo,
            "env": self.env,
            "env_kwargs": dict(self.env_kwargs),
            "steps": self.steps,
            "episodes": self.episodes,
            "eval_episodes": self.eval_episodes,
            "seeds": list(self.seeds),
            "config": dict(self.config),
            "preset": self.preset,
        }
        if self.grid is not None:
            out["grid"] = {k: list(v) for k, v in self.grid.items()}
        if self.random is not None:
            out["random"] = dict(self.random)
        return out


def _check_int(where: str, value: Any, minimum: int, maximum: int = INT_MAX) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where} must be an integer; got {value!r:.80}")
    shown = value if value.bit_length() <= 64 else f"an integer of {value.bit_length()} bits"
    if value < minimum:
        raise ConfigError(f"{where} must be >= {minimum}; got {shown}")
    if value > maximum:
        raise ConfigError(f"{where} must be <= {maximum}; got {shown}")
    return value


def _check_table(where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a table; got {type(value).__name__} {value!r}")
    return dict(value)


def sweep_from_mapping(data: Mapping[str, Any], where: str = "sweep file") -> SweepSpec:
    """Check a sweep's keys and types; every mistake is a ConfigError naming the key."""
    data = dict(data)
    if isinstance(data.get("sweep"), Mapping):  # an optional [sweep] table for the top keys
        data = {**{k: v for k, v in data.items() if k != "sweep"}, **data["sweep"]}
    for key in data:
        if key not in TOP_KEYS:
            close = difflib.get_close_matches(key, TOP_KEYS, n=3, cutoff=0.5)
            hint = f"did you mean {', '.join(close)}?" if close else f"known: {', '.join(TOP_KEYS)}"
            raise ConfigError(f"unknown key {key!r} in {where}; {hint}")
    for key in ("algo", "env"):
        if key not in data:
            raise ConfigError(f"{where} must name {key} (e.g. {key} = ...)")
        if not isinstance(data[key], str) or not data[key]:
            raise ConfigError(f"{where}: {key} must be a string; got {data[key]!r}")
    check_env_id(data["env"], f"{where}: env")
    steps = data.get("steps")
    episodes = data.get("episodes")
    if steps is None and episodes is None:
        raise ConfigError(f"{where} must give a budget: steps = N or episodes = N")
    if steps is not None:
        steps = _check_int(f"{where}: steps", steps, 1)
    if episodes is not None:
        episodes = _check_int(f"{where}: episodes", episodes, 1)
    eval_episodes = _check_int(f"{where}: eval_episodes", data.get("eval_episodes", 10), 1)
    if "seeds" in data and "n_seeds" in data:
        raise ConfigError(f"{where}: give seeds = [...] or n_seeds = N, not both")
    if "seeds" in data:
        seeds_raw = data["seeds"]
        if not isinstance(seeds_raw, list) or not seeds_raw:
            raise ConfigError(
                f"{where}: seeds must be a non-empty list of integers; got {seeds_raw!r}"
            )
        seeds = tuple(_check_int(f"{where}: seeds", s, 0, SEED_MAX) for s in seeds_raw)
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"{where}: seeds has duplicates: {list(seeds)}")
    else:
        seeds = tuple(range(_check_int(f"{where}: n_seeds", data.get("n_seeds", 3), 1, MAX_TRIALS)))
    env_kwargs = _check_table(f"{where}: env_kwargs", data.get("env_kwargs", {}))
    config = _check_table(f"{where}: [config]", data.get("config", {}))
    if "seed" in config:
        raise ConfigError(f"{where}: [config] must not set seed; the sweep sets it (seeds = [...])")
    grid = random = None
    if "grid" in data and "random" in data:
        raise ConfigError(f"{where}: give a [grid] or a [random] table, not both")
    if "grid" in data:
        grid = _parse_grid(_check_table(f"{where}: [grid]", data["grid"]), where)
        _no_overlap(grid, config, "grid", where)
    if "random" in data:
        random = _parse_random(_check_table(f"{where}: [random]", data["random"]), where)
        _no_overlap(random["params"], config, "random", where)
    preset = data.get("preset")
    if preset is not None and not isinstance(preset, str):
        raise ConfigError(f"{where}: preset must be a string; got {preset!r}")
    name = data.get("name", "sweep")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}: name must be a string; got {name!r:.80}")
    n_configs = math.prod(len(v) for v in grid.values()) if grid else 1
    if random is not None:
        n_configs = random["n_samples"]
    if n_configs * len(seeds) > MAX_TRIALS:
        raise ConfigError(
            f"{where}: {n_configs} configurations x {len(seeds)} seeds is over {MAX_TRIALS} trials"
        )
    return SweepSpec(
        algo=data["algo"],
        env=data["env"],
        env_kwargs=env_kwargs,
        steps=steps,
        episodes=episodes,
        eval_episodes=eval_episodes,
        seeds=seeds,
        config=config,
        grid=grid,
        random=random,
        preset=preset,
        name=name,
    )


def _no_overlap(
    params: Mapping[str, Any], config: Mapping[str, Any], table: str, where: str
) -> None:
    both = sorted(set(params) & set(config))
    if both:
        raise ConfigError(f"{where}: {', '.join(both)} is in both [config] and [{table}]")
    if "seed" in params:
        raise ConfigError(f"{where}: [{table}] must not vary seed; use seeds = [...]")


def _parse_grid(grid: dict[str, Any], where: str) -> dict[str, list[Any]]:
    if not grid:
        raise ConfigError(f"{where}: [grid] is empty; give at least one key = [values]")
    out: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if not isinstance(values, list):
            raise ConfigError(
                f"{where}: grid.{key} must be a list of values such as [0.1, 0.5]; got {values!r}"
            )
        if not values:
            raise ConfigError(f"{where}: grid.{key} is an empty list; give at least one value")
        twice = next((v for i, v in enumerate(values) if v in values[:i]), None)
        if twice is not None:  # two configurations alike: a trial trained twice, weighed twice
            raise ConfigError(f"{where}: grid.{key} lists {twice!r} twice; give each value once")
        out[key] = list(values)
    return out


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _parse_random(table: dict[str, Any], where: str) -> dict[str, Any]:
    if "n_samples" not in table:
        raise ConfigError(f"{where}: [random] needs n_samples = N")
    n = _check_int(f"{where}: random.n_samples", table.pop("n_samples"), 1, MAX_TRIALS)
    seed = _check_int(f"{where}: random.seed", table.pop("seed", 0), 0, SEED_MAX)
    if not table:
        raise ConfigError(f"{where}: [random] has no keys to sample; give key = {{low, high}}")
    params: dict[str, dict[str, Any]] = {}
    for key, dist in table.items():
        if not isinstance(dist, Mapping):
            raise ConfigError(
                f"{where}: random.{key} must be a table such as {{low = 1e-4, high = 1e-2, log = true}} "
                f"or {{choices = [...]}}; got {dist!r}"
            )
        dist = dict(dist)
        extra = set(dist) - {"low", "high", "log", "choices"}
        if extra:
            raise ConfigError(
                f"{where}: random.{key} has unknown field(s) {', '.join(sorted(extra))}; "
                "use low, high, log or choices"
            )
        if "choices" in dist:
            if set(dist) - {"choices"}:
                raise ConfigError(f"{where}: random.{key}: choices cannot be mixed with low/high")
            if not isinstance(dist["choices"], list) or not dist["choices"]:
                raise ConfigError(f"{where}: random.{key}.choices must be a non-empty list")
        else:
            lo: Any = dist.get("low")
            hi: Any = dist.get("high")
            if not (_number(lo) and _number(hi)):
                raise ConfigError(f"{where}: random.{key} needs numbers low and high; got {dist!r}")
            if lo > hi:
                raise ConfigError(f"{where}: random.{key}: low {lo} > high {hi}")
            log = dist.get("log", False)
            if not isinstance(log, bool):
                raise ConfigError(f"{where}: random.{key}.log must be true or false")
            if log and lo <= 0:
                raise ConfigError(f"{where}: random.{key}: log scale needs low > 0; got {lo}")
        params[key] = dist
    return {"n_samples": n, "seed": seed, "params": params}


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and check a sweep TOML file."""
    return sweep_from_mapping(load_toml(path), where=f"sweep file {path}")


def _sample(dist: Mapping[str, Any], rng: np.random.Generator) -> Any:
    if "choices" in dist:
        choices = list(dist["choices"])
        return choices[int(rng.integers(len(choices)))]
    lo, hi, log = dist["low"], dist["high"], bool(dist.get("log", False))
    integer = isinstance(lo, int) and isinstance(hi, int)
    if log:
        x = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        return round(x) if integer else x
    if integer:
        return int(rng.integers(lo, hi + 1))
    return float(rng.uniform(lo, hi))


def configurations(spec: SweepSpec) -> list[dict[str, Any]]:
    """The varied settings of each configuration, in a fixed order (grid order or draw order)."""
    if spec.grid is not None:
        keys = list(spec.grid)
        return [
            dict(zip(keys, combo, strict=True)) for combo in itertools.product(*spec.grid.values())
        ]
    if spec.random is not None:
        rng = np.random.default_rng(spec.random["seed"])
        params = spec.random["params"]
        return [
            {k: _sample(d, rng) for k, d in params.items()} for _ in range(spec.random["n_samples"])
        ]
    return [{}]


def label(params: Mapping[str, Any]) -> str:
    """``learning_rate=0.1, epsilon=0.05`` (or ``(fixed config)``)."""
    if not params:
        return "(fixed config)"
    return ", ".join(f"{k}={_fmt(v)}" for k, v in params.items())


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def expand(spec: SweepSpec) -> list[dict[str, Any]]:
    """One record per (configuration, seed): ``c00-seed0``, ``c00-seed1``, ..., all pending."""
    trials = []
    for i, params in enumerate(configurations(spec)):
        cid = f"c{i:02d}"
        for seed in spec.seeds:
            trials.append(
                {
                    "id": f"{cid}-seed{seed}",
                    "config_id": cid,
                    "params": params,
                    "seed": seed,
                    "status": "pending",
                    "attempts": 0,
                    "run_dir": f"trials/{cid}-seed{seed}",
                    "result": None,
                    "error": None,
                }
            )
    return trials


def validate(spec: SweepSpec, trials: Sequence[Mapping[str, Any]] | None = None) -> None:
    """Resolve every configuration through :func:`markovrl.training.resolve`, and make the env once.

    Any unknown algorithm, unknown config key or ill-typed value is raised here, naming the
    configuration, before a single trial runs.
    """
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    seen: set[str] = set()
    for rec in trials if trials is not None else expand(spec):
        if rec["config_id"] in seen:
            continue
        seen.add(rec["config_id"])
        try:
            resolve(
                spec.algo,
                spec.env,
                spec.env_kwargs,
                preset=spec.preset,
                overrides={**spec.config, **rec["params"]},
                steps=spec.steps,
                episodes=spec.episodes,
                seed=int(rec["seed"]),
            )
        except ConfigError as exc:
            where = f" ({rec['config_id']}: {label(rec['params'])})" if rec["params"] else ""
            raise ConfigError(f"sweep{where}: {exc}") from None
    env = make_env(spec.env, **spec.env_kwargs)
    env.close()


def payload(
    spec: SweepSpec, rec: Mapping[str, Any], sweep_dir: Path, gather: bool = False
) -> dict[str, Any]:
    """Everything a worker needs to run one trial, as plain data."""
    return {
        "id": rec["id"],
        "config_id": rec["config_id"],
        "params": dict(rec["params"]),
        "seed": int(rec["seed"]),
        "algo": spec.algo,
        "env": spec.env,
        "env_kwargs": dict(spec.env_kwargs),
        "preset": spec.preset,
        "config": {**spec.config, **rec["params"]},
        "steps": spec.steps,
        "episodes": spec.episodes,
        "eval_episodes": spec.eval_episodes,
        "run_dir": str(inside(sweep_dir, rec["run_dir"], f"trial {rec['id']}: run_dir")),
        "sweep_dir": str(sweep_dir.resolve()),
        "env_packages": env_packages(),  # named on the driver's command line, never in a file
        "gather": gather,
    }


# --------------------------------------------------------------------------- the trial
def inside(root: str | os.PathLike[str], path: str | os.PathLike[str], what: str) -> Path:
    """``root / path`` resolved (symlinks followed); refused unless it lies strictly inside ``root``.

    Every path markovrl reads from a file (a trial's ``run_dir`` in ``sweep.json``, a
    gathered file's name) goes through here before anything is written or deleted there,
    so a hostile or careless file cannot reach outside the folder the user named.
    """
    base = Path(root).resolve()
    target = (base / path).resolve()
    if base not in target.parents:
        raise CheckpointError(f"{what} {str(path)!r} leaves {root}; refused")
    return target


def _trial_spec(trial: Mapping[str, Any], seed: int) -> Any:
    """The :class:`~markovrl.training.TrainSpec` of a trial's payload, with ``seed``."""
    from markovrl.training import resolve

    for package in trial.get("env_packages", ()):
        import_env_package(package)
    return resolve(
        trial["algo"],
        trial["env"],
        trial["env_kwargs"],
        preset=trial.get("preset"),
        overrides=trial["config"],
        steps=trial["steps"],
        episodes=trial["episodes"],
        seed=seed,
    )


def run_trial(trial: Mapping[str, Any]) -> dict[str, Any]:
    """Train one trial into ``trial["run_dir"]`` with markovrl.training; return its summary.

    ``run_dir`` must lie inside ``trial["sweep_dir"]`` (checked with :func:`inside` before a
    half-written directory of an earlier attempt is removed).
    """
    from markovrl.training import train

    spec = _trial_spec(trial, int(trial["seed"]))
    run_dir = inside(trial["sweep_dir"], trial["run_dir"], "trial run_dir")
    summary = _carry_on(run_dir, int(trial["eval_episodes"]))
    if summary is None:
        summary = train(
            spec, out=run_dir, show_progress=False, eval_episodes=int(trial["eval_episodes"])
        )
    if summary.get("interrupted"):
        raise RuntimeError("training was interrupted")
    return summary


def _carry_on(run_dir: Path, eval_episodes: int) -> dict[str, Any] | None:
    """An earlier attempt's run folder carried on from its checkpoint (the run engine's
    resume, equal to an uninterrupted run), or, where it has none that loads, removed
    (``None``: train afresh). A run that had ended only needs its summary read back."""
    from markovrl.training import resume

    if not run_dir.exists():
        return None
    try:
        return resume(run_dir, show_progress=False, eval_episodes=eval_episodes)
    except RunInUse:  # another process is training it: never removed
        raise
    except CheckpointError:  # half-written before its first checkpoint, or damaged
        shutil.rmtree(run_dir)
        return None


#: algorithms whose seeds can train as one batched program (:mod:`markovrl.batch_runs`)
BATCHED_ALGOS = ("dqn", "a2c", "ppo")


def batches_seeds(spec: SweepSpec, params: Mapping[str, Any]) -> bool:
    """Whether a configuration's seeds train side by side in one task (``--seeds``'s path).

    DQN always; A2C and PPO on an MLP torso (their Nature-CNN update has no batched form).
    """
    from markovrl.training import resolve

    if spec.algo not in BATCHED_ALGOS:
        return False
    ts = resolve(
        spec.algo,
        spec.env,
        spec.env_kwargs,
        preset=spec.preset,
        overrides={**spec.config, **params},
        steps=spec.steps,
        episodes=spec.episodes,
        seed=spec.seeds[0],
    )
    return spec.algo == "dqn" or getattr(ts.config, "torso", "mlp") == "mlp"


def _group_dir(state: SweepState, cid: str) -> str:
    """``trials/<cid>-seeds``, or ``-seeds-2``, ... where a done trial's run lies there."""
    taken = [str(r["run_dir"]) for r in state.trials if r["status"] == "done"]
    name, k = f"trials/{cid}-seeds", 1
    while any(t.startswith(name + "/") for t in taken):
        k += 1
        name = f"trials/{cid}-seeds-{k}"
    return name


def run_seed_group(trial: Mapping[str, Any]) -> dict[str, Any]:
    """Train one configuration's seeds (``trial["group"]``) as one batch into ``trial["run_dir"]``.

    The folder becomes a batch of seeds (``seeds.json``, ``seed-<s>/`` each an ordinary
    run folder, see :func:`markovrl.batch_runs.train_seeds`); returns ``{"runs": {trial
    id: that seed's summary}}``.
    """
    from markovrl.batch_runs import train_seeds

    group = trial["group"]
    spec = _trial_spec(trial, int(group[0]["seed"]))
    root = inside(trial["sweep_dir"], trial["run_dir"], "trial run_dir")
    out = _carry_on(root, int(trial["eval_episodes"]))
    if out is None:
        out = train_seeds(
            spec,
            [int(g["seed"]) for g in group],
            out=root,
            eval_episodes=int(trial["eval_episodes"]),
        )
    if out["interrupted"]:
        raise RuntimeError("training was interrupted")
    return {"runs": {g["id"]: r for g, r in zip(group, out["runs"], strict=True)}}


GATHER_LIMIT = 256 * 2**20  # bytes of run-directory files one gathered trial may send back


def guarded_call(
    fn: Callable[[dict[str, Any]], dict[str, Any]], trial: dict[str, Any]
) -> dict[str, Any]:
    """Run ``fn(trial)`` in a worker; never raise: return ``{"ok", "result" | "error"}``.

    With ``trial["gather"]`` the trial writes into a temporary directory on the worker and
    its files come back base64-encoded in ``"files"``, for clusters without shared storage.
    """
    t0 = time.perf_counter()
    tmp: str | None = None
    try:
        if trial.get("gather"):
            tmp = tempfile.mkdtemp(prefix="markovrl-trial-")
            trial = {**trial, "run_dir": str(Path(tmp) / "run"), "sweep_dir": tmp}
        result = fn(trial)
        out: dict[str, Any] = {"ok": True, "result": json.loads(json.dumps(result, default=str))}
        if tmp is not None:
            out["files"] = _collect(Path(tmp) / "run")
    except Exception as exc:
        out = {
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=20),
        }
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    out["seconds"] = time.perf_counter() - t0
    out["host"] = os.uname().nodename if hasattr(os, "uname") else ""
    return out


def _collect(root: Path) -> dict[str, str]:
    files: dict[str, str] = {}
    total = 0
    for p in sorted(root.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            total += len(data)
            if total > GATHER_LIMIT:
                raise RuntimeError(
                    f"run directory over {GATHER_LIMIT >> 20} MiB; use shared storage"
                )
            files[p.relative_to(root).as_posix()] = base64.b64encode(data).decode("ascii")
    return files


def _unpack(files: Mapping[str, str], sweep_dir: Path, rel_dir: str) -> None:
    run_dir = inside(sweep_dir, rel_dir, "trial run_dir")
    targets = [(inside(run_dir, rel, "gathered file"), data) for rel, data in files.items()]
    if run_dir.exists():
        shutil.rmtree(run_dir)
    for target, data in targets:
        atomic_write_bytes(target, base64.b64decode(data))


# --------------------------------------------------------------------------- state
@dataclass
class SweepState:
    """``sweep.json``: the spec and every trial's status, result and error."""

    directory: Path
    spec: SweepSpec
    trials: list[dict[str, Any]]
    created: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)

    @property
    def path(self) -> Path:
        return self.directory / STATE_FILE

    def save(self) -> None:
        atomic_write_json(
            self.path,
            {
                "format": FORMAT,
                "version": 1,
                "created": self.created,
                "spec": self.spec.as_dict(),
                "history": self.history,
                "trials": self.trials,
            },
        )

    def counts(self) -> dict[str, int]:
        out = {"total": len(self.trials), "done": 0, "failed": 0, "pending": 0}
        for t in self.trials:
            key = t["status"] if t["status"] in ("done", "failed") else "pending"
            out[key] += 1
        return out


def check_new_dir(directory: str | os.PathLike[str]) -> None:
    """Refuse, before any work, a folder a new sweep may not write into: one holding a
    sweep (continue it with ``--resume``) or anything else (a user's files stay theirs).

    Raises:
        ConfigError: ``directory`` exists and is not empty.
    """
    d = Path(directory)
    if (d / STATE_FILE).exists():
        raise ConfigError(
            f"{d} already holds a sweep; continue it with: markovrl sweep --resume {d}"
        )
    if d.exists() and (not d.is_dir() or any(d.iterdir())):
        raise ConfigError(
            f"{d} exists and is not a markovrl sweep folder; choose another --out "
            "(a sweep writes only into a new or empty folder)"
        )


def create_state(spec: SweepSpec, directory: str | os.PathLike[str]) -> SweepState:
    """A fresh sweep directory with every trial pending (refuses a directory holding a sweep)."""
    d = Path(directory)
    check_new_dir(d)
    state = SweepState(
        d, spec, expand(spec), created=_dt.datetime.now().isoformat(timespec="seconds")
    )
    make_folder(d, "sweep folder")
    state.save()
    return state


def load_state(directory: str | os.PathLike[str]) -> SweepState:
    """Open a sweep directory; trials that were running when it stopped become pending.

    ``sweep.json`` is checked whole before anything runs: a file that is not a sweep state,
    a trial record of the wrong shape, a duplicated trial or a ``run_dir`` that leaves the
    sweep directory is a :class:`CheckpointError` naming the file and the trial.
    """
    d = Path(directory)
    p = d / STATE_FILE
    if not p.is_file():
        raise CheckpointError(f"{d} is not a sweep directory (no {STATE_FILE})")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise CheckpointError(f"{p} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{p} is not a markovrl sweep state file")
    if not isinstance(data.get("spec"), dict):
        raise CheckpointError(f"{p}: spec must be an object; got {data.get('spec')!r:.80}")
    spec = sweep_from_mapping(
        {k: v for k, v in data["spec"].items() if v is not None}, where=str(p)
    )
    trials = _check_trials(data.get("trials"), d, str(p))
    history = data.get("history", [])
    if not isinstance(history, list):
        raise CheckpointError(f"{p}: history must be a list")
    created = data.get("created", "")
    return SweepState(d, spec, trials, created if isinstance(created, str) else "", history)


def _check_trials(raw: Any, directory: Path, where: str) -> list[dict[str, Any]]:
    """The trial records of ``sweep.json``, each checked; running ones become pending."""
    if not isinstance(raw, list) or not raw:
        raise CheckpointError(f"{where}: trials must be a non-empty list")
    trials: list[dict[str, Any]] = []
    ids: set[str] = set()
    dirs: set[Path] = set()
    for i, t in enumerate(raw):
        if not isinstance(t, dict):
            raise CheckpointError(f"{where}: trial {i} must be an object; got {t!r:.80}")
        for key in ("id", "config_id", "run_dir"):
            if not isinstance(t.get(key), str) or not t[key]:
                raise CheckpointError(f"{where}: trial {i} {key} must be a string")
        tid = t["id"]
        if not isinstance(t.get("params"), dict):
            raise CheckpointError(f"{where}: trial {tid} params must be an object")
        seed, attempts = t.get("seed"), t.get("attempts", 0)
        for key, v in (("seed", seed), ("attempts", attempts)):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**32:
                raise CheckpointError(f"{where}: trial {tid} {key} must be an integer >= 0")
        if tid in ids:
            raise CheckpointError(f"{where}: trial {tid} appears twice")
        ids.add(tid)
        run_dir = inside(directory, t["run_dir"], f"{where}: trial {tid} run_dir")
        if run_dir in dirs:
            raise CheckpointError(f"{where}: trial {tid} run_dir {t['run_dir']!r} is used twice")
        dirs.add(run_dir)
        t = dict(t)
        if t.get("status") not in ("done", "failed", "pending"):
            t["status"] = "pending"
        if t["status"] == "done" and not isinstance(t.get("result"), dict):
            raise CheckpointError(f"{where}: trial {tid} is done but has no result object")
        trials.append(t)
    return trials


# --------------------------------------------------------------------------- execution
class Backend(Protocol):
    """Where trials run: ``submit`` returns a :class:`concurrent.futures.Future` of guarded_call."""

    name: str
    workers: int
    gather: bool

    def submit(
        self, fn: Callable[[dict[str, Any]], dict[str, Any]], trial: dict[str, Any]
    ) -> Future[Any]: ...

    def restart(self) -> None: ...

    def close(self, cancel: bool = False) -> None: ...


Event = Callable[[str, dict[str, Any]], None]


def execute(
    state: SweepState,
    backend: Backend,
    fn: Callable[[dict[str, Any]], dict[str, Any]] = run_trial,
    max_trials: int | None = None,
    on_event: Event | None = None,
    max_attempts: int = MAX_ATTEMPTS,
    batch_seeds: bool = True,
) -> SweepState:
    """Run every trial not yet done (pending, or failed in an earlier session) on ``backend``.

    With ``batch_seeds`` (and the default ``fn``, no ``max_trials``), the pending seeds of
    a configuration whose algorithm has a batched path (:func:`batches_seeds`) go to one
    task, :func:`run_seed_group`, which trains them side by side into
    ``trials/<config>-seeds/seed-<s>/``; each seed's trial record points there and ends
    done or failed as one.

    At most ``backend.workers`` trials are in flight. ``sweep.json`` is rewritten atomically
    after each trial ends. A trial that raises (or whose worker dies) is retried until it has
    had ``max_attempts`` attempts, then marked failed with its error; the rest go on.
    ``max_trials`` stops after starting that many trials (the rest stay pending, to resume).
    On Ctrl-C the running trials go back to pending, the state is saved, and the
    KeyboardInterrupt propagates. The sweep folder is held for the whole call
    (:func:`markovrl.runs.hold_folder`): a second ``execute`` on it from another process
    raises :class:`~markovrl.errors.RunInUse` before it changes anything.
    """
    held = hold_folder(state.directory)  # one process runs a sweep folder at a time
    try:
        return _execute(state, backend, fn, max_trials, on_event, max_attempts, batch_seeds)
    finally:
        if held is not None:
            held.close()


def _execute(
    state: SweepState,
    backend: Backend,
    fn: Callable[[dict[str, Any]], dict[str, Any]],
    max_trials: int | None,
    on_event: Event | None,
    max_attempts: int,
    batch_seeds: bool,
) -> SweepState:
    grouping = batch_seeds and fn is run_trial and max_trials is None
    runner = _Runner(state, backend, fn, on_event or (lambda kind, rec: None), grouping)
    state.history.append(
        {
            "started": _dt.datetime.now().isoformat(timespec="seconds"),
            "backend": backend.name,
            "workers": backend.workers,
        }
    )
    state.save()
    try:
        with _sigterm_interrupts():
            runner.run(max_trials, max_attempts)
    except BaseException:
        runner.requeue_running()
        state.save()
        backend.close(cancel=True)  # the running trials checkpoint and end
        raise
    state.history[-1]["ended"] = _dt.datetime.now().isoformat(timespec="seconds")
    state.save()
    return state


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM ends a sweep as Ctrl-C does (a KeyboardInterrupt in the main thread), so the
    trials in flight are stopped with a checkpoint and the sweep's state is saved."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


Group = list[dict[str, Any]]


class _Runner:
    """:func:`execute`'s bookkeeping: the trials to do, the ones in flight, and what a
    trial's end (done, retried, failed, or lost with its worker) does to their records."""

    def __init__(
        self,
        state: SweepState,
        backend: Backend,
        fn: Callable[[dict[str, Any]], dict[str, Any]],
        notify: Event,
        grouping: bool,
    ) -> None:
        self.state, self.backend, self.fn, self.notify = state, backend, fn, notify
        self.grouping = grouping
        self.todo: deque[dict[str, Any]] = deque()
        for rec in state.trials:
            if rec["status"] != "done":
                if rec["status"] == "failed":
                    rec["attempts"] = 0  # a resumed sweep gives failed trials a fresh chance
                rec["status"] = "pending"
                self.todo.append(rec)
        self.in_flight: dict[Future[Any], tuple[Group, str]] = {}
        self.started: set[str] = set()
        self.batched: dict[str, bool] = {}

    def run(self, max_trials: int | None, max_attempts: int) -> None:
        """Launch, wait, record, save, until no trial is left to start or in flight."""
        while True:
            self.fill(max_trials)
            if not self.in_flight:
                return
            done, _ = wait(list(self.in_flight), return_when=FIRST_COMPLETED)
            self.collect(done, max_attempts)
            self.state.save()

    def fill(self, max_trials: int | None) -> None:
        """Launch trials until the workers are busy, the queue is empty or ``max_trials``
        fresh trials have started."""
        while self.todo and len(self.in_flight) < self.backend.workers:
            if self.todo[0]["id"] not in self.started:  # a fresh trial, not a retry
                if max_trials is not None and len(self.started) >= max_trials:
                    break
                self.started.add(self.todo[0]["id"])
            self.launch(self.todo.popleft())

    def group_of(self, rec: dict[str, Any]) -> Group:
        """``rec`` and, where its configuration's seeds batch, its pending siblings."""
        cid = rec["config_id"]
        if not self.grouping:
            return [rec]
        if cid not in self.batched:
            self.batched[cid] = batches_seeds(self.state.spec, rec["params"])
        if not self.batched[cid]:
            return [rec]
        siblings = [r for r in self.todo if r["config_id"] == cid]
        for r in siblings:
            self.todo.remove(r)
        return [rec, *siblings]

    def launch(self, rec: dict[str, Any]) -> None:
        state = self.state
        group = self.group_of(rec)
        for r in group:
            r["status"] = "running"
            r["attempts"] = int(r.get("attempts", 0)) + 1
            self.notify("start", r)
        trial = payload(state.spec, rec, state.directory, self.backend.gather)
        run_dir, call = rec["run_dir"], self.fn
        if len(group) > 1:
            run_dir, call = _group_dir(state, rec["config_id"]), run_seed_group
            for r in group:
                r["run_dir"] = f"{run_dir}/seed-{r['seed']}"
            where = inside(state.directory, run_dir, f"trial {rec['id']}: run_dir")
            trial.update(
                run_dir=str(where), group=[{"id": r["id"], "seed": int(r["seed"])} for r in group]
            )
        self.in_flight[self.backend.submit(call, trial)] = (group, run_dir)

    def collect(self, done: Iterable[Future[Any]], max_attempts: int) -> None:
        """Record the ended trials; a broken process pool loses the others in flight too,
        so they go back to the queue (their attempt not counted) and the pool restarts."""
        broken = False
        for fut in done:
            group, run_dir = self.in_flight.pop(fut)
            try:
                out = fut.result()
            except Exception as exc:  # the worker died (BrokenProcessPool, Ray worker crash)
                broken = broken or type(exc).__name__ == "BrokenProcessPool"
                msg = f"worker died: {type(exc).__name__}: {exc}"
                self.finish(group, run_dir, None, msg, max_attempts)
            else:
                self.finish(group, run_dir, out, None, max_attempts)
        if broken:
            for fut, (group, _) in list(self.in_flight.items()):
                self.in_flight.pop(fut)
                for rec in reversed(group):
                    rec["attempts"] -= 1
                    rec["status"] = "pending"
                    self.todo.appendleft(rec)
            self.backend.restart()

    def finish(
        self,
        group: Group,
        run_dir: str,
        out: Mapping[str, Any] | None,
        error: str | None,
        max_attempts: int,
    ) -> None:
        if out is not None and out.get("ok"):
            if out.get("files") is not None:
                _unpack(out["files"], self.state.directory, run_dir)
            for rec in group:
                result = out["result"]["runs"][rec["id"]] if len(group) > 1 else out["result"]
                rec.update(status="done", result=result, error=None)
                rec["seconds"] = out.get("seconds")
                rec["host"] = out.get("host")
                self.notify("done", rec)
            return
        msg = error or (out or {}).get("error") or "unknown error"
        for rec in reversed(group):
            rec["error"] = msg
            if out is not None and out.get("traceback"):
                rec["traceback"] = out["traceback"]
            if rec["attempts"] < max_attempts:
                rec["status"] = "pending"
                self.notify("retry", rec)
                self.todo.appendleft(rec)
            else:
                rec["status"] = "failed"
                self.notify("failed", rec)

    def requeue_running(self) -> None:
        """(On an interrupt.) The trials in flight go back to pending, their attempt uncounted."""
        for group, _ in self.in_flight.values():
            for rec in group:
                rec["status"] = "pending"
                rec["attempts"] = max(0, int(rec["attempts"]) - 1)


# --------------------------------------------------------------------------- results
def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the two ends of the Student-t ``level`` interval of the mean (one value: no width)."""
    x = np.asarray(values, dtype=float)
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan, math.nan
    from scipy import stats

    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half


def trial_return(rec: Mapping[str, Any]) -> float | None:
    """The final greedy evaluation return of a done trial."""
    res = rec.get("result") or {}
    ev = res.get("eval") or {}
    v = ev.get("mean_return")
    return float(v) if v is not None else None


def aggregate(state: SweepState) -> list[dict[str, Any]]:
    """Per configuration: seeds done, mean, 95% t-interval and std of the final greedy return; ranked."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for rec in state.trials:
        groups.setdefault(rec["config_id"], []).append(rec)
    rows = []
    for cid, recs in groups.items():
        done = [r for r in recs if r["status"] == "done" and trial_return(r) is not None]
        rets = [float(trial_return(r)) for r in done]  # type: ignore[arg-type]
        succ = [
            float(sr)
            for r in done
            if (sr := (r["result"].get("eval") or {}).get("success_rate")) is not None
        ]
        row: dict[str, Any] = {
            "config_id": cid,
            "params": dict(recs[0]["params"]),
            "label": label(recs[0]["params"]),
            "n": len(rets),
            "seeds": [int(r["seed"]) for r in done],
            "returns": rets,
            "failed": sum(r["status"] == "failed" for r in recs),
            "pending": sum(r["status"] not in ("done", "failed") for r in recs),
            "mean": None,
            "ci_low": None,
            "ci_high": None,
            "std": None,
            "success_rate": float(np.mean(succ)) if succ else None,
        }
        if rets:
            mean, lo, hi = t_interval(rets)
            row.update(
                mean=mean,
                ci_low=None if math.isnan(lo) else lo,
                ci_high=None if math.isnan(hi) else hi,
                std=float(np.std(rets, ddof=1)) if len(rets) > 1 else 0.0,
            )
        rows.append(row)
    rows.sort(key=lambda r: (r["mean"] is None, -(r["mean"] or 0.0), r["config_id"]))
    for rank, r in enumerate(rows, 1):
        r["rank"] = rank
    return rows


def plot_sweep(
    rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], title: str = ""
) -> Path:
    """A PNG of each configuration's mean final return with its 95% interval, best first."""
    from markovrl.plots import sweep_intervals

    sweep_intervals(rows, out=Path(path), title=title)
    return Path(path)


def summarize(state: SweepState, rows: Iterable[Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """The sweep as one JSON-ready object: counts, ranked configurations, failures."""
    ranked = list(rows if rows is not None else aggregate(state))
    return {
        "sweep_dir": str(state.directory),
        "name": state.spec.name,
        "algo": state.spec.algo,
        "env": state.spec.env,
        "metric": "final greedy evaluation mean return",
        "trials": state.counts(),
        "configs": ranked,
        "best": ranked[0] if ranked and ranked[0]["mean"] is not None else None,
        "failed": [
            {"id": t["id"], "error": t.get("error"), "attempts": t.get("attempts")}
            for t in state.trials
            if t["status"] == "failed"
        ],
    }
