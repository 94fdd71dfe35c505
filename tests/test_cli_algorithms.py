"""``markovrl algorithms``: the table, and ``--json`` as one parseable object."""

from __future__ import annotations

import json

import pytest

from markovrl.cli import main


def test_json_lists_every_algorithm_with_its_taxonomy(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["algorithms", "--json"]) == 0
    out = capsys.readouterr().out
    data = json.loads(out)
    rows = {a["name"]: a for a in data["algorithms"]}
    assert rows["ppo"]["kind"] == "actor-critic" and rows["ppo"]["policy"] == "on-policy"
    assert rows["q-learning"]["policy"] == "off-policy"
    assert rows["dynamic-programming"]["model"] == "model-based"
    assert sum(a["in_text"] for a in data["algorithms"]) == 6
    assert rows["a2c"]["command"].startswith("markovrl train a2c")


def test_table_prints_the_text_rows_and_notes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["algorithms"]) == 0
    out = capsys.readouterr().out
    for title in ("Dynamic Programming method", "Monte Carlo method", "SARSA", "Q-Learning"):
        assert title in out
    assert "PPO (Proximal Policy Optimization)" in out and "actor-critic" in out
    assert "note: Dynamic Programming method" in out
