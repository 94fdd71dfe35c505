"""The tour `make demo` runs: every rung exits as expected (the text's matrix refused, the rest ok)."""

from __future__ import annotations

import json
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
    steps = json.loads((tmp_path / "demo.json").read_text())["steps"]
    assert [s["status"] for s in steps] == [s["expected"] for s in steps] and steps[0][
        "status"
    ] == 2


def test_a_kept_tour_is_replaced_only_with_force_and_a_users_folder_never(capsys, tmp_path):
    tour = tmp_path / "tour"
    assert main(["demo", "--dqn-steps", "0", "--out", str(tour)]) == 0
    capsys.readouterr()
    assert main(["demo", "--dqn-steps", "0", "--out", str(tour)]) == 2  # it used to run and
    err = capsys.readouterr().err  # fail on its own earlier runs ("unexpected exit status")
    assert err.count("\n") == 1 and "already holds a markovrl demo" in err and "--force" in err
    assert main(["demo", "--dqn-steps", "0", "--out", str(tour), "--force"]) == 0
    capsys.readouterr()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "text_chain.csv").write_text("my own chain")
    assert main(["demo", "--dqn-steps", "0", "--out", str(mine), "--force"]) == 2
    assert "is not a markovrl demo folder" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["text_chain.csv"]
    assert (mine / "text_chain.csv").read_text() == "my own chain"  # it used to be overwritten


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


def test_ctrl_c_ends_the_tour_where_it_is(tmp_path):
    # SIGINT in the DQN rung stopped that rung and the tour went on, counting it as a
    # failure (exit 1); the tour now ends there, with exit status 130 and its record
    import signal
    import subprocess
    import sys
    import time

    tour = tmp_path / "tour"
    proc = subprocess.Popen(
        [sys.executable, "-m", "markovrl", "demo", "--out", str(tour)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not (tour / "dqn" / "metrics.csv").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    record = json.loads((tour / "demo.json").read_text())
    assert record["interrupted"] and record["steps"][-1]["argv"][:2] == ["train", "dqn"]
    assert "The tour was interrupted at: 5    DQN on CartPole-v1" in out
    assert "unexpected exit status" not in out and "taxonomy" not in out
