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
from markovrl.cli._common import print_json
from markovrl.engine import BEST, CHECKPOINT, read_best
from markovrl.envs.make import make_env
from markovrl.errors import CheckpointError, ConfigError
from markovrl.runs import Run


def register(sub: Any) -> None:
    p = sub.add_parser("eval", help="evaluate a trained run", description=__doc__)
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=10_000)
    p.add_argument("--record", default=None, metavar="FILE.gif", help="write one episode as a GIF")
    p.add_argument("--final", action="store_true", help="evaluate the last checkpoint, not best/")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1; got {args.episodes}")
    run_dir = Run.open(args.run_dir)
    conf = run_dir.read_config()
    r = conf.get("run", {})
    if "algo" not in r or "env" not in r:
        raise CheckpointError(f"{args.run_dir}/config.toml has no [run] algo and env")
    info = get_algorithm(r["algo"])
    cls = info.load()
    env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
    best = None if args.final else read_best(run_dir)
    which = BEST if best is not None else CHECKPOINT
    agent = cls.load(Path(run_dir.path) / which, env=env)
    result = agent.evaluate(episodes=args.episodes, seed=args.seed)
    if args.record:
        record = getattr(agent, "record", None)
        if record is None:
            raise ConfigError(f"{info.name} agents cannot record episodes yet")
        record(args.record, seed=args.seed)
    if args.json:
        print_json(
            {
                "run_dir": str(run_dir.path),
                "algo": info.name,
                "env": r["env"],
                "checkpoint": which,
                "best": best,
                **result.as_dict(),
            }
        )
    else:
        if best is not None:
            print(
                f"evaluating {which}/, the best periodic evaluation (mean return "
                f"{best['mean_return']:.2f} at step {best['step']}); --final for the last"
            )
        print(f"{info.name} on {r['env']}: " + format_eval(result))
    return 0
