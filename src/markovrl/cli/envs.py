"""``markovrl envs``: the registered markovrl environments (the text's maze and its grids).

Lists each ``markovrl/...`` id with its observation and action spaces, its time limit and
whether it exports an exact model (all of markovrl's do), plus the Gymnasium toy-text
environments whose model markovrl can read (FrozenLake, CliffWalking, Taxi). With
``--show ID`` it draws that environment's grid as text.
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
        "reads. --env ID draws that environment's grid.",
    )
    add_env_arguments(p, required=False)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def _describe(env_id: str, spec: Any) -> dict[str, Any]:
    from markovrl.envs.make import make_env

    env = make_env(env_id)
    try:
        u = env.unwrapped
        return {
            "id": env_id,
            "observation_space": str(env.observation_space),
            "action_space": str(env.action_space),
            "max_episode_steps": spec.max_episode_steps or getattr(u, "max_steps", None),
            "exact_model": hasattr(u, "mdp"),
            "options": _OPTIONS.get(env_id, ""),
        }
    finally:
        env.close()


def run(args: argparse.Namespace) -> int:
    import gymnasium

    import markovrl  # noqa: F401  (registers the ids)

    if getattr(args, "env", None):
        env = env_from_args(args.env, args.env_kwargs)
        u = env.unwrapped
        if not hasattr(u, "layout"):
            from markovrl.errors import ConfigError

            raise ConfigError(f"{args.env} is not a markovrl grid; nothing to draw")
        text = u.render_policy()
        if args.json:
            print_json(
                {
                    "id": args.env,
                    "layout": u.layout.to_ascii(),
                    "observation_space": str(env.observation_space),
                    "action_space": str(env.action_space),
                }
            )
        else:
            print(f"{args.env}: {env.observation_space}, {env.action_space}")
            print(text, end="")
        return 0

    rows = [
        _describe(env_id, spec)
        for env_id, spec in sorted(gymnasium.registry.items())
        if env_id.startswith("markovrl/")
    ]
    toy = [t for t in TOY_TEXT if t in gymnasium.registry]
    if args.json:
        print_json({"environments": rows, "toy_text_with_model": toy})
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="markovrl environments (each exports its exact model)")
    for col in ("id", "observation space", "action space", "time limit", "options"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["id"],
            r["observation_space"],
            r["action_space"],
            str(r["max_episode_steps"]),
            r["options"],
        )
    Console(width=160).print(table)
    print(
        "Also with an exact model (Gymnasium toy-text): "
        + ", ".join(toy)
        + ". Use any id with --env; draw a grid with: markovrl envs --env markovrl/GridMaze-v0"
    )
    return 0
