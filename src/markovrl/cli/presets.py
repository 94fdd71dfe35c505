"""``markovrl presets [show NAME]``: the presets shipped in ``markovrl/presets/``.

Without arguments it lists each preset with the environment and the algorithms it has
settings for (``markovrl train ALGO --preset NAME`` uses them); ``show NAME`` prints the
preset's TOML as shipped, comments included. The catalogue is :func:`markovrl.api.presets`.
"""

from __future__ import annotations

import argparse
from typing import Any

from markovrl.cli._common import print_json


def register(sub: Any) -> None:
    p = sub.add_parser(
        "presets",
        help="list the shipped presets, or show one",
        description="List the presets shipped with markovrl (the environment and algorithms "
        "each is for), or print one with `markovrl presets show NAME`. Use one with "
        "`markovrl train ALGO --preset NAME`.",
    )
    p.add_argument(
        "action", nargs="?", metavar="show", default=None, help="show NAME prints one preset"
    )
    p.add_argument("name", nargs="?", metavar="NAME", help="the preset to show (with show)")
    p.add_argument("--json", action="store_true", help="print the list as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from markovrl.api import presets
    from markovrl.errors import ConfigError

    if args.action not in (None, "list", "show"):
        raise ConfigError(
            f"unknown presets command {args.action!r}: `markovrl presets` lists them, "
            f"`markovrl presets show NAME` prints one"
        )
    if args.action == "show":
        if not args.name:
            raise ConfigError("name a preset: markovrl presets show NAME")
        print(presets(args.name).text(), end="")
        return 0
    if args.name:
        raise ConfigError(
            f"unexpected {args.name!r}: did you mean `markovrl presets show {args.name}`?"
        )
    infos = presets()
    if args.json:
        print_json(
            {
                "presets": [
                    {
                        "name": p.name,
                        "env": p.env,
                        "env_kwargs": p.env_kwargs,
                        "algorithms": list(p.algorithms),
                    }
                    for p in infos
                ]
            }
        )
        return 0
    width = max(len(p.name) for p in infos)
    env_width = max(len(_env_text(p)) for p in infos)
    for p in infos:
        print(f"{p.name:<{width}}  {_env_text(p):<{env_width}}  {', '.join(p.algorithms)}")
    print("\nmarkovrl presets show NAME prints one; markovrl train ALGO --preset NAME uses it.")
    return 0


def _env_text(p: Any) -> str:
    if p.env is None:
        return "(no env)"
    kw = ", ".join(f"{k}={v}" for k, v in p.env_kwargs.items())
    return f"{p.env} ({kw})" if kw else p.env
