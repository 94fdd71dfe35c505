"""``markovrl ablate dqn --env ID --seeds N --steps S``: DQN with and without target network and replay.

Reproduces the experiment behind the text's section 5 quote of Mnih et al. (2015,
Extended Data Table 3): the four variants (both, no target network, no replay, neither),
``--seeds`` runs each, the same budget and greedy evaluations. Writes ``ablation.md`` (the
table: mean final greedy return with a 95% interval per variant), ``ablation.json`` and
``ablation.png`` (the greedy learning curves) into ``--out`` (default a fresh
``runs/ablate-dqn-<env>-<time>/``). The base settings come from ``--preset`` (by default
the shipped preset whose environment is ``--env``, if there is one), then ``--set``.
On ``markovrl/MinAtar-Breakout-v0``, ``--loop compiled`` trains each run with the compiled
loop (acting, env, replay and update in one ``lax.scan``; the same update as the Python
loop's), in calls of ``--eval-every`` steps, which must divide ``--steps``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from markovrl.cli._common import bounded_int, print_json, seed_int
from markovrl.cli.helptext import plain_text
from markovrl.config import known_presets, parse_set
from markovrl.engine import check_new_out
from markovrl.envs.make import make_env, parse_env_kwargs
from markovrl.errors import ConfigError
from markovrl.runs import Run, atomic_write_json, atomic_write_text


def register(sub: Any) -> None:
    p = sub.add_parser(
        "ablate",
        help="ablate DQN's target network and replay buffer (Mnih et al. 2015)",
        description=plain_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("algo", choices=["dqn"], help="the agent to ablate (dqn)")
    p.add_argument("--env", required=True, metavar="ID", help="environment id")
    p.add_argument("--env-kwargs", default=None, metavar="JSON", help="env keyword arguments")
    p.add_argument(
        "--seeds", type=bounded_int(1, 1000), default=3, help="runs per variant (default 3)"
    )
    p.add_argument("--steps", type=bounded_int(1), required=True, help="env steps per run")
    p.add_argument("--preset", default=None, help="base settings (default: the env's preset)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    p.add_argument(
        "--seed",
        type=seed_int,
        default=0,
        help="first seed; runs use SEED .. SEED+N-1 (default: 0)",
    )
    p.add_argument("--eval-every", type=int, default=None, help="steps between greedy evaluations")
    p.add_argument(
        "--eval-episodes",
        type=bounded_int(1),
        default=10,
        help="episodes per greedy evaluation (default: 10)",
    )
    p.add_argument(
        "--loop",
        choices=["python", "compiled"],
        default="python",
        help="the agent's Python loop, or (MinAtar Breakout only) the compiled one "
        "(default: python)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="directory for table, JSON, plot")
    p.add_argument("--force", action="store_true", help="replace the ablation already at --out")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no per-run lines")
    p.set_defaults(func=run)


def _preset_for(env_id: str) -> str | None:
    for name in known_presets():
        text = (resources.files("markovrl") / "presets" / f"{name}.toml").read_text("utf-8")
        data = tomllib.loads(text)
        if "dqn" in data and data.get("env", {}).get("id") == env_id:
            return name
    return None


def _compiled_trainer(args: argparse.Namespace, base: Any, env_kwargs: dict[str, Any]) -> Any:
    """The compiled MinAtar loop as the ablation's trainer, once its settings are checked."""
    from markovrl.deep.ablation import VARIANTS, compiled_trainer, variant_config
    from markovrl.deep.fast.minatar_scan import ScanDQN

    if args.env != "markovrl/MinAtar-Breakout-v0" or env_kwargs:
        raise ConfigError(
            "--loop compiled runs markovrl/MinAtar-Breakout-v0 with its default settings only; "
            f"got --env {args.env}" + (f" with {env_kwargs}" if env_kwargs else "")
        )
    every = args.eval_every if args.eval_every is not None else max(args.steps // 10, 1)
    if args.steps % every:
        raise ConfigError(
            f"--loop compiled evaluates after whole calls of --eval-every {every} steps, "
            f"which must divide --steps {args.steps}"
        )
    for _, target, replay in VARIANTS:  # refuses a setting the compiled loop lacks, by name
        ScanDQN(variant_config(base, target, replay), args.steps)
    return compiled_trainer


def run(args: argparse.Namespace) -> int:
    from markovrl.deep.ablation import VARIANTS, ablate_dqn, ablation_plot, ablation_table
    from markovrl.training import resolve

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {args.seeds}")
    if args.steps < 1:
        raise ConfigError(f"--steps must be >= 1; got {args.steps}")
    if args.eval_every is not None and args.eval_every < 1:
        raise ConfigError(f"--eval-every must be >= 1; got {args.eval_every}")
    preset = args.preset if args.preset is not None else _preset_for(args.env)
    kwargs = parse_env_kwargs(args.env_kwargs)
    spec = resolve(
        "dqn",
        args.env,
        kwargs,
        preset=preset,
        overrides=parse_set(args.set),
        steps=args.steps,
        seed=args.seed,
    )
    base = spec.config
    if base.learning_starts >= args.steps:
        raise ConfigError(
            f"learning_starts {base.learning_starts} is beyond the run of {args.steps} steps"
        )
    env_kwargs = dict(spec.env_kwargs)
    make_env(args.env, **env_kwargs).close()  # an unknown id fails here, before training
    trainer = _compiled_trainer(args, base, env_kwargs) if args.loop == "compiled" else None
    check_new_out(
        args.out, force=args.force, marker="ablation.json", what="ablation", resumable=False
    )

    done = [0]

    def progress_line(variant: str, seed: int, r: dict[str, Any]) -> None:
        done[0] += 1
        if not args.quiet:
            print(
                f"{variant:28s} seed {seed}: final greedy return {r['final_return']:.1f} "
                f"({r['seconds']:.1f} s)",
                file=sys.stderr,
            )

    try:
        result = ablate_dqn(
            lambda: make_env(args.env, **env_kwargs),
            base,
            steps=args.steps,
            seeds=args.seeds,
            eval_every=args.eval_every,
            eval_episodes=args.eval_episodes,
            on_run=progress_line,
            trainer=trainer,
        )
    except KeyboardInterrupt:  # the variants are compared side by side: a part is no table
        total = len(VARIANTS) * args.seeds
        print(
            f"interrupted after {done[0]} of {total} runs; an ablation is written whole, so "
            "nothing was (an earlier one in --out is kept)",
            file=sys.stderr,
        )
        return 130
    result["env"] = args.env
    result["preset"] = preset
    table = ablation_table(result, args.env)
    if args.out is not None and Path(args.out).is_dir() and args.force:
        shutil.rmtree(args.out)  # an earlier ablation, replaced once this one is done
    out = Run.create("ablate-dqn", args.env, out=args.out, tensorboard=False)
    paths = {
        "table": atomic_write_text(out.path / "ablation.md", table),
        "json": atomic_write_json(out.path / "ablation.json", result),
        "plot": ablation_plot(result, out.path / "ablation.png", args.env)
        and out.path / "ablation.png",
    }
    if args.json:
        print_json({**result, "files": {k: str(v) for k, v in paths.items()}})
    else:
        print(table)
        print(f"written: {', '.join(str(v) for v in paths.values())}")
    return 0
