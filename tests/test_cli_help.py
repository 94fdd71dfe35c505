"""Every subcommand's ``--help`` is written for a terminal: no reST, every option explained.

Walks the real parsers (``markovrl COMMAND`` and ``markovrl train ALGO`` for every
algorithm): no double backticks or ``:role:`` markup in any description or help line,
every option has a help line, and every option whose default is a value shows it.
"""

from __future__ import annotations

import argparse
import re

import pytest

from markovrl.algorithms import get_algorithm, trainable
from markovrl.cli import SUBCOMMANDS, build_parser

REST = re.compile(r"``|:(class|func|mod|meth|attr|data|ref|doc):`")


def subcommand_parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = [("markovrl", parser)]
    out += [(f"markovrl {name}", sub.choices[name]) for name in SUBCOMMANDS]
    return out


def train_parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    from markovrl.cli.train import algorithm_parser

    out = []
    for name in trainable():
        info = get_algorithm(name)
        try:
            cls = info.load()
        except Exception:  # an extra that is not installed: that algorithm's flags are unknown
            continue
        out.append((f"markovrl train {name}", algorithm_parser(info, cls)))
    return out


PARSERS = subcommand_parsers() + train_parsers()


def problems(name: str, parser: argparse.ArgumentParser) -> list[str]:
    found = []
    text = parser.format_help()
    if REST.search(text):
        found.append(f"{name}: reST markup in --help: {REST.search(text).group(0)!r}")
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            continue
        if isinstance(action, argparse._SubParsersAction):
            continue
        label = "/".join(action.option_strings) or action.dest
        if not action.help or action.help == argparse.SUPPRESS:
            found.append(f"{name}: {label} has no help line")
            continue
        default = action.default
        if action.option_strings and default not in (None, False, [], argparse.SUPPRESS):
            shown = "default" in action.help.lower() or "%(default)" in action.help
            if not shown:
                found.append(f"{name}: {label} does not show its default {default!r}")
    return found


@pytest.mark.parametrize(("name", "parser"), PARSERS, ids=[n for n, _ in PARSERS])
def test_help_is_plain_text_and_complete(name: str, parser: argparse.ArgumentParser) -> None:
    assert problems(name, parser) == []


def test_solve_help_names_the_taxi_that_envs_lists() -> None:
    from markovrl.cli.envs import TOY_TEXT

    solve = dict(PARSERS)["markovrl solve"].format_help()
    taxi = [e for e in TOY_TEXT if e.startswith("Taxi")]
    assert taxi and all(t in " ".join(solve.split()) for t in taxi)
    assert "Taxi-v3" not in solve
