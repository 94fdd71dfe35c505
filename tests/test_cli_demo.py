"""The tour `make demo` runs: every rung exits as expected (the text's matrix refused, the rest ok)."""

from __future__ import annotations

from markovrl.cli import main


def test_demo_tour_without_dqn(capsys, tmp_path):
    assert main(["demo", "--dqn-steps", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "row 3 sums to 0.75, not 1" in out.err
    assert "pi(1) = 0.375" in out.out
    assert "the text's numbers: 0.5, -50, 0.75" in out.out
    assert "success rate 100%" in out.out
    assert (tmp_path / "q-learning" / "checkpoint").is_dir()
