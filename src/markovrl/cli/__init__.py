"""The ``markovrl`` command: one entry point, one small module per subcommand.

Each subcommand lives in ``markovrl/cli/<name>.py`` and exposes
``register(subparsers) -> None``, which adds its parser and sets ``func`` to a
``run(args) -> int`` function. The CLI is thin: it parses, calls the library, prints.
Any :class:`markovrl.errors.MarkovRLError` (and the ``ValueError``/``TypeError`` the
library raises for bad input) becomes one line ``error: ...`` on stderr and exit status
2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from markovrl import __version__
from markovrl.errors import MarkovRLError

# The subcommands, in the order ``markovrl --help`` lists them.
SUBCOMMANDS: tuple[str, ...] = (
    "chain",
    "envs",
    "solve",
    "walkthrough",
    "train",
    "eval",
    "ablate",
    "algorithms",
    "presets",
    "plot",
    "sweep",
    "demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="markovrl",
        description="From the Markov property to Deep Q-Learning: chains, MDPs, dynamic "
        "programming, tabular RL, DQN, A2C and PPO.",
    )
    parser.add_argument("--version", action="version", version=f"markovrl {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"markovrl.cli.{name}").register(sub)
    return parser


class _Usage(MarkovRLError, ValueError):
    pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 failure, 2 bad input)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args_list
    try:
        parser = build_parser()
        args = parser.parse_args(args_list)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 0
        return int(args.func(args) or 0)
    except (MarkovRLError, ValueError, TypeError, FileNotFoundError, PermissionError) as exc:
        if debug:
            raise
        msg = str(exc) if str(exc) else type(exc).__name__
        if isinstance(exc, FileNotFoundError) and exc.filename:
            msg = f"no such file: {exc.filename}"
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
