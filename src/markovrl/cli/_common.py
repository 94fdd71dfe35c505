"""Flags and helpers shared by the subcommands (parser, environment, output, bounds, JSON)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from markovrl.config import INT_MAX, SEED_MAX, show_value
from markovrl.envs.make import make_env, parse_env_kwargs
from markovrl.errors import ConfigError
from markovrl.runs import jsonable

__all__ = [
    "Parser",
    "UsageError",
    "add_env_arguments",
    "add_output_arguments",
    "bounded_int",
    "check_out_dir",
    "env_from_args",
    "print_json",
    "seed_int",
]


class UsageError(ConfigError):
    """The command line itself is wrong (an unknown flag, a missing or ill-typed value)."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (with a hint), not a usage block and exit."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message} (see: {self.prog} --help)")


def bounded_int(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for an integer in ``[minimum, maximum]`` (``maximum`` at most,
    and by default, the largest int64: every count is one); argparse names the flag."""
    top = INT_MAX if maximum is None else min(maximum, INT_MAX)

    def convert(text: str) -> int:
        try:
            value = int(text.replace("_", "")) if len(text) <= 100 else None
        except ValueError:
            value = None
        if value is None:
            raise argparse.ArgumentTypeError(f"expected an integer; got {show_value(text)}")
        if value < minimum or value > top:
            bound = f"in [{minimum}, {top}]" if maximum is not None or value > top else None
            raise argparse.ArgumentTypeError(
                f"must be {bound or f'>= {minimum}'}; got {show_value(value)}"
            )
        return value

    convert.__name__ = "integer"
    return convert


#: The argparse ``type`` of every ``--seed``.
seed_int = bounded_int(0, SEED_MAX)


def check_out_dir(path: str | None, flag: str = "--out") -> Path | None:
    """Refuse, before any work runs, an output directory that is a file or lies under one."""
    if path is None:
        return None
    p = Path(path)
    for part in (p, *p.parents):
        if part.exists() or part.is_symlink():
            if not part.is_dir():
                what = "is" if part == p else f"lies under {part}, which is"
                raise ConfigError(f"{flag} {path} {what} a file, not a directory")
            break
    return p


def add_env_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    parser.add_argument(
        "--env",
        required=required,
        metavar="ID",
        help="a registered environment id (Gymnasium's, ALE/..., markovrl/...); "
        "a third-party package's ids after: markovrl --env-package PKG",
    )
    parser.add_argument(
        "--env-kwargs", default=None, metavar="JSON", help="keyword arguments for the env, as JSON"
    )


def add_output_arguments(parser: argparse.ArgumentParser, out: bool = True) -> None:
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    if out:
        parser.add_argument("--out", default=None, metavar="DIR", help="run directory to write")
        parser.add_argument("--force", action="store_true", help="replace the run already at --out")


def env_from_args(env_id: str, env_kwargs: str | None, **extra: Any) -> Any:
    kwargs = parse_env_kwargs(env_kwargs)
    kwargs.update(extra)
    return make_env(env_id, **kwargs)


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(jsonable(obj)) + "\n")
