"""The registry reproduces the six rows of the text's section 3.4 table."""

from __future__ import annotations

import re
from pathlib import Path

from markovrl.algorithms import all_algorithms, get_algorithm, text_table

SEED = Path(__file__).resolve().parents[1] / ".." / "shared" / "seed" / "000_b94229f51f003334.txt"

# The table as the text prints it (used when the seed file is not beside the repository).
EMBEDDED = """\
| Algorithm | Model-Based / Model-Free | Value-Based / Policy-Based / Actor–Critic | On-Policy / Off-Policy |
|---|---|---|---|
| Dynamic Programming method | Model-Based | Value-Based | On-Policy |
| Monte Carlo method | Model-Free | Value-Based | On-Policy |
| SARSA | Model-Free | Value-Based | On-Policy |
| Q-Learning | Model-Free | Value-Based | Off-Policy |
| A2C (Advantage Actor–Critic) | Model-Free | Actor–Critic | On-Policy |
| PPO (Proximal Policy Optimization) | Model-Free | Actor–Critic | On-Policy |
"""


def norm(text: str) -> str:
    """Dashes of every kind become '-'; spaces are squeezed."""
    return re.sub(r"\s+", " ", re.sub(r"[\u2010-\u2015\u2212]", "-", text)).strip()


def text_rows() -> list[tuple[str, ...]]:
    source = SEED.read_text(encoding="utf-8") if SEED.exists() else EMBEDDED
    start = source.index("| Algorithm |")
    rows = []
    for line in source[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        rows.append(tuple(norm(c) for c in line.strip().strip("|").split("|")))
    return rows


def test_the_six_rows_of_the_text_match_the_registry() -> None:
    rows = text_rows()
    assert len(rows) == 6
    ours = [tuple(norm(c) for c in row) for row in text_table()]
    assert ours == rows


def test_embedded_copy_is_the_text_when_the_text_is_present() -> None:
    if SEED.exists():
        assert norm(EMBEDDED) in norm(SEED.read_text(encoding="utf-8"))


def test_actor_critic_rows_load_their_agents() -> None:
    for name, cls_name in (("a2c", "A2C"), ("ppo", "PPO")):
        info = get_algorithm(name)
        assert (info.model, info.kind, info.policy) == ("model-free", "actor-critic", "on-policy")
        assert info.load().__name__ == cls_name
    assert {a.name for a in all_algorithms() if a.in_text} >= {"a2c", "ppo"}
