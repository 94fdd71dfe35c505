"""``markovrl train ALGO --env ID ...``: train any registered model-free agent into a run directory.

The flags of each algorithm are derived from its config dataclass, so they cannot
drift from the library. Settings merge in rising priority: the preset
(``--preset NAME``, TOML shipped in ``markovrl/presets/``), a config file
(``--config FILE``), ``--set key=value`` items, then the per-field flags. ``--resume
RUN_DIR`` continues a run from its last checkpoint up to its budget (or a new
``--steps``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

from markovrl.algorithms import AlgorithmInfo, get_algorithm, trainable
from markovrl.cli._common import add_env_arguments, print_json
from markovrl.config import (
    add_config_arguments,
    config_from_args,
    config_to_dict,
    load_preset,
    load_toml,
)
from markovrl.envs.make import make_env, parse_env_kwargs
from markovrl.errors import ConfigError
from markovrl.runs import Run

CHECKPOINT = "checkpoint"


def register(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        help="train an agent (q-learning, sarsa, monte-carlo, dqn, ppo, ...)",
        description="Train an agent. `markovrl train ALGO --help` lists that algorithm's flags.",
        add_help=False,
    )
    p.add_argument("algo", nargs="?", metavar="ALGO", help=f"one of: {', '.join(trainable())}")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=run)


def set_device(device: str | None) -> None:
    """Choose JAX's backend before it starts: ``cpu``, ``gpu`` (CUDA) or ``auto``."""
    if device in (None, "auto"):
        return
    if device not in ("cpu", "gpu"):
        raise ConfigError(f"--device must be auto, cpu or gpu; got {device!r}")
    os.environ["JAX_PLATFORMS"] = "cuda" if device == "gpu" else "cpu"


def algorithm_parser(info: AlgorithmInfo, cls: Any) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"markovrl train {info.name}",
        description=f"Train {info.title} ({info.model}, {info.kind}, {info.policy}).",
    )
    add_env_arguments(p, required=False)
    p.add_argument("--preset", default=None, help="a preset shipped with markovrl")
    p.add_argument("--config", default=None, metavar="FILE", help="a TOML config file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    p.add_argument("--steps", type=int, default=None, help="environment steps to train for")
    p.add_argument("--episodes", type=int, default=None, help="episodes to train for")
    p.add_argument("--seed", type=int, default=None, help="random seed")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory to write")
    p.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue this run")
    p.add_argument("--eval-episodes", type=int, default=10, help="greedy episodes at the end")
    p.add_argument("--device", default="auto", help="auto, cpu or gpu (deep agents)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_config_arguments(p, cls.Config, skip=("seed",))
    return p


def _config_file(path: str, algo: str) -> dict[str, Any]:
    data = load_toml(path)
    for key in (algo, "agent"):
        if isinstance(data.get(key), dict):
            return dict(data[key])
    return {k: v for k, v in data.items() if not isinstance(v, dict)}


def run(args: argparse.Namespace) -> int:
    if not args.algo:
        raise ConfigError(f"name an algorithm: markovrl train ALGO; one of {', '.join(trainable())}")
    info = get_algorithm(args.algo)
    if info.model == "model-based":
        raise ConfigError(f"{info.name} plans with a model: use `markovrl solve ENV_ID`")
    rest = list(args.rest)
    device = "auto"
    if "--device" in rest and rest.index("--device") + 1 < len(rest):
        device = rest[rest.index("--device") + 1]
    set_device(device)
    cls = info.load()
    ns = algorithm_parser(info, cls).parse_args(rest)
    if ns.steps is not None and ns.steps < 1:
        raise ConfigError(f"--steps must be >= 1; got {ns.steps}")
    if ns.episodes is not None and ns.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1; got {ns.episodes}")
    if ns.resume:
        return _resume(info, cls, ns)

    base: dict[str, Any] = {}
    env_id, env_kwargs = ns.env, parse_env_kwargs(ns.env_kwargs)
    budget: dict[str, Any] = {}
    if ns.preset:
        preset = load_preset(info.name, ns.preset)
        penv = preset.pop("__env__", {})
        budget = preset.pop("__run__", {})
        base.update(preset)
        if env_id is None:
            env_id = penv.get("id")
            env_kwargs = {**penv.get("kwargs", {}), **env_kwargs}
    if ns.config:
        base.update(_config_file(ns.config, info.name))
    if ns.seed is not None:
        base["seed"] = ns.seed
    if env_id is None:
        raise ConfigError("name an environment: --env ID (or a --preset that sets one)")
    cfg = config_from_args(cls.Config, ns, base)
    steps = ns.steps if ns.steps is not None else budget.get("steps")
    episodes = ns.episodes if ns.episodes is not None else budget.get("episodes")
    if ns.steps is not None and ns.episodes is None:
        episodes = None
    if ns.episodes is not None and ns.steps is None:
        steps = None
    if steps is None and episodes is None:
        raise ConfigError("give a budget: --steps N or --episodes N")

    env = make_env(env_id, **env_kwargs)
    agent = cls(env, cfg)
    run_dir = Run.create(info.name, env_id, out=ns.out)
    run_dir.write_config(
        {
            "run": {
                "algo": info.name,
                "env": env_id,
                "env_kwargs": env_kwargs,
                "steps": steps,
                "episodes": episodes,
                "preset": ns.preset,
                "device": device,
            },
            "agent": config_to_dict(cfg),
        }
    )
    return _train_and_report(agent, run_dir, steps, episodes, ns)


def _train_and_report(
    agent: Any, run_dir: Run, steps: int | None, episodes: int | None, ns: argparse.Namespace
) -> int:
    t0 = time.perf_counter()
    interrupted = False
    try:
        train_summary = agent.learn(
            total_steps=steps, episodes=episodes, run=run_dir, show_progress=not ns.quiet
        )
    except KeyboardInterrupt:
        interrupted = True
        train_summary = {"interrupted": True}
    seconds = time.perf_counter() - t0
    ckpt = agent.save(run_dir.path / CHECKPOINT)
    result = None
    if not interrupted and ns.eval_episodes > 0:
        result = agent.evaluate(episodes=ns.eval_episodes, seed=10_000).as_dict()
    summary = {
        "run_dir": str(run_dir.path),
        "checkpoint": str(ckpt),
        "train_seconds": seconds,
        **(train_summary or {}),
        "eval": result,
    }
    prev = run_dir.read_summary()
    if prev.get("train_seconds") is not None and not interrupted:
        summary["train_seconds_total"] = float(prev.get("train_seconds_total", prev["train_seconds"])) + seconds
    run_dir.write_summary(summary)
    run_dir.close()
    if ns.json:
        print_json(summary)
    else:
        from markovrl.agent import EvalResult, format_eval

        print(f"run directory: {run_dir.path}")
        print(f"trained for {seconds:.1f} s" + (" (interrupted; checkpoint saved)" if interrupted else ""))
        if result is not None:
            print("greedy evaluation: " + format_eval(EvalResult(**{**result, "returns": tuple(result["returns"])})))
    return 130 if interrupted else 0


def _resume(info: AlgorithmInfo, cls: Any, ns: argparse.Namespace) -> int:
    run_dir = Run.open(ns.resume)
    conf = run_dir.read_config()
    r = conf.get("run", {})
    if r.get("algo") != info.name:
        raise ConfigError(f"{ns.resume} is a {r.get('algo')} run, not {info.name}")
    env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
    ckpt = Path(run_dir.path) / CHECKPOINT
    agent = cls.load(ckpt, env=env)
    steps = ns.steps if ns.steps is not None else r.get("steps")
    episodes = ns.episodes if ns.episodes is not None else r.get("episodes")
    return _train_and_report(agent, run_dir, steps, episodes, ns)
