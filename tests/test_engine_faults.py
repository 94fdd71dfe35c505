"""Fault injection for every learner: real signals at random points of a run, and a crash at
each step of a checkpoint save; what is left on disk always loads, consistent, and resumes."""

from __future__ import annotations

import os
import shutil
import signal
import threading

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import markovrl.checkpoint as ck
from markovrl.algorithms import get_algorithm
from markovrl.engine import Budget, new_run, run_learner
from markovrl.training import resolve, resume, train

FEW = settings(
    max_examples=2, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
TABULAR = {"q-learning": {"backend": "compiled"}, "sarsa": {"backend": "generic"}}
DEEP = {
    "dqn": {"net_arch": (16,), "learning_starts": 100, "log_interval": 100, "buffer_size": 1000,
            "batch_size": 16},
    "a2c": {"net_arch": (16,), "n_envs": 2, "n_steps": 32, "log_interval": 128},
    "ppo": {"net_arch": (16,), "n_envs": 2, "n_steps": 32, "log_interval": 128,
            "batch_size": 32, "n_epochs": 2},
}  # fmt: skip
LEARNERS = [*TABULAR, *DEEP]


def _spec(algo, budget):
    if algo in TABULAR:
        return resolve(algo, "FrozenLake-v1", episodes=budget, seed=7, overrides=TABULAR[algo])
    pytest.importorskip("jax")
    return resolve(algo, "CartPole-v1", steps=budget, seed=7, overrides=DEEP[algo])


def _env(algo):
    return gym.make("FrozenLake-v1" if algo in TABULAR else "CartPole-v1")


# --------------------------------------------------------------------------- a crash mid-save
class _Crash(BaseException):
    pass


def _save_crashing_at(monkeypatch, agent, path, k: int) -> bool:
    """``agent.save(path)`` dying before the k-th step of the swap (a rename, a folder
    fsync or a removal): after the crash nothing runs, not even the clean-up, so the
    disk is left as a killed process leaves it. Returns whether the save finished
    before step k."""
    state = {"n": 0, "dead": False}
    real = {"replace": os.replace, "fsync": ck._fsync_dir, "rmtree": shutil.rmtree}

    def step(name):
        def wrapped(*a, **kw):
            if state["dead"]:
                return None  # the process is gone: nothing else happens on disk
            state["n"] += 1
            if state["n"] == k:
                state["dead"] = True
                raise _Crash
            return real[name](*a, **kw)

        return wrapped

    with monkeypatch.context() as m:
        m.setattr(ck.os, "replace", step("replace"))
        m.setattr(ck, "_fsync_dir", step("fsync"))
        m.setattr(ck.shutil, "rmtree", step("rmtree"))
        try:
            agent.save(path)
        except _Crash:
            return False
    return True


class _Saver:
    def __init__(self, arrays, state):
        self.arrays, self.state = arrays, state

    def save(self, path):
        return ck.save_checkpoint(path, self.arrays, self.state)


def test_a_crash_at_any_step_of_the_swap_leaves_one_complete_checkpoint(tmp_path, monkeypatch):
    target = tmp_path / "checkpoint"
    k, finished = 1, False
    while not finished:
        shutil.rmtree(tmp_path)
        tmp_path.mkdir()
        ck.save_checkpoint(target, {"q": np.zeros(4)}, {"step": 1})
        finished = _save_crashing_at(monkeypatch, _Saver({"q": np.ones(4)}, {"step": 2}), target, k)
        with pytest.warns(RuntimeWarning) if not target.exists() else _quiet():
            arrays, state = ck.load_checkpoint(target)
        # the old checkpoint or the new one, each whole
        assert (state["step"], float(arrays["q"].sum())) in ((1, 0.0), (2, 4.0))
        if k > 4:  # from the final rename on, the new one is in place
            assert state["step"] == 2
        # the next save leaves one folder: the stale ones are removed
        ck.save_checkpoint(target, {"q": np.full(4, 3.0)}, {"step": 3})
        assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]
        assert ck.load_checkpoint(target)[1]["step"] == 3
        k += 1
    assert k > 5  # every step was crashed at


@pytest.mark.parametrize("algo", LEARNERS)
def test_a_crash_at_any_step_of_a_save_leaves_a_checkpoint_that_loads(algo, tmp_path, monkeypatch):
    spec = _spec(algo, 60 if algo in TABULAR else 300)
    cls = spec.agent_cls
    agent = cls(_env(algo), spec.config)
    if algo in TABULAR:
        agent.learn(episodes=30)
    else:
        agent.learn(150)
    path = tmp_path / "checkpoint"
    agent.save(path)
    first = agent.steps_done
    if algo in TABULAR:
        agent.learn(episodes=30)
    else:
        agent.learn(300)
    second = agent.steps_done
    k, finished = 1, False
    while not finished:
        folder = tmp_path / f"k{k}"
        folder.mkdir()
        shutil.copytree(path, folder / "checkpoint")
        finished = _save_crashing_at(monkeypatch, agent, folder / "checkpoint", k)
        with pytest.warns(RuntimeWarning) if not (folder / "checkpoint").exists() else _quiet():
            back = cls.load(folder / "checkpoint", env=_env(algo))
        assert back.steps_done in (first, second)  # the old or the new, each complete
        k += 1
    assert k > 5


class _quiet:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


# --------------------------------------------------------------------------- signals
@pytest.mark.slow
@pytest.mark.parametrize("algo", LEARNERS)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@FEW
@given(delay=st.floats(0.05, 1.5))
def test_a_signal_at_a_random_point_ends_consistent_and_resumes_exactly(
    algo, sig, delay, tmp_path_factory
):
    root = tmp_path_factory.mktemp(algo)
    budget = 3000 if algo in TABULAR else 1600
    spec = _spec(algo, budget)
    train(spec, out=root / "whole", eval_episodes=0)
    run = new_run(algo, spec.env_id, out=root / "split")
    run.write_config(
        {"run": {"algo": algo, "env": spec.env_id, "env_kwargs": {},
                 "steps": spec.steps, "episodes": spec.episodes, "device": "auto"},
         "agent": dict(ck.load_checkpoint(root / "whole" / "checkpoint")[1]["config"])}
    )  # fmt: skip
    agent = spec.agent_cls(_env(algo), spec.config)
    timer = threading.Timer(delay, os.kill, (os.getpid(), sig))
    old = signal.signal(sig, lambda *_: None)  # a signal after the run ends is dropped
    timer.start()
    try:
        summary = run_learner(agent, run, Budget(spec.steps, spec.episodes), eval_episodes=0)
    finally:
        timer.cancel()
        timer.join()
        signal.signal(sig, old)
    if not summary["interrupted"]:  # the run ended before the signal: nothing to resume
        return
    assert summary["signal"] == signal.Signals(sig).name
    if summary["finished"]:  # the signal came as the last chunk ended: the budget is done
        return
    resume(root / "split", eval_episodes=0)
    a, sa = ck.load_checkpoint(root / "whole" / "checkpoint")
    b, sb = ck.load_checkpoint(root / "split" / "checkpoint")
    assert sa == sb
    assert all(np.array_equal(a[k], b[k]) and a[k].dtype == b[k].dtype for k in a)
    assert get_algorithm(algo).name == algo


# --------------------------------------------------------------------------- SIGKILL
def test_a_run_killed_outright_resumes_to_the_unbroken_runs_checkpoint_and_rows(tmp_path):
    # the README's promise through the command itself: SIGKILL (no handler runs) between
    # two cadence checkpoints, then --resume; every row logged past the checkpoint is
    # logged again once, and the run ends as the unbroken one
    import subprocess
    import sys
    import time

    from markovrl.runs import TIMING_COLUMNS, read_metrics

    argv = [sys.executable, "-m", "markovrl", "train", "sarsa", "--env", "FrozenLake-v1",
            "--episodes", "15000", "--seed", "2", "--set", "backend=generic",
            "--set", "log_every=500", "--quiet", "--eval-episodes", "0"]  # fmt: skip
    subprocess.run([*argv, "--out", str(tmp_path / "whole")], check=True)
    split = tmp_path / "split"
    proc = subprocess.Popen([*argv, "--out", str(split), "--checkpoint-seconds", "1"])
    deadline = time.monotonic() + 60
    while not (split / "checkpoint").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # halfway to the next cadence checkpoint: rows past this one, none saved
    proc.kill()
    proc.wait()
    if (split / "summary.json").exists():  # it ended before the kill: nothing to show
        pytest.skip("the run ended before it was killed")
    held = ck.load_checkpoint(split / "checkpoint")[1]["steps_done"]
    assert read_metrics(split)[-1]["step"] > held  # rows past the checkpoint, to drop
    subprocess.run([sys.executable, "-m", "markovrl", "train", "sarsa", "--resume", str(split),
                    "--quiet", "--eval-episodes", "0"], check=True)  # fmt: skip
    a, sa = ck.load_checkpoint(tmp_path / "whole" / "checkpoint")
    b, sb = ck.load_checkpoint(split / "checkpoint")
    assert sa == sb and all(np.array_equal(a[k], b[k]) for k in a)

    def rows(d):
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in read_metrics(d)]

    assert rows(split) == rows(tmp_path / "whole")
