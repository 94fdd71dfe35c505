"""``markovrl envs``: lists the registered environments with their spaces; draws a grid."""

from __future__ import annotations

import json

import pytest

from markovrl.cli import main


def test_envs_json_lists_both_ids_with_spaces(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["envs", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    by_id = {e["id"]: e for e in out["environments"]}
    maze = by_id["markovrl/GridMaze-v0"]
    assert maze["observation_space"] == "Discrete(25)"
    assert maze["action_space"] == "Discrete(4)"
    assert maze["max_episode_steps"] == 100 and maze["exact_model"] is True
    assert "markovrl/Grid-v0" in by_id
    assert "FrozenLake-v1" in out["toy_text_with_model"]


def test_envs_table_and_grid_drawing(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["envs"]) == 0
    text = capsys.readouterr().out
    assert "markovrl/GridMaze-v0" in text and "FrozenLake-v1" in text
    assert main(["envs", "--env", "markovrl/GridMaze-v0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split() == ["S", ".", ".", ".", "."]
    assert lines[5].split() == [".", ".", "B", ".", "G"]


def test_envs_bad_kwargs_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["envs", "--env", "markovrl/Grid-v0", "--env-kwargs", '{"moves": 6}'])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and "moves must be 4 or 8" in err


def test_the_listing_says_which_environments_have_an_exact_model(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # the grids export theirs; MinAtar Breakout has none, and the table no longer says all do
    assert main(["envs", "--json"]) == 0
    by_id = {e["id"]: e for e in json.loads(capsys.readouterr().out)["environments"]}
    assert by_id["markovrl/Grid-v0"]["exact_model"] is True
    assert by_id["markovrl/MinAtar-Breakout-v0"]["exact_model"] is False
    assert main(["envs"]) == 0
    assert "each exports its exact model" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("env_id", "says"),
    [
        ("CartPole-v1", "time limit: 500 steps; exact model: no (learn it with markovrl train)"),
        ("FrozenLake-v1", "exact model: yes: markovrl solve FrozenLake-v1 plans on it"),
        ("CliffWalking-v1", "time limit: none; exact model: yes"),
    ],
)
def test_any_environment_is_described_not_only_a_grid(
    env_id: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["envs", "--env", env_id]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{env_id}: ") and says in out
