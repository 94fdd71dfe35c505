"""Flags and helpers shared by the subcommands (environment, output, JSON)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from markovrl.envs.make import make_env, parse_env_kwargs
from markovrl.runs import _jsonable

__all__ = ["add_env_arguments", "add_output_arguments", "env_from_args", "print_json"]


def add_env_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    parser.add_argument("--env", required=required, metavar="ID", help="Gymnasium environment id")
    parser.add_argument(
        "--env-kwargs", default=None, metavar="JSON", help="keyword arguments for the env, as JSON"
    )


def add_output_arguments(parser: argparse.ArgumentParser, out: bool = True) -> None:
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    if out:
        parser.add_argument("--out", default=None, metavar="DIR", help="run directory to write")


def env_from_args(env_id: str, env_kwargs: str | None, **extra: Any) -> Any:
    kwargs = parse_env_kwargs(env_kwargs)
    kwargs.update(extra)
    return make_env(env_id, **kwargs)


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(_jsonable(obj)) + "\n")
