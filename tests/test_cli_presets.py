"""``markovrl presets``: every shipped preset listed with its env and algorithms; ``show`` prints it."""

from __future__ import annotations

import json
import tomllib
from importlib import resources

import pytest

from markovrl.cli import main

ROOT = resources.files("markovrl") / "presets"
FILES = sorted((p for p in ROOT.iterdir() if p.name.endswith(".toml")), key=lambda p: p.name[:-5])


def test_list_names_every_preset_with_its_env_and_algorithms(capsys) -> None:
    assert main(["presets", "--json"]) == 0
    listed = {p["name"]: p for p in json.loads(capsys.readouterr().out)["presets"]}
    assert sorted(listed) == [f.name[:-5] for f in FILES]
    for f in FILES:
        data = tomllib.loads(f.read_text(encoding="utf-8"))
        entry = listed[f.name[:-5]]
        assert entry["env"] == data["env"]["id"]
        assert entry["algorithms"] == [k for k in data if k not in ("env", "run")]


def test_plain_list_is_one_line_per_preset(capsys) -> None:
    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    row = next(ln for ln in lines if ln.startswith("cartpole "))
    assert row.split()[1:] == ["CartPole-v1", "ppo,", "a2c,", "dqn"]
    assert any("gridmaze-coords" in ln and "obs=coords" in ln for ln in lines)


def test_show_prints_the_toml_as_shipped(capsys) -> None:
    assert main(["presets", "show", "cartpole"]) == 0
    assert capsys.readouterr().out == (ROOT / "cartpole.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["presets", "show", "cartpol"], "unknown preset 'cartpol'; did you mean cartpole"),
        (["presets", "show"], "name a preset"),
        (["presets", "cartpole"], "unknown presets command 'cartpole'"),
    ],
)
def test_bad_input_is_one_line(argv: list[str], needle: str, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err


def test_train_help_lists_the_algorithms_presets(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["train", "ppo", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "for ppo: cartpole, gridmaze, pendulum" in out
