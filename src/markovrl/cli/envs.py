"""``markovrl envs``: the registered markovrl environments (the text's maze and its grids).

Lists each ``markovrl/...`` id with its observation and action spaces, its time limit and
whether it exports an exact model (the grids do; MinAtar Breakout does not), plus the
Gymnasium toy-text environments whose model markovrl can read (FrozenLake, CliffWalking,
Taxi). With ``--env ID`` it describes that environment (any id markovrl can make: its
spaces, time limit and whether ``markovrl solve`` can plan on it), and draws a markovrl
grid as text.
"""

from __future__ import annotations

import argparse
from typing import Any

from markovrl.cli._common import add_env_arguments, env_from_args, print_json

#: Gymnasium environments that carry a toy-text model ``env.unwrapped.P`` markovrl can plan on.
TOY_TEXT = ("FrozenLake-v1", "FrozenLake8x8-v1", "CliffWalking-v1", "Taxi-v4")

_OPTIONS = {
    "markovrl/GridMaze-v0": "the text's 5x5 robot maze (section 4.3); slippery=, obs=",
    "markovrl/Grid-v0": "size=, moves=4|8, layout=, slippery=, obs=index|onehot|coords|image, "
    "bomb_density=, wall_density=, layout_seed=",
}


def register(sub: Any) -> None:
    p = sub.add_parser(
        "envs",
        help="list markovrl's environments and their spaces",
        description="List the registered markovrl environments (with their observation and "
        "action spaces) and the Gymnasium toy-text environments whose exact model markovrl "
        "reads. --env ID describes that environment (its spaces, time limit and whether it "
        "has an exact model) and draws a markovrl grid.",
    )
    add_env_arguments(p, required=False)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def _has_model(env: Any) -> bool:
    """Whether ``markovrl solve`` can plan on ``env``: markovrl's own model, or toy-text's ``P``."""
    u = env.unwrapped
    return hasattr(u, "mdp") or isinstance(getattr(u, "P", None), dict)


def _facts(env_id: str, env: Any) -> dict[str, Any]:
    spec = getattr(env, "spec", None)
    limit = getattr(spec, "max_episode_steps", None) or getattr(env.unwrapped, "max_steps", None)
    return {
        "id": env_id,
        "observation_space": str(env.observation_space),
        "action_space": str(env.action_space),
        "max_episode_steps": limit,
        "exact_model": _has_model(env),
    }


def _describe(env_id: str) -> dict[str, Any]:
    from markovrl.envs.make import make_env

    env = make_env(env_id)
    try:
        return {**_facts(env_id, env), "options": _OPTIONS.get(env_id, "")}
    finally:
        env.close()


def run(args: argparse.Namespace) -> int:
    import gymnasium

    import markovrl  # noqa: F401  (registers the ids)

    if getattr(args, "env", None):
        env = env_from_args(args.env, args.env_kwargs)
        u = env.unwrapped
        facts = _facts(args.env, env)
        grid = hasattr(u, "layout")
        if args.json:
            print_json({**facts, **({"layout": u.layout.to_ascii()} if grid else {})})
            return 0
        print(f"{args.env}: {env.observation_space}, {env.action_space}")
        if grid:
            print(u.render_policy(), end="")
            return 0
        model = (
            f"yes: markovrl solve {args.env} plans on it"
            if facts["exact_model"]
            else "no (learn it with markovrl train)"
        )
        limit = facts["max_episode_steps"]
        print(f"time limit: {f'{limit} steps' if limit else 'none'}; exact model: {model}")
        return 0

    rows = [
        _describe(env_id) for env_id in sorted(gymnasium.registry) if env_id.startswith("markovrl/")
    ]
    toy = [t for t in TOY_TEXT if t in gymnasium.registry]
    if args.json:
        print_json({"environments": rows, "toy_text_with_model": toy})
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="markovrl environments")
    for col in ("id", "observation space", "action space", "time limit", "exact model", "options"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["id"],
            r["observation_space"],
            r["action_space"],
            str(r["max_episode_steps"]),
            "yes" if r["exact_model"] else "no",
            r["options"],
        )
    Console(width=160).print(table)
    print(
        "Also with an exact model (Gymnasium toy-text): "
        + ", ".join(toy)
        + ". Describe any id with --env (a grid is drawn): markovrl envs --env markovrl/GridMaze-v0"
    )
    return 0
