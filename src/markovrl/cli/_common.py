"""Flags and helpers shared by the subcommands (parser, environment, output, bounds, JSON)."""

from __future__ import annotations

import argparse
import difflib
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, cast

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
    "check_figure_file",
    "check_out_dir",
    "env_from_args",
    "print_json",
    "seed_int",
]


class UsageError(ConfigError):
    """The command line itself is wrong (an unknown flag, a missing or ill-typed value)."""


# What users of other RL tools type, and markovrl's flag for it (offered when it exists).
_FLAG_SYNONYMS: dict[str, tuple[str, ...]] = {
    "--lr": ("--learning-rate",),
    "--total-timesteps": ("--steps",),
    "--n-timesteps": ("--steps",),
    "--timesteps": ("--steps",),
    "--env-id": ("--env",),
    "--n-episodes": ("--episodes",),
    "--discount": ("--gamma",),
}


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (with a hint), not a usage block and exit.

    A flag is never abbreviated: argparse would otherwise read ``--lr 1e-3`` as
    ``--lr-schedule 1e-3``. An unknown flag is answered with the flags it is close to."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        raise UsageError(
            f"{self.prog}: {message}{self._close_flags(message)} (see: {self.prog} --help)"
        )

    def subcommand(self, name: str | None) -> Parser:
        """The parser of this parser's subcommand ``name`` (this one, where it has none)."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction) and name in action.choices:
                return cast(Parser, action.choices[name])
        return self

    def refuse_extras(self, extras: list[str]) -> NoReturn:
        """What :meth:`parse_args` says of arguments no flag of this parser takes."""
        self.error(f"unrecognized arguments: {' '.join(extras)}")

    def _close_flags(self, message: str) -> str:
        if not message.startswith("unrecognized arguments:"):
            return ""
        known = [o for o in self._option_string_actions if o.startswith("--")]
        close: list[str] = []
        for word in message.split(":", 1)[1].split():
            flag = word.split("=", 1)[0]
            if not flag.startswith("--"):
                continue
            starts = [o for o in _FLAG_SYNONYMS.get(flag, ()) if o in known]
            starts += sorted(o for o in known if o.startswith(flag) or flag.startswith(o))
            for o in starts + difflib.get_close_matches(flag, known, n=3, cutoff=0.7):
                if o not in close:
                    close.append(o)
        return f"; did you mean {', '.join(close[:4])}?" if close else ""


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


def check_figure_file(flag: str, value: str | None) -> None:
    """Refuse, before any work, a figure file that cannot be written as asked: a directory,
    a suffix other than ``.png``, ``.svg`` or ``.pdf``, or a place inside a checkpoint
    folder (whose next save would refuse it)."""
    if value is None:
        return
    from markovrl.checkpoint import check_outside_checkpoints
    from markovrl.plots import figure_format

    target = Path(value)
    if target.is_dir():
        raise ConfigError(f"{flag} {value} is a directory; name a .png, .svg or .pdf file")
    above = next((d for d in target.parents if d.exists() or d.is_symlink()), None)
    if above is not None and not above.is_dir():
        raise ConfigError(f"{flag} {value} lies under {above}, which is a file")
    try:
        figure_format(target)
    except ValueError as exc:
        raise ConfigError(f"{flag} {value}: {exc}") from None
    check_outside_checkpoints(target.parent, f"{flag} {value}")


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
