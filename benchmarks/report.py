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


#: tables written by a command rather than by a script of their own name
COMMANDS = {
    "ablation_cartpole": "markovrl ablate dqn --env CartPole-v1 --seeds 3 --steps 30000",
    "ablation_minatar": "markovrl ablate dqn --env markovrl/MinAtar-Breakout-v0 --preset minatar "
    "--loop compiled --seeds 2 --steps 250000",
    "ppo_pendulum": "benchmarks/actor_critic_cartpole.py",
    "before_after": "benchmarks/before_after.py",  # --before TREE --after TREE
}
SCRIPTS = Path(__file__).resolve().parent


def script(p: Path) -> str:
    """What wrote a table: its JSON's ``benchmark`` field (a ``--name`` run keeps its script's
    name there), a script whose name begins the table's, or the command in :data:`COMMANDS`."""
    if p.stem in COMMANDS:
        return COMMANDS[p.stem]
    try:
        name = json.loads(p.with_suffix(".json").read_text()).get("benchmark")
    except (OSError, ValueError, AttributeError):
        name = None
    if isinstance(name, str) and (SCRIPTS / f"{name}.py").is_file():
        return f"benchmarks/{name}.py"
    for stem in sorted((q.stem for q in SCRIPTS.glob("[a-z]*.py")), key=len, reverse=True):
        if p.stem.startswith(stem) and stem != "report":
            return f"benchmarks/{stem}.py"
    return f"benchmarks/{p.stem}.py"


def render() -> str:
    """``docs/benchmarks.md`` as the results folder's tables make it."""
    parts = [INTRO]
    for p in sorted(RESULTS.glob("*.md"), key=rank):
        parts.append(
            f"\n## {p.stem}\n\n_Written by `{script(p)}`; data: "
            f"`benchmarks/results/{p.stem}.json`._\n"
        )
        parts.append(p.read_text().strip() + "\n")
    return "\n".join(parts)


def main() -> None:
    DOCS.parent.mkdir(parents=True, exist_ok=True)
    DOCS.write_text(render())
    print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()
