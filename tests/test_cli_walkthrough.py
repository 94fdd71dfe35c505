"""``markovrl walkthrough`` reproduces the text's Q-table example (section 4.3)."""

from __future__ import annotations

import json

from markovrl.cli import main


def test_walkthrough_json_gives_the_texts_three_numbers(capsys):
    assert main(["walkthrough", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    steps = data["steps"]
    assert [(s["episode"], s["state"], s["action"], s["reward"]) for s in steps] == [
        (1, 0, 3, 1.0),
        (1, 1, 1, -100.0),
        (2, 0, 3, 1.0),
    ]
    assert [s["q_after"] for s in steps] == [0.5, -50.0, 0.75] == data["text_numbers"]
    assert [s["td_target"] for s in steps] == [1.0, -100.0, 1.0]
    assert [s["bellman_error"] for s in steps] == [1.0, -100.0, 0.5]
    assert steps[1]["terminated"] and steps[1]["next_state"] == 6  # the bomb ends episode 1
    assert steps[2]["chosen"] == "greedy"  # episode 2's right is argmax [0, 0, 0, 0.5]
    assert data["q_table_rows"] == {"0": [0.0, 0.0, 0.0, 0.75], "1": [0.0, -50.0, 0.0, 0.0]}


def test_walkthrough_prints_the_tables(capsys):
    assert main(["walkthrough"]) == 0
    out = capsys.readouterr().out
    assert "Q(0, 3) <- 0 + 0.5 x 1 = 0.5" in out
    assert "Q(1, 1) <- 0 + 0.5 x -100 = -50" in out
    assert "Q(0, 3) <- 0.5 + 0.5 x 0.5 = 0.75" in out
    assert "the text's numbers: 0.5, -50, 0.75" in out
    assert "| 0 | 0 | 0 | 0 | 0.75 |" in out


def test_other_settings_are_not_called_the_texts_numbers(capsys):
    # alpha 1 gives 1, -100, 1: the same three updates, not the numbers the text prints
    assert main(["walkthrough", "--alpha", "1"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("the text's three updates at alpha 1, gamma 0.9: 1, -100, 1 (")
    assert "the text's numbers, at alpha 0.5 and gamma 0.9, are 0.5, -50, 0.75" in last
