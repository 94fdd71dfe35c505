"""The ``markovrl`` command: one entry point, one small module per subcommand.

Each subcommand lives in ``markovrl/cli/<name>.py`` and exposes
``register(subparsers) -> None``, which adds its parser and sets ``func`` to a
``run(args) -> int`` function. The CLI is thin: it parses, calls the library, prints.
:func:`main` is the one place failures become exit statuses: every expected failure (a
:class:`markovrl.errors.MarkovRLError`, the ``ValueError``/``TypeError`` the library raises
for bad input, JSON and TOML decoding, an ``OSError`` on a path, numbers too large, input
nested too deeply, memory exhausted, a command-line mistake) becomes one line
``error: ...`` on stderr and exit status 2; anything else is a bug in markovrl, reported
in one line with exit status 1 and a hint to rerun with ``--debug`` (accepted anywhere on
the line), which shows the traceback instead. ``--env-package PKG`` (also anywhere)
imports a third-party package so that the environments it registers can be named.
"""

from __future__ import annotations

import importlib
import re
import sys
import warnings
from collections.abc import Sequence
from typing import Any

from markovrl import __version__
from markovrl.cli._common import Parser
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
    "report",
    "sweep",
    "demo",
)


def build_parser() -> Parser:
    parser = Parser(
        prog="markovrl",
        description="From the Markov property to Deep Q-Learning: chains, MDPs, dynamic "
        "programming, tabular RL, DQN, A2C and PPO.",
    )
    parser.add_argument("--version", action="version", version=f"markovrl {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback on errors (anywhere)"
    )
    parser.add_argument(
        "--env-package",
        action="append",
        default=[],
        metavar="PKG",
        help="import this installed package first, so that the environments it registers "
        "can be named (anywhere; files never choose what is imported)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"markovrl.cli.{name}").register(sub)
    return parser


def global_options(argv: Sequence[str]) -> tuple[list[str], bool, list[str]]:
    """Take ``--debug`` and ``--env-package PKG`` out of ``argv`` wherever they stand."""
    rest: list[str] = []
    debug = False
    packages: list[str] = []
    items = iter(argv)
    for arg in items:
        if arg == "--":
            rest.append(arg)
            rest.extend(items)
            break
        if arg == "--debug":
            debug = True
        elif arg == "--env-package":
            packages.append(next(items, ""))
        elif arg.startswith("--env-package="):
            packages.append(arg.split("=", 1)[1])
        else:
            rest.append(arg)
    return rest, debug, packages


def describe(exc: BaseException) -> str | None:
    """The one-line message of an expected failure, or None for a bug in markovrl."""
    if isinstance(exc, OSError):
        if isinstance(exc, FileNotFoundError) and exc.filename:
            return f"no such file: {exc.filename}"
        if exc.filename:
            return f"{exc.strerror or type(exc).__name__}: {exc.filename}"
        return str(exc) or type(exc).__name__
    if isinstance(exc, RecursionError):
        return f"input nested too deeply ({exc})"
    if isinstance(exc, MemoryError):
        return "out of memory; the input asks for more than this machine has"
    if isinstance(exc, OverflowError):
        return f"number too large: {exc}"
    if isinstance(exc, MarkovRLError | ValueError | TypeError):
        return str(exc) or type(exc).__name__
    return None


_COLOUR = re.compile(r"\x1b\[[0-9;]*m")


def _warning_line(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    """A warning as one ``warning:`` line on stderr (not Python's file, line and source);
    terminal colour codes (Gymnasium colours its own) and a leading ``WARN:`` go."""
    text = " ".join(_COLOUR.sub("", str(message)).split())
    text = text[len("WARN:") :].lstrip() if text.startswith("WARN:") else text
    print(f"warning: {text}", file=file or sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 failure or bug, 2 bad input).

    Warnings print as one ``warning:`` line each (with ``--debug``, as Python prints them)."""
    args_list, debug, packages = global_options(sys.argv[1:] if argv is None else argv)
    with warnings.catch_warnings():
        if not debug:
            warnings.showwarning = _warning_line
        return _run(args_list, debug, packages)


def _run(args_list: list[str], debug: bool, packages: list[str]) -> int:
    try:
        from markovrl.envs.make import use_env_packages

        use_env_packages(packages)
        parser = build_parser()
        args, extras = parser.parse_known_args(args_list)
        if extras:  # they follow a subcommand's flags: that subcommand answers for them
            parser.subcommand(getattr(args, "command", None)).refuse_extras(extras)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 0
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so that a closed pipe is met inside the handlers below
        return status
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (`markovrl chain big.csv | head`): end quietly
        _quiet_stdout()
        return 141  # as the shell reports a command ended by SIGPIPE
    except Exception as exc:
        if debug:
            raise
        msg = describe(exc)
        if msg is not None:
            print(f"error: {' '.join(msg.split())}", file=sys.stderr)
            return 2
        print(
            f"error: internal error ({type(exc).__name__}: {' '.join(str(exc).split())}); "
            "this is a bug in markovrl: rerun with --debug for the traceback",
            file=sys.stderr,
        )
        return 1


def entry() -> None:
    """The ``markovrl`` program: :func:`main`, then exit with its status.

    A Ctrl-C pressed again after the command has ended (while the interpreter shuts down:
    JAX's clean-up, the last flush) is ignored, so it prints no traceback and the status
    stays the command's."""
    import signal

    status = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(status)


def _quiet_stdout() -> None:
    """Point stdout at the null device, so that the interpreter's last flush of what the
    closed pipe could not take raises nothing more."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is no file (captured): nothing left to flush
        pass


if __name__ == "__main__":  # pragma: no cover
    entry()
