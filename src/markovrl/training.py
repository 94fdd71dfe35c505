"""Train a registered agent into a run directory: the library half of ``markovrl train``.

:func:`resolve` merges an algorithm's settings in rising priority (preset shipped in
``markovrl/presets/``, config file, explicit overrides) into its frozen config dataclass;
:func:`train` builds the environment and agent, writes the run directory
(``config.toml``, ``metrics.csv``, ``checkpoint/``, ``summary.json``), trains for the
budget, evaluates the greedy policy and returns the summary. :func:`resume` continues a
run from its checkpoint. The command line and the sweep runner both call these.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from markovrl.algorithms import AlgorithmInfo, get_algorithm
from markovrl.checkpoint import ever_saved
from markovrl.config import (
    as_integer,
    config_from_mapping,
    config_to_dict,
    load_preset,
    load_toml,
    show_value,
)
from markovrl.engine import (
    CHECKPOINT,
    CHECKPOINT_SECONDS,
    Budget,
    counters,
    new_run,
    run_learner,
)
from markovrl.envs.make import make_env
from markovrl.errors import CheckpointError, ConfigError
from markovrl.runs import Run

__all__ = [
    "CHECKPOINT",
    "TrainSpec",
    "build_agent",
    "check_device_for",
    "reopen",
    "resolve",
    "resume",
    "set_device",
    "start_run",
    "train",
]


def set_device(device: str | None) -> None:
    """Choose JAX's backend before it starts: ``cpu``, ``gpu`` (CUDA) or ``auto``."""
    if device in (None, "auto"):
        return
    if device not in ("cpu", "gpu"):
        raise ConfigError(f"device must be auto, cpu or gpu; got {device!r}")
    if device == "gpu" and not _has_cuda_plugin():
        raise ConfigError(
            "--device gpu needs JAX's CUDA backend: pip install 'jax[cuda12]' on a machine "
            "with an NVIDIA GPU (or use --device cpu)"
        )
    os.environ["JAX_PLATFORMS"] = "cuda" if device == "gpu" else "cpu"


def check_device_for(info: AlgorithmInfo, device: str | None) -> None:
    """Refuse ``--device gpu`` for an algorithm that never runs on one (the tabular ones
    run compiled on the CPU): asking for CUDA there would only be told to install it."""
    if device == "gpu" and info.extra != "deep":
        raise ConfigError(
            f"{info.name} runs on the CPU (a table, compiled with numba): --device gpu "
            "applies to the deep agents, dqn, a2c and ppo"
        )


def _has_cuda_plugin() -> bool:
    """Whether a JAX CUDA plugin is installed (without starting JAX)."""
    import importlib.util

    for name in ("jax_cuda12_plugin", "jax_cuda13_plugin", "jax_plugins.xla_cuda12"):
        try:
            if importlib.util.find_spec(name) is not None:
                return True
        except (ImportError, ValueError):
            continue
    return False


@dataclass(frozen=True)
class TrainSpec:
    """Everything one training run needs, resolved and validated."""

    info: AlgorithmInfo
    agent_cls: Any
    config: Any
    env_id: str
    env_kwargs: Mapping[str, Any]
    steps: int | None
    episodes: int | None
    preset: str | None = None
    device: str = "auto"


def config_file_table(
    path: str | os.PathLike[str], algo: str, data: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The settings for ``algo`` in a TOML file: its ``[algo]`` or ``[agent]`` table, or the
    top level (``data``: the file's contents, when already read).

    Raises:
        ConfigError: the file has tables but none for ``algo`` (nor ``[agent]``) and no
            top-level settings: a file written for another algorithm.
    """
    data = load_toml(path) if data is None else data
    run = data.get("run")
    if isinstance(run, dict) and isinstance(run.get("algo"), str) and run["algo"] != algo:
        raise ConfigError(
            f"config file {path} is a {run['algo']} run's; train it with markovrl train "
            f"{run['algo']} --config {path}"
        )
    for key in (algo, "agent"):
        if isinstance(data.get(key), dict):  # (a preset's [algo.run] is its budget, not a setting)
            return {k: v for k, v in data[key].items() if not (k == "run" and isinstance(v, dict))}
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = [k for k, v in data.items() if isinstance(v, dict)]
    if tables and not top:
        raise ConfigError(
            f"config file {path} has no [{algo}] table (it has "
            + ", ".join(f"[{t}]" for t in tables)
            + f"): add a [{algo}] or [agent] table"
        )
    return top


def config_file_run(
    path: str | os.PathLike[str], data: Mapping[str, Any], algo: str | None = None
) -> dict[str, Any]:
    """What the TOML file ``path`` (contents ``data``) says of the run: ``env``,
    ``env_kwargs``, ``steps``, ``episodes`` and ``preset``, each checked; the command
    line's flags take precedence over it, and it over a preset's.

    A run folder's ``config.toml`` says it in its ``[run]`` table. A file written as a
    preset is (``markovrl presets show NAME > mine.toml``) reads as the preset does: the
    environment from its ``[env]`` table (``id``, ``kwargs``), the budget from ``[run]``
    and ``algo``'s own ``[algo.run]`` over it.

    Raises:
        ConfigError: a value of the wrong type (named).
    """
    run = data.get("run", {})
    if not isinstance(run, dict):
        raise ConfigError(f"config file {path}: run must be a table ([run])")
    table_of_algo = data.get(algo) if algo is not None else None
    own = table_of_algo.get("run") if isinstance(table_of_algo, dict) else None
    budget = {**run, **own} if isinstance(own, dict) else run
    out: dict[str, Any] = {}
    env, kwargs, where = run.get("env"), run.get("env_kwargs", {}), "[run] env"
    table = data.get("env")
    if env is None and isinstance(table, dict) and table.get("id") is not None:
        env, kwargs, where = table["id"], table.get("kwargs", {}), "[env] id"
    if env is not None:
        if not isinstance(env, str):
            raise ConfigError(f"config file {path}: {where} must be an environment id")
        out["env"] = env
    if not isinstance(kwargs, dict):
        raise ConfigError(f"config file {path}: {where}'s keyword arguments must be a table")
    out["env_kwargs"] = dict(kwargs)
    for name in ("steps", "episodes"):
        if budget.get(name) is not None:
            out[name] = as_integer(f"config file {path}: [run] {name}", budget[name])
    if run.get("preset") is not None:  # the run's [agent] table holds its settings already
        if not isinstance(run["preset"], str):
            raise ConfigError(f"config file {path}: [run] preset must be a preset's name")
        out["preset"] = run["preset"]
    return out


def resolve(
    algo: str,
    env_id: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    preset: str | None = None,
    config_file: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    steps: int | None = None,
    episodes: int | None = None,
    seed: int | None = None,
    device: str = "auto",
) -> TrainSpec:
    """Merge preset < config file < overrides (< seed) into a validated :class:`TrainSpec`.

    The environment and the budget come from the arguments, else the config file's
    ``[run]`` table (a run folder's ``config.toml`` reruns that run), else the preset.

    A learner whose schedules span the run (``schedule_steps``: DQN's epsilon, A2C's and
    PPO's linear step size and clip range) gets the step budget as their horizon unless
    one is set.
    """
    info = get_algorithm(algo)
    if info.model == "model-based":
        raise ConfigError(f"{info.name} plans with a model: use `markovrl solve ENV_ID`")
    base: dict[str, Any] = {}
    kwargs = dict(env_kwargs or {})
    budget: dict[str, Any] = {}
    data = load_toml(config_file) if config_file else {}
    if config_file:  # its [run] table: the env and budget under the command line's own
        ran = config_file_run(config_file, data, info.name)
        if env_id is None and "env" in ran:
            env_id, kwargs = ran["env"], {**ran["env_kwargs"], **kwargs}
        if steps is None and episodes is None:
            steps, episodes = ran.get("steps"), ran.get("episodes")
        preset = ran.get("preset") if preset is None else preset
    for name, v in (("steps", steps), ("episodes", episodes)):
        if v is not None and v < 1:
            raise ConfigError(f"{name} must be >= 1; got {v}")
    check_device_for(info, device)
    set_device(device)
    cls = info.load()
    if preset:
        table = load_preset(info.name, preset)
        penv = table.pop("__env__", {})
        budget = table.pop("__run__", {})
        base.update(table)
        if env_id is None:
            env_id = penv.get("id")
            kwargs = {**penv.get("kwargs", {}), **kwargs}
    if config_file:
        base.update(config_file_table(config_file, info.name, data))
    base.update({k.replace("-", "_"): v for k, v in (overrides or {}).items()})
    if seed is not None:
        base["seed"] = seed
    if env_id is None:
        raise ConfigError("name an environment: --env ID (or a preset that sets one)")
    cfg = config_from_mapping(cls.Config, base, where=f"{info.name} config")
    if steps is None and episodes is None:
        steps, episodes = budget.get("steps"), budget.get("episodes")
    if steps is None and episodes is None:
        raise ConfigError("give a budget: --steps N or --episodes N")
    if getattr(cfg, "schedule_steps", None) == 0 and steps is not None:
        # the schedules' horizon, fixed as the run is created and kept on resume: a run
        # trained to k steps and resumed to its horizon N is the run trained to N at once
        cfg = dataclasses.replace(cfg, schedule_steps=steps)
    return TrainSpec(info, cls, cfg, env_id, kwargs, steps, episodes, preset, device)


def train(
    spec: TrainSpec,
    out: str | os.PathLike[str] | None = None,
    show_progress: bool = False,
    eval_episodes: int = 10,
    base: str | os.PathLike[str] = "runs",
    force: bool = False,
    checkpoint_seconds: float = CHECKPOINT_SECONDS,
    seeds: Iterable[int] | None = None,
    seed_updates: str = "auto",
) -> dict[str, Any]:
    """Train ``spec`` into a fresh run directory; return the summary (also in ``summary.json``).

    With ``seeds`` (``range(10)``), every seed is trained side by side as one batched
    program into ``out/seed-<s>/``, a run folder each (:func:`markovrl.batch_runs.train_seeds`;
    ``seed_updates``: ``auto``, ``vmap`` or ``separate``).

    Raises:
        CheckpointError: ``out`` already holds a run and ``force`` is not set.
    """
    if seeds is not None:
        from markovrl.batch_runs import train_seeds

        return train_seeds(
            spec,
            seeds,
            out,
            show_progress=show_progress,
            eval_episodes=eval_episodes,
            base=base,
            force=force,
            checkpoint_seconds=checkpoint_seconds,
            update=seed_updates,
        )
    agent = build_agent(spec)  # before --force removes anything
    run = start_run(spec, out=out, base=base, force=force)
    return run_learner(
        agent,
        run,
        Budget(spec.steps, spec.episodes),
        show_progress=show_progress,
        eval_episodes=eval_episodes,
        checkpoint_seconds=checkpoint_seconds,
    )


def build_agent(spec: TrainSpec) -> Any:
    """The agent of ``spec`` on a fresh environment, before any training."""
    env = make_env(spec.env_id, **dict(spec.env_kwargs))
    return spec.agent_cls(env, spec.config)


def start_run(
    spec: TrainSpec,
    out: str | os.PathLike[str] | None = None,
    base: str | os.PathLike[str] = "runs",
    force: bool = False,
) -> Run:
    """A fresh run folder for ``spec`` holding its ``config.toml`` (see :func:`new_run`)."""
    run = new_run(spec.info.name, spec.env_id, out=out, base=base, force=force)
    run.write_config(
        {
            "run": {
                "algo": spec.info.name,
                "env": spec.env_id,
                "env_kwargs": dict(spec.env_kwargs),
                "steps": spec.steps,
                "episodes": spec.episodes,
                "preset": spec.preset,
                "device": spec.device,
            },
            "agent": config_to_dict(spec.config),
        }
    )
    return run


def resume(
    run_dir: str | os.PathLike[str],
    algo: str | None = None,
    steps: int | None = None,
    episodes: int | None = None,
    show_progress: bool = False,
    eval_episodes: int = 10,
    checkpoint_seconds: float = CHECKPOINT_SECONDS,
    seed_updates: str = "auto",
) -> dict[str, Any]:
    """Continue ``run_dir`` from its checkpoint up to its budget (or a new total ``steps``/``episodes``).

    The budget is the run's total: a run whose budget is used up is not trained again
    (the summary comes back with ``already_finished`` true); a new total at or below
    what is done is refused. A larger total is written to the run's ``config.toml``.
    A batch of seeds (a folder with ``seeds.json``) continues every seed together
    (:func:`markovrl.batch_runs.resume_seeds`). A run killed outright before its first
    checkpoint (no checkpoint and no summary) is trained again from its ``config.toml``,
    with a warning.

    Raises:
        CheckpointError: ``run_dir`` is not a run folder, or its checkpoint is missing or bad.
        ConfigError: ``algo`` is not the run's algorithm, or the new total is not above
            what is done.
    """
    from markovrl.batch_runs import is_batch, resume_seeds

    if is_batch(run_dir):
        return resume_seeds(
            run_dir,
            algo,
            steps,
            episodes,
            show_progress=show_progress,
            eval_episodes=eval_episodes,
            checkpoint_seconds=checkpoint_seconds,
            update=seed_updates,
        )
    agent, run, budget = reopen(run_dir, algo, steps, episodes)
    return run_learner(
        agent,
        run,
        budget,
        show_progress=show_progress,
        eval_episodes=eval_episodes,
        resumed=True,
        checkpoint_seconds=checkpoint_seconds,
    )


def _killed_before_its_first_checkpoint(run: Run) -> bool:
    """A training run folder with no checkpoint, no save cut short beside it, and no
    summary: the process training it was killed outright (SIGKILL, a crash, the power)
    before it first saved; its config is all there is to go on, and all it needs."""
    if (run.path / "summary.json").exists():
        return False  # it ended once: its checkpoint was removed since
    return not ever_saved(run.path / CHECKPOINT)


def _agent_table_agrees(
    run_dir: str | os.PathLike[str], conf: Mapping[str, Any], agent: Any
) -> None:
    """Refuse to resume a run whose ``config.toml`` ``[agent]`` table was edited: a resume
    goes on with the checkpoint's settings, so an edit there would be ignored without a word.
    Settings the learner adjusts to its run (``RUN_ADJUSTED``, such as DQN's
    ``learning_starts`` in a run shorter than it) are the checkpoint's to keep.

    Raises:
        ConfigError: naming the first setting that differs, or the table's bad entry.
    """
    cfg_cls = type(agent.config)
    where = f"{run_dir}/config.toml [agent]"
    asked = config_from_mapping(cfg_cls, conf.get("agent", {}), where=where)
    for f in dataclasses.fields(asked):
        if f.name in getattr(cfg_cls, "RUN_ADJUSTED", ()):
            continue
        mine, theirs = getattr(asked, f.name), getattr(agent.config, f.name)
        if mine != theirs:
            algo = conf.get("run", {}).get("algo", "ALGO")
            raise ConfigError(
                f"{where} sets {f.name} = {show_value(mine)}, but its checkpoint was trained "
                f"with {f.name} = {show_value(theirs)}: a resume goes on with the checkpoint's "
                f"settings. To train with the edited ones, start a new run from the file: "
                f"markovrl train {algo} --config {run_dir}/config.toml --out NEW_DIR"
            )


def reopen(
    run_dir: str | os.PathLike[str],
    algo: str | None = None,
    steps: int | None = None,
    episodes: int | None = None,
) -> tuple[Any, Run, Budget]:
    """``(agent, run, budget)`` of a run to continue: :func:`resume` before the training.

    Raises:
        CheckpointError, ConfigError: as :func:`resume`.
    """
    run = Run.open(run_dir)
    method = run.planning_method()
    if method is None:
        run.hold()  # before its checkpoint is read: another process may be writing it
    conf = run.read_config()
    r = conf.get("run", {})
    if method is not None:
        raise CheckpointError(
            f"{run_dir} is a {method} run of markovrl solve, not a training run: it has "
            f"nothing to resume (markovrl eval {run_dir} plays its policy)"
        )
    if "algo" not in r or "env" not in r:
        raise CheckpointError(f"{run_dir}/config.toml has no [run] algo and env")
    if algo is not None and r.get("algo") != algo:
        raise ConfigError(
            f"{run_dir} is a {r.get('algo')} run, not {algo}: "
            f"resume it with markovrl train {r.get('algo')} --resume {run_dir}"
        )
    info = get_algorithm(str(r.get("algo")))
    set_device(r.get("device", "auto"))
    cls = info.load()
    if _killed_before_its_first_checkpoint(run):
        warnings.warn(
            f"{run_dir} has no checkpoint: it was stopped outright before its first; "
            "training it again from the start",
            RuntimeWarning,
            stacklevel=2,
        )
        where = f"{run.path / 'config.toml'} [agent]"
        env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
        agent = cls(env, config_from_mapping(cls.Config, conf.get("agent", {}), where=where))
    else:  # on the env of the run's config.toml, checked against the checkpoint's
        agent = cls.load(Path(run.path) / CHECKPOINT)
        _agent_table_agrees(run_dir, conf, agent)
    done = counters(agent)
    for name, v in (("steps", steps), ("episodes", episodes)):
        if v is not None and v <= done[name]:
            raise ConfigError(
                f"--{name} {v} is at or below the {done[name]} {name} {run_dir} has done "
                f"(--{name} is the run's total): give a larger total to train on"
            )
    if steps is not None or episodes is not None:
        budget = Budget(steps, episodes)
        if (budget.steps, budget.episodes) != (r.get("steps"), r.get("episodes")):
            conf["run"] = {**r, "steps": budget.steps, "episodes": budget.episodes}
            run.write_config(conf)
    else:
        budget = Budget(r.get("steps"), r.get("episodes"))
    return agent, run, budget
