"""``markovrl eval RUN_DIR``: evaluate a trained run's greedy policy (mean, std, success rate).

A run that evaluated periodically keeps its best policy in ``best/``: that one is
evaluated by default (and the output says so); ``--final`` picks the last checkpoint. A
``markovrl solve --out`` run is evaluated too: its greedy policy ``argmax_a Q*(s, a)``
(text 2.3) played in the environment, the yardstick a learned policy's evaluation is
read against.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from markovrl.agent import format_eval
from markovrl.algorithms import get_algorithm
from markovrl.batch_runs import is_batch, seed_dirs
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
        "evaluation is evaluated at its best checkpoint (best/) unless --final is given. "
        "A markovrl solve --out run is evaluated too: its optimal greedy policy, played.",
    )
    p.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a run directory written by markovrl train (or markovrl solve --out)",
    )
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
    if is_batch(args.run_dir):  # one policy per seed: name one, or compare them all
        first = seed_dirs(args.run_dir)[0]
        raise CheckpointError(
            f"{args.run_dir} is a batch of seeds, not one run: evaluate a seed's run "
            f"(markovrl eval {first}), or compare them all (markovrl report {args.run_dir})"
        )
    run_dir = Run.open(args.run_dir)
    conf = run_dir.read_config()
    if conf.get("command") == "solve":
        return _run_solved(args, run_dir, conf)
    r = conf.get("run", {})
    if "algo" not in r or "env" not in r:
        raise CheckpointError(f"{args.run_dir}/config.toml has no [run] algo and env")
    render_env = _recorder(args, r["env"], r.get("env_kwargs", {}))
    info = get_algorithm(r["algo"])
    cls = info.load()
    best = None if args.final else read_best(run_dir)
    which = BEST if best is not None else CHECKPOINT
    # on the env of the run's config.toml, which the load checks against the checkpoint's
    agent = cls.load(Path(run_dir.path) / which)
    result = agent.evaluate(episodes=args.episodes, seed=args.seed)
    recording = _record(args, render_env, agent)
    if best is not None and not args.json:
        print(
            f"evaluating {which}/, the best periodic evaluation (mean return "
            f"{best['mean_return']:.2f} at step {best['step']}); --final for the last"
        )
    _report(args, run_dir, (info.name, info.name), r["env"], which, best, result, recording)
    return 0


def _recorder(args: argparse.Namespace, env_id: str, env_kwargs: Any) -> Any:
    """The env ``--record`` plays in (``None`` without it), made before any evaluation work,
    so that every check that can fail runs first."""
    if not args.record:
        return None
    from markovrl.record import prepare_recording

    return prepare_recording(args.record, env_id, env_kwargs)


def _record(args: argparse.Namespace, render_env: Any, agent: Any) -> Any:
    """One greedy episode of ``agent`` (seed ``--seed``) into ``--record``'s file."""
    if render_env is None:
        return None
    from markovrl.record import record_episode

    recording = record_episode(agent, render_env, args.record, seed=args.seed)
    render_env.close()
    return recording


def _report(
    args: argparse.Namespace,
    run_dir: Run,
    names: tuple[str, str],
    env_id: str,
    which: str,
    best: Any,
    result: Any,
    recording: Any,
) -> None:
    """Print one evaluation: a JSON object with ``--json``, else its line (``names``: the
    algorithm's and the policy's) and the recording's."""
    algo, policy = names
    if args.json:
        print_json(
            {
                "run_dir": str(run_dir.path),
                "algo": algo,
                "env": env_id,
                "checkpoint": which,
                "best": best,
                **result.as_dict(),
                **({"recording": vars(recording)} if recording is not None else {}),
            }
        )
        return
    print(f"{policy} on {env_id}: " + format_eval(result))
    if recording is not None:
        print(
            f"recorded {recording.frames} frames ({recording.length} steps, return "
            f"{recording.episode_return:.2f}) to {recording.path}"
        )


class _TablePolicy:
    """A deterministic policy of a tabular model, ``actions[s]``, as an agent acts."""

    def __init__(self, actions: Any) -> None:
        self.actions = actions

    def act(self, obs: Any, explore: bool = False) -> int:
        return int(self.actions[int(obs)])


def _solved_actions(run_dir: Run, conf: dict[str, Any], env: Any) -> Any:
    """The greedy policy a solve run saved, checked against ``env``'s spaces."""
    import numpy as np
    from gymnasium import spaces

    from markovrl.checkpoint import load_checkpoint

    where = f"{run_dir.path}/{CHECKPOINT}"
    if conf.get("method") == "evaluate-uniform":
        raise ConfigError(
            f"{run_dir.path} evaluated the uniform random policy; it holds no greedy policy "
            "to play (solve with --method value-iteration or policy-iteration)"
        )
    arrays, _state = load_checkpoint(Path(run_dir.path) / CHECKPOINT)
    actions = arrays.get("actions")
    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, spaces.Discrete) or not isinstance(act, spaces.Discrete):
        raise CheckpointError(
            f"{where}: {conf.get('env_id')} has no discrete states and actions for the "
            "saved table of actions"
        )
    n, m = int(obs.n), int(act.n)
    if actions is None or actions.shape != (n,) or actions.dtype.kind not in "iu":
        shown = "none" if actions is None else f"{actions.dtype} {actions.shape}"
        raise CheckpointError(
            f"{where}: 'actions' must be {n} integers (one per state); got {shown}"
        )
    if actions.size and not (0 <= int(actions.min()) and int(actions.max()) < m):
        raise CheckpointError(f"{where}: 'actions' holds an action outside 0..{m - 1}")
    return np.asarray(actions, dtype=np.int64)


def _run_solved(args: argparse.Namespace, run_dir: Run, conf: dict[str, Any]) -> int:
    """Play a ``markovrl solve --out`` run's greedy policy (``--final`` changes nothing:
    planning keeps one policy)."""
    from markovrl.agent import evaluate_policy_in_env
    from markovrl.envs.make import parse_env_kwargs

    env_id, kwargs = conf.get("env_id"), conf.get("env_kwargs") or None
    if not isinstance(env_id, str) or not (kwargs is None or isinstance(kwargs, str)):
        raise CheckpointError(f"{run_dir.path}/config.toml: env_id must be a string")
    env_kwargs = parse_env_kwargs(kwargs)
    render_env = _recorder(args, env_id, env_kwargs)
    env = make_env(env_id, **env_kwargs)
    policy = _TablePolicy(_solved_actions(run_dir, conf, env))
    result = evaluate_policy_in_env(env, policy.act, episodes=args.episodes, seed=args.seed)
    env.close()
    recording = _record(args, render_env, policy)
    method = str(conf.get("method"))
    name = f"the greedy policy of {method} (gamma {conf.get('gamma')})"
    _report(args, run_dir, (method, name), env_id, CHECKPOINT, None, result, recording)
    return 0
