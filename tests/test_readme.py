"""The README runs as written: its Python section as a doctest in a scratch directory, and
its commands print what it says they do."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
FULL_BUDGET = "dqn.learn(50_000)"


def python_block() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Python\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the README's Python section has one python block"
    return blocks[0]


def run_doctest(source: str, where: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(where)
    test = doctest.DocTestParser().get_doctest(source, {}, "README.md", str(README), 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    runner.run(test)
    assert runner.summarize(verbose=False).failed == 0, "README.md's Python example failed"


def test_the_python_block_is_a_doctest() -> None:
    examples = doctest.DocTestParser().get_examples(python_block())
    assert len(examples) >= 10
    assert FULL_BUDGET in python_block()


def test_readme_python_example_with_a_short_dqn_budget(tmp_path, monkeypatch) -> None:
    # Everything as written except DQN's budget: 1,500 steps (past its 1,000 learning
    # starts, so it trains) instead of 50,000; what follows does not depend on the budget.
    source = python_block().replace(FULL_BUDGET, "dqn.learn(1_500)")
    run_doctest(source, tmp_path, monkeypatch)
    assert (tmp_path / "runs" / "maze-q" / "state.json").is_file()


@pytest.mark.slow
def test_readme_python_example_as_written(tmp_path, monkeypatch) -> None:
    run_doctest(python_block(), tmp_path, monkeypatch)


@pytest.mark.slow
def test_readme_dqn_command_delivers_what_it_says(tmp_path, monkeypatch, capsys) -> None:
    # the paragraph under the ladder: its two commands, run as written, print its number
    import shlex

    from markovrl.cli import main

    text = " ".join(README.read_text(encoding="utf-8").split())
    para = text.split("The DQN line solves CartPole:", 1)[1].split("How often", 1)[0]
    train, evaluate = re.findall(r"`(markovrl [^`]+)`", para)[:2]
    claimed = re.search(r"mean return of ([0-9.]+)", para).group(1)
    monkeypatch.chdir(tmp_path)
    assert main([*shlex.split(train)[1:], "--quiet"]) == 0
    capsys.readouterr()
    assert main(shlex.split(evaluate)[1:]) == 0
    out = capsys.readouterr().out
    assert "evaluating best/" in out
    assert f"mean return {claimed} " in out and "over 10 episodes" in out


def test_readme_absorbing_chain_row_prints_what_it_says(monkeypatch, capsys) -> None:
    # the ladder's drunkard's-walk row, run as written from the repository root
    import shlex

    from markovrl.cli import main

    row = next(ln for ln in README.read_text(encoding="utf-8").splitlines() if "drunkards" in ln)
    (command,) = re.findall(r"`(markovrl [^`]+)`", row)
    monkeypatch.chdir(README.parent)
    assert main(shlex.split(command)[1:]) == 0
    out = capsys.readouterr().out
    assert "one per recurrent class" in out and "pi(0) = 1" in out and "pi(4) = 1" in out
    assert "pi = 0 on the 3 transient states: 1, 2, 3" in out  # none on the corners between
    assert "t(1) = 3  t(2) = 4  t(3) = 3" in out  # when the walk ends
    assert "absorption probabilities" in out  # and where


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
def test_readme_seeds_claim_is_the_benchmarks(algo: str) -> None:
    """ "ten DQN seeds, or ten PPO seeds, ... train more than five times faster than SBX
    trains them one after another, and end exactly as each seed trained alone":
    benchmarks/results/seeds_cartpole_{dqn,ppo}.json."""
    import json

    text = " ".join(README.read_text().split())
    assert "ten DQN seeds, or ten PPO seeds, at `--preset cartpole` in one command" in text
    assert "train more than five times faster than SBX trains them one after another" in text
    path = README.parent / f"benchmarks/results/seeds_cartpole_{algo}.json"
    data = json.loads(path.read_text())
    assert data["settings"]["seeds"] == list(range(10))
    assert data["settings"]["preset"] == "cartpole"
    assert data["ratios"]["separate"]["sbx_sequence_over_batch"] > 5.0
    assert data["lone_comparison"]["separate"]["seeds_equal"] == list(range(10))
