"""``markovrl train ALGO --env ID ...``: train any registered model-free agent into a run directory.

The flags of each algorithm are derived from its config dataclass, so they cannot drift
from the library. Settings merge in rising priority: the preset (``--preset NAME``),
a config file (``--config FILE``), ``--set key=value`` items, then the per-field flags.
``--out`` on an existing run is refused unless ``--resume RUN_DIR`` continues it (up to
its budget, or a new total ``--steps``/``--episodes``) or ``--force`` replaces it; on
resume, every flag that would change the run is refused by name. The work itself is
:mod:`markovrl.training`'s.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from markovrl.algorithms import AlgorithmInfo, get_algorithm, trainable
from markovrl.api import presets
from markovrl.batch_runs import parse_seeds
from markovrl.cli._common import (
    Parser,
    add_env_arguments,
    bounded_int,
    check_out_dir,
    print_json,
    seed_int,
)
from markovrl.config import add_config_arguments, parse_set
from markovrl.engine import CHECKPOINT_SECONDS
from markovrl.envs.make import parse_env_kwargs
from markovrl.errors import ConfigError
from markovrl.training import check_device_for, resolve, resume, set_device, train


def register(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        help="train an agent (q-learning, sarsa, monte-carlo, dqn, ppo, ...)",
        description="Train an agent. `markovrl train ALGO --help` lists that algorithm's flags. "
        f"ALGO is one of: {', '.join(trainable())}.",
    )
    p.add_argument("algo", nargs="?", metavar="ALGO", help=f"one of: {', '.join(trainable())}")
    p.add_argument(
        "rest", nargs=argparse.REMAINDER, help="the algorithm's flags (markovrl train ALGO --help)"
    )
    p.set_defaults(func=run)


def algorithm_parser(info: AlgorithmInfo, cls: Any) -> argparse.ArgumentParser:
    p = Parser(
        prog=f"markovrl train {info.name}",
        description=f"Train {info.title} ({info.model}, {info.kind}, {info.policy}).",
    )
    add_env_arguments(p, required=False)
    have = [x.name for x in presets() if info.name in x.algorithms]
    p.add_argument(
        "--preset",
        default=None,
        metavar="NAME",
        help=f"a preset shipped with markovrl for {info.name}: {', '.join(have) or 'none'} "
        "(markovrl presets lists them all)",
    )
    p.add_argument("--config", default=None, metavar="FILE", help="a TOML config file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    p.add_argument(
        "--steps", type=bounded_int(1), default=None, help="the run's total environment steps"
    )
    p.add_argument("--episodes", type=bounded_int(1), default=None, help="the run's total episodes")
    p.add_argument("--seed", type=seed_int, default=None, help="random seed")
    p.add_argument(
        "--seeds",
        default=None,
        metavar="LIST",
        help="train these seeds side by side as one batched program (0-9, 0,3,5): "
        "OUT/seed-<s>/ is a run each (dqn, a2c, ppo)",
    )
    p.add_argument(
        "--seed-updates",
        choices=("auto", "vmap", "separate"),
        default="auto",
        help="with --seeds: one vmap-ed update for all seeds, or each seed's own "
        "(default: auto, separate on a CPU and vmap on a GPU)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="run directory to write")
    p.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue this run")
    p.add_argument("--force", action="store_true", help="replace the run already at --out")
    p.add_argument(
        "--checkpoint-seconds",
        type=float,
        default=CHECKPOINT_SECONDS,
        metavar="SECONDS",
        help=f"write the checkpoint at least this often while training (default: {CHECKPOINT_SECONDS:g})",
    )
    p.add_argument(
        "--eval-episodes",
        type=bounded_int(0),
        default=10,
        help="greedy episodes at the end (default: 10)",
    )
    p.add_argument(
        "--device", default="auto", help="auto, cpu or gpu, for deep agents (default: auto)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_config_arguments(p, cls.Config, skip=("seed",))
    return p


def run(args: argparse.Namespace) -> int:
    if not args.algo:
        raise ConfigError(
            f"name an algorithm: markovrl train ALGO; one of {', '.join(trainable())}"
        )
    info = get_algorithm(args.algo)
    if info.model == "model-based":
        raise ConfigError(f"{info.name} plans with a model: use `markovrl solve ENV_ID`")
    rest = list(args.rest)
    for i, arg in enumerate(rest):  # before the agent's module starts JAX
        device = rest[i + 1] if arg == "--device" and i + 1 < len(rest) else None
        device = arg.split("=", 1)[1] if arg.startswith("--device=") else device
        if device is not None:
            check_device_for(info, device)
            set_device(device)
    cls = info.load()
    ns = algorithm_parser(info, cls).parse_args(rest)
    check_out_dir(ns.out)
    seeds = None if ns.seeds is None else parse_seeds(ns.seeds)
    if seeds is not None and ns.seed is not None:
        raise ConfigError("give --seed N or --seeds LIST, not both")
    if ns.resume:
        refuse_changes_on_resume(ns)
        summary = resume(
            ns.resume,
            info.name,
            ns.steps,
            ns.episodes,
            not ns.quiet,
            ns.eval_episodes,
            checkpoint_seconds=ns.checkpoint_seconds,
            seed_updates=ns.seed_updates,
        )
        if summary.get("already_finished"):
            b = summary.get("budget") or {}
            total = " and ".join(f"{v} {k}" for k, v in b.items() if v is not None)
            print(
                f"{ns.resume} has already finished its budget ({total}); nothing to train. "
                "Give a larger total (--steps N or --episodes N) to train on."
            )
            return 0
    else:
        overrides: dict[str, Any] = dict(parse_set(ns.set))
        overrides.update(
            {k[5:]: v for k, v in vars(ns).items() if k.startswith("cfg__") and v is not None}
        )
        spec = resolve(
            info.name,
            ns.env,
            parse_env_kwargs(ns.env_kwargs),
            preset=ns.preset,
            config_file=ns.config,
            overrides=overrides,
            steps=ns.steps,
            episodes=ns.episodes,
            seed=ns.seed,
            device=ns.device,
        )
        budget_note = getattr(spec.config, "budget_note", None)
        note = budget_note(spec.steps) if budget_note is not None and spec.steps else None
        if note:
            print(f"note: {note}", file=sys.stderr)
        summary = train(
            spec,
            out=ns.out,
            show_progress=not ns.quiet,
            eval_episodes=ns.eval_episodes,
            force=ns.force,
            checkpoint_seconds=ns.checkpoint_seconds,
            seeds=seeds,
            seed_updates=ns.seed_updates,
        )
    report(summary, ns.json)
    return 130 if summary.get("interrupted") else 0


def refuse_changes_on_resume(ns: argparse.Namespace) -> None:
    """On ``--resume``, refuse by name every flag that would change the run (budget aside).

    Raises:
        ConfigError: naming each such flag given.
    """
    given = [
        f"--{name}"
        for name, value in (
            ("env", ns.env),
            ("env-kwargs", ns.env_kwargs),
            ("preset", ns.preset),
            ("config", ns.config),
            ("seed", ns.seed),
            ("seeds", ns.seeds),
            ("set", ns.set or None),
        )
        if value is not None
    ]
    given += [
        "--" + k[5:].replace("_", "-")
        for k, v in vars(ns).items()
        if k.startswith("cfg__") and v is not None
    ]
    if ns.force:
        given.append("--force")
    if ns.out is not None:
        given.append("--out")
    if given:
        raise ConfigError(
            f"--resume continues {ns.resume} as it was configured; {', '.join(given)} would "
            "change the run: start a new run with --out instead (only --steps/--episodes, "
            "the run's totals, may change on resume)"
        )


def report(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print_json(summary)
        return
    from markovrl.agent import EvalResult, format_eval

    if "seeds" in summary:  # a batch of seeds: one line per seed's run
        n = len(summary["seeds"])
        print(f"batch of {n} seeds: {summary['run_dir']} (markovrl report {summary['run_dir']})")
        for s in summary["runs"]:
            ev, best = s.get("eval"), s.get("best")
            line = f"final {ev['mean_return']:.1f}" if ev else "no final evaluation"
            if best:
                line += f", best {best['mean_return']:.1f} (step {best['step']})"
            print(f"  {s['run_dir']}: {line}")
        seconds = max((s.get("train_seconds", 0.0) for s in summary["runs"]), default=0.0)
        note = " (interrupted; checkpoints saved)" if summary.get("interrupted") else ""
        print(f"trained for {seconds:.1f} s{note}")
        return
    print(f"run directory: {summary['run_dir']}")
    note = " (interrupted; checkpoint saved)" if summary.get("interrupted") else ""
    if summary.get("interrupted") and summary.get("finished"):  # the budget was done
        note = (
            f" (its budget done; the closing evaluation interrupted: markovrl eval "
            f"{summary['run_dir']} plays it)"
        )
    print(f"trained for {summary['train_seconds']:.1f} s{note}")
    ev = summary.get("eval")
    if ev is not None:
        print(
            "evaluation of the learned policy: "
            + format_eval(EvalResult(**{**ev, "returns": tuple(ev["returns"])}))
        )
    best = summary.get("best")
    if best is not None:
        print(
            f"best periodic evaluation: mean return {best['mean_return']:.2f} at step "
            f"{best['step']}, kept in {best['checkpoint']} (what `markovrl eval "
            f"{summary['run_dir']}` evaluates; --final for the last)"
        )
