"""``markovrl eval RUN_DIR``: evaluate a trained run's greedy policy (mean, std, success rate).

A run that evaluated periodically keeps its best policy in ``best/``: that one is
evaluated by default (and the output says so); ``--final`` picks the last checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from markovrl.agent import format_eval
from markovrl.algorithms import get_algorithm
from markovrl.cli._common import bounded_int, print_json, seed_int
from markovrl.engine import BEST, CHECKPOINT, read_best
from markovrl.envs.make import make_env
from markovrl.errors import CheckpointError, ConfigError
from markovrl.runs import Run


def register(sub: Any) -> None:
    p = sub.add_parser(
        "eval",
        help="evaluate a trained run",
        description="Evaluate a trained run's greedy policy: the mean and standard deviation "
        "of the return and the success rate, over --episodes episodes. A run with periodic "
        "evaluation is evaluated at its best checkpoint (best/) unless --final is given.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by markovrl train")
    p.add_argument(
        "--episodes", type=bounded_int(1), default=10, help="greedy episodes to play (default: 10)"
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        default=10_000,
        help="episode i starts from reset seed SEED + i (default: 10000)",
    )
    p.add_argument(
        "--record",
        default=None,
        metavar="FILE",
        help="also play one greedy episode (seed --seed) into FILE, a .gif or .mp4 (default: none)",
    )
    p.add_argument(
        "--final",
        action="store_true",
        help="evaluate the last checkpoint, not the best one (default: best/ when the run has one)",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1; got {args.episodes}")
    run_dir = Run.open(args.run_dir)
    conf = run_dir.read_config()
    r = conf.get("run", {})
    if "algo" not in r or "env" not in r:
        raise CheckpointError(f"{args.run_dir}/config.toml has no [run] algo and env")
    render_env = None
    if args.record:  # every check that can fail, before any evaluation work
        from markovrl.record import prepare_recording

        render_env = prepare_recording(args.record, r["env"], r.get("env_kwargs", {}))
    info = get_algorithm(r["algo"])
    cls = info.load()
    env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
    best = None if args.final else read_best(run_dir)
    which = BEST if best is not None else CHECKPOINT
    agent = cls.load(Path(run_dir.path) / which, env=env)
    result = agent.evaluate(episodes=args.episodes, seed=args.seed)
    recording = None
    if render_env is not None:
        from markovrl.record import record_episode

        recording = record_episode(agent, render_env, args.record, seed=args.seed)
        render_env.close()
    if args.json:
        print_json(
            {
                "run_dir": str(run_dir.path),
                "algo": info.name,
                "env": r["env"],
                "checkpoint": which,
                "best": best,
                **result.as_dict(),
                **({"recording": vars(recording)} if recording is not None else {}),
            }
        )
    else:
        if best is not None:
            print(
                f"evaluating {which}/, the best periodic evaluation (mean return "
                f"{best['mean_return']:.2f} at step {best['step']}); --final for the last"
            )
        print(f"{info.name} on {r['env']}: " + format_eval(result))
    if recording is not None and not args.json:
        print(
            f"recorded {recording.frames} frames ({recording.length} steps, return "
            f"{recording.episode_return:.2f}) to {recording.path}"
        )
    return 0
