"""The tour `make demo` runs: every rung exits as expected (the text's matrix refused, the rest ok)."""

from __future__ import annotations

import re

import pytest

from markovrl.cli import main


def test_demo_tour_without_dqn(capsys, tmp_path):
    assert main(["demo", "--dqn-steps", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "row 3 sums to 0.75, not 1" in out.err
    assert "pi(1) = 0.375" in out.out
    assert "the text's numbers: 0.5, -50, 0.75" in out.out
    assert "success rate 100%" in out.out
    assert (tmp_path / "q-learning" / "checkpoint").is_dir()


@pytest.mark.slow
def test_demo_dqn_delivers_a_solved_cartpole(capsys, tmp_path):
    # the tour's DQN rung as `make demo` runs it: --preset cartpole, 50k steps, seed 0;
    # `markovrl eval` on the run evaluates its best/ checkpoint, which must solve CartPole
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("dqn on CartPole-v1: mean return"))
    assert float(re.search(r"mean return ([0-9.]+)", line).group(1)) >= 475.0
    assert "evaluating best/" in out
    assert "best periodic evaluation: mean return" in out
