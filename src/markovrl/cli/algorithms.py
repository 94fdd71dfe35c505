"""``markovrl algorithms``: the text's section 3.4 table, generated from the registry."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from typing import Any

from markovrl.algorithms import all_algorithms
from markovrl.cli._common import print_json


def register(sub: Any) -> None:
    p = sub.add_parser("algorithms", help="the taxonomy table of the text (section 3.4)")
    p.add_argument("--json", action="store_true", help="print the table as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    algos = all_algorithms()
    if args.json:
        print_json(
            {"algorithms": [{k: v for k, v in asdict(a).items() if k != "entry"} for a in algos]}
        )
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="RL algorithms (text section 3.4; * = a row of the text's table)")
    for col in ("algorithm", "model", "value / policy", "on / off-policy", "run it with"):
        table.add_column(col)
    for a in algos:
        table.add_row(("* " if a.in_text else "  ") + a.title, a.model, a.kind, a.policy, a.command)
    Console(width=160).print(table)
    notes = [f"{a.title}: {a.note}" for a in algos if a.note]
    for n in notes:
        print(f"note: {n}")
    return 0
