"""Collect every ``benchmarks/results/*.md`` table into ``docs/benchmarks.md``.

Run after the benchmarks (``make bench`` does): each table keeps the title and notes its
own script wrote, so the page reads in the order of the ladder.
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks._common import RESULTS

ORDER = ["chain", "grid", "planning", "tabular", "dqn", "atari", "actor", "sweep"]
DOCS = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"

INTRO = """# Benchmarks

Every figure below was measured by a script in `benchmarks/`, markovrl and the peer side by
side in one run on the same machine (alternating, medians of at least three runs unless a
table says otherwise). The machine is a shared 2-core VM, so absolute seconds vary by tens of
percent between runs; the ratios are what to read. The JSON beside each table
(`benchmarks/results/<name>.json`) holds the raw figures, package versions, thread counts and
CPU model.
"""


def rank(p: Path) -> tuple[int, str]:
    for i, key in enumerate(ORDER):
        if p.stem.startswith(key):
            return i, p.stem
    return len(ORDER), p.stem


def script(p: Path) -> str:
    """The script that wrote a table: its JSON's ``benchmark`` field (a ``--name`` run of a
    benchmark keeps its script's name there), else the table's own name."""
    try:
        name = json.loads(p.with_suffix(".json").read_text()).get("benchmark")
    except (OSError, ValueError, AttributeError):
        name = None
    if isinstance(name, str) and (Path(__file__).parent / f"{name}.py").is_file():
        return name
    return p.stem


def main() -> None:
    parts = [INTRO]
    for p in sorted(RESULTS.glob("*.md"), key=rank):
        parts.append(
            f"\n## {p.stem}\n\n_Script: `benchmarks/{script(p)}.py`; data: "
            f"`benchmarks/results/{p.stem}.json`._\n"
        )
        parts.append(p.read_text().strip() + "\n")
    DOCS.parent.mkdir(parents=True, exist_ok=True)
    DOCS.write_text("\n".join(parts))
    print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()
