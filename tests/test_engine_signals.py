"""SIGINT and SIGTERM stop every learner within about a second, with a consistent checkpoint
and a summary.json marked interrupted (fault injection: the signal lands at a random point)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from markovrl.checkpoint import load_checkpoint
from markovrl.tabular import QLearning
from markovrl.tabular.config import TabularConfig


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def interrupt(argv: list[str], out: Path, sig: int, rows: int = 1) -> tuple[int, float, dict]:
    """Start ``markovrl train ...``, signal it once ``rows`` metric rows are written; return
    the exit status, the seconds from the signal to summary.json, and the summary."""
    cmd = [sys.executable, "-m", "markovrl", "train", *argv, "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ)
    try:
        deadline = time.time() + 120
        while _rows(out / "metrics.csv") < rows:
            assert proc.poll() is None, proc.communicate()
            assert time.time() < deadline, "training never logged"
            time.sleep(0.02)
        sent = time.time()
        proc.send_signal(sig)
        proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    summary = json.loads((out / "summary.json").read_text())
    return proc.returncode, (out / "summary.json").stat().st_mtime - sent, summary


@pytest.mark.parametrize("backend,sig", [("compiled", signal.SIGTERM), ("generic", signal.SIGINT)])
def test_a_signal_stops_a_tabular_run_with_the_checkpoint_of_its_episodes(backend, sig, tmp_path):
    out = tmp_path / "run"
    argv = ["q-learning", "--env", "FrozenLake-v1", "--episodes", "100000000", "--seed", "2",
            "--log-every", "2000", "--backend", backend]  # fmt: skip
    code, seconds, summary = interrupt(argv, out, sig, rows=2)
    assert code == 130
    assert summary["interrupted"] and summary["signal"] == signal.Signals(sig).name
    assert not summary["finished"] and summary["eval"] is None
    assert seconds < 1.5  # honoured within about a second (the calls are sized for it)
    arrays, state = load_checkpoint(out / "checkpoint")
    n = state["episodes_done"]
    assert n == summary["episodes_done"] > 0
    # consistent: the Q-table is exactly that of an unbroken run of those n episodes
    again = QLearning(gym.make("FrozenLake-v1"), TabularConfig(seed=2, backend=backend))
    again.learn(episodes=n)
    np.testing.assert_array_equal(arrays["q"], again.q)
    assert state["steps_done"] == again.steps_done
    assert state["rng"] == again.rng.bit_generator.state


@pytest.mark.slow
@pytest.mark.parametrize(
    "algo,sig",
    [("dqn", signal.SIGINT), ("ppo", signal.SIGTERM), ("a2c", signal.SIGINT)],
)
def test_a_signal_stops_a_deep_run_with_a_checkpoint_that_resumes(algo, sig, tmp_path):
    out = tmp_path / "run"
    extra = ["--log-interval", "200"] if algo == "dqn" else ["--log-interval", "64"]
    argv = [algo, "--env", "CartPole-v1", "--steps", "5000000", "--seed", "0", *extra]
    code, seconds, summary = interrupt(argv, out, sig, rows=2)
    assert code == 130 and summary["interrupted"] and summary["eval"] is None
    assert seconds < 10.0  # at the end of the update under way (a PPO rollout and epochs)
    _, state = load_checkpoint(out / "checkpoint")
    done = state["counters"]["num_timesteps"] if algo == "dqn" else state["steps"]
    assert done == summary["steps_done"] > 0


def test_a_run_killed_outright_resumes_from_its_periodic_checkpoint(tmp_path):
    out = tmp_path / "run"
    argv = ["q-learning", "--env", "FrozenLake-v1", "--episodes", "100000000", "--seed", "2",
            "--log-every", "2000", "--checkpoint-seconds", "0.2"]  # fmt: skip
    code, _, _ = _kill_after_rows(argv, out, rows=3)
    assert code == -signal.SIGKILL and not (out / "summary.json").exists()
    _, state = load_checkpoint(out / "checkpoint")
    assert state["episodes_done"] >= 2000  # written while training, not only at the end
    env = os.environ
    done = subprocess.run(
        [sys.executable, "-m", "markovrl", "train", "q-learning", "--resume", str(out),
         "--episodes", str(state["episodes_done"] + 4000), "--quiet"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] and summary["episodes_done"] == state["episodes_done"] + 4000


def _kill_after_rows(argv, out, rows):
    cmd = [sys.executable, "-m", "markovrl", "train", *argv, "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ)
    try:
        deadline = time.time() + 120
        while _rows(out / "metrics.csv") < rows:
            assert proc.poll() is None, proc.communicate()
            assert time.time() < deadline, "training never logged"
            time.sleep(0.02)
        time.sleep(0.5)
        proc.kill()
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, None, None


def test_a_ctrl_c_after_the_command_has_ended_prints_no_traceback():
    """Ctrl-C pressed again while the program shuts down (it happens to people who press
    it three times) used to print a KeyboardInterrupt traceback from JAX's clean-up."""
    code = (
        "import atexit, os, signal, sys, time\n"
        "from markovrl.cli import entry\n"
        "def late():\n"
        "    os.kill(os.getpid(), signal.SIGINT)  # a Ctrl-C during the shutdown\n"
        "    time.sleep(0.2)\n"
        "    print('shut down', flush=True)\n"
        "atexit.register(late)\n"
        "sys.argv = ['markovrl', 'algorithms']\n"
        "entry()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (
        proc.returncode == 0
        and "Traceback" not in proc.stderr
        and "KeyboardInterrupt" not in proc.stderr
    )
    assert proc.stdout.rstrip().endswith("shut down")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_closing_evaluation_ends_it_at_once(sig, tmp_path):
    # the closing evaluation ran on to its end whatever came (an Atari one of ten capped
    # episodes takes minutes): the checkpoint is saved by then, so it is dropped at once
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "markovrl", "train", "q-learning", "--env", "FrozenLake-v1",
           "--episodes", "20", "--eval-episodes", "100000000", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ)
    try:
        deadline = time.time() + 120
        while not (out / "checkpoint" / "state.json").exists():
            assert proc.poll() is None, proc.communicate()
            assert time.time() < deadline, "training never saved"
            time.sleep(0.02)
        time.sleep(0.5)  # into the evaluation's episodes
        sent = time.time()
        proc.send_signal(sig)
        out_text, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert time.time() - sent < 5 and proc.returncode == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["eval"] is None and summary["finished"]
    assert summary["episodes_done"] == 20 and b"Traceback" not in err
    assert b"the closing evaluation interrupted: markovrl eval" in out_text
