"""Train a registered agent into a run directory: the library half of ``markovrl train``.

:func:`resolve` merges an algorithm's settings in rising priority (preset shipped in
``markovrl/presets/``, config file, explicit overrides) into its frozen config dataclass;
:func:`train` builds the environment and agent, writes the run directory
(``config.toml``, ``metrics.csv``, ``checkpoint/``, ``summary.json``), trains for the
budget, evaluates the greedy policy and returns the summary. :func:`resume` continues a
run from its checkpoint. The command line and the sweep runner both call these.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from markovrl.algorithms import AlgorithmInfo, get_algorithm
from markovrl.config import config_from_mapping, config_to_dict, load_preset, load_toml
from markovrl.envs.make import make_env
from markovrl.errors import ConfigError
from markovrl.runs import Run

__all__ = ["CHECKPOINT", "TrainSpec", "resolve", "resume", "set_device", "train"]

CHECKPOINT = "checkpoint"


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


def config_file_table(path: str | os.PathLike[str], algo: str) -> dict[str, Any]:
    """The settings for ``algo`` in a TOML file: its ``[algo]`` or ``[agent]`` table, or the top level."""
    data = load_toml(path)
    for key in (algo, "agent"):
        if isinstance(data.get(key), dict):
            return dict(data[key])
    return {k: v for k, v in data.items() if not isinstance(v, dict)}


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
    """Merge preset < config file < overrides (< seed) into a validated :class:`TrainSpec`."""
    info = get_algorithm(algo)
    if info.model == "model-based":
        raise ConfigError(f"{info.name} plans with a model: use `markovrl solve ENV_ID`")
    for name, v in (("steps", steps), ("episodes", episodes)):
        if v is not None and v < 1:
            raise ConfigError(f"{name} must be >= 1; got {v}")
    set_device(device)
    cls = info.load()
    base: dict[str, Any] = {}
    kwargs = dict(env_kwargs or {})
    budget: dict[str, Any] = {}
    if preset:
        table = load_preset(info.name, preset)
        penv = table.pop("__env__", {})
        budget = table.pop("__run__", {})
        base.update(table)
        if env_id is None:
            env_id = penv.get("id")
            kwargs = {**penv.get("kwargs", {}), **kwargs}
    if config_file:
        base.update(config_file_table(config_file, info.name))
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
    return TrainSpec(info, cls, cfg, env_id, kwargs, steps, episodes, preset, device)


def train(
    spec: TrainSpec,
    out: str | os.PathLike[str] | None = None,
    show_progress: bool = False,
    eval_episodes: int = 10,
    base: str | os.PathLike[str] = "runs",
) -> dict[str, Any]:
    """Train ``spec`` into a fresh run directory; return the summary (also in ``summary.json``)."""
    env = make_env(spec.env_id, **dict(spec.env_kwargs))
    agent = spec.agent_cls(env, spec.config)
    run = Run.create(spec.info.name, spec.env_id, out=out, base=base)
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
    return _learn_and_summarise(agent, run, spec.steps, spec.episodes, show_progress, eval_episodes)


def resume(
    run_dir: str | os.PathLike[str],
    algo: str | None = None,
    steps: int | None = None,
    episodes: int | None = None,
    show_progress: bool = False,
    eval_episodes: int = 10,
) -> dict[str, Any]:
    """Continue ``run_dir`` from its checkpoint up to its budget (or a new ``steps``)."""
    run = Run.open(run_dir)
    r = run.read_config().get("run", {})
    if algo is not None and r.get("algo") != algo:
        raise ConfigError(f"{run_dir} is a {r.get('algo')} run, not {algo}")
    info = get_algorithm(str(r.get("algo")))
    set_device(r.get("device", "auto"))
    cls = info.load()
    env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
    agent = cls.load(Path(run.path) / CHECKPOINT, env=env)
    steps = steps if steps is not None else r.get("steps")
    episodes = episodes if episodes is not None else r.get("episodes")
    return _learn_and_summarise(agent, run, steps, episodes, show_progress, eval_episodes)


def _learn_and_summarise(
    agent: Any,
    run: Run,
    steps: int | None,
    episodes: int | None,
    show_progress: bool,
    eval_episodes: int,
) -> dict[str, Any]:
    prev = run.read_summary()
    t0 = time.perf_counter()
    interrupted = False
    try:
        learned = agent.learn(
            total_steps=steps, episodes=episodes, run=run, show_progress=show_progress
        )
    except KeyboardInterrupt:
        interrupted = True
        learned = {}
    seconds = time.perf_counter() - t0
    ckpt = agent.save(run.path / CHECKPOINT)
    result = None
    if not interrupted and eval_episodes > 0:
        result = agent.evaluate(episodes=eval_episodes, seed=10_000).as_dict()
    summary = {
        "run_dir": str(run.path),
        "checkpoint": str(ckpt),
        "interrupted": interrupted,
        "train_seconds": seconds,
        "train_seconds_total": float(prev.get("train_seconds_total", 0.0)) + seconds,
        **(learned or {}),
        "eval": result,
    }
    run.write_summary(summary)
    run.close()
    return summary
