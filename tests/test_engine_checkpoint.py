"""Checkpoints survive a crash at any instant of a save, and loading holds them to the learner."""

from __future__ import annotations

import json
import re
import shutil

import gymnasium as gym
import numpy as np
import pytest

import markovrl.checkpoint as ck
from markovrl.checkpoint import check_state, load_checkpoint, save_checkpoint
from markovrl.cli import main
from markovrl.errors import CheckpointError
from markovrl.tabular import DoubleQLearning, QLearning
from markovrl.tabular.config import TabularConfig


def test_a_half_written_new_folder_is_never_loaded(tmp_path):
    target = tmp_path / "checkpoint"
    save_checkpoint(target, {"q": np.zeros(2)}, {"step": 1})
    half = tmp_path / ".checkpoint.new-x"  # arrays written, no manifest yet
    half.mkdir()
    shutil.copy(target / "arrays.safetensors", half / "arrays.safetensors")
    shutil.rmtree(target)
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        load_checkpoint(target)


def _tabular(tmp_path, cls=QLearning):
    agent = cls(gym.make("FrozenLake-v1"), TabularConfig(seed=0))
    agent.learn(episodes=20)
    return agent, agent.save(tmp_path / "checkpoint")


def _rewrite(path, arrays=None, state=None):
    a, s = load_checkpoint(path)
    a.update(arrays or {})
    s.update(state or {})
    shutil.rmtree(path)
    save_checkpoint(path, a, s)


@pytest.mark.parametrize(
    "arrays,needle",
    [
        ({"q": np.zeros((16, 4, 2))}, "'q' has shape (16, 4, 2)"),
        ({"q": np.zeros((4, 16))}, "'q' has shape (4, 16)"),
        ({"counts": np.zeros((16, 4), dtype=np.float32)}, "'counts' is float32"),
    ],
)
def test_a_tabular_array_that_is_not_the_learners_is_refused_by_name(arrays, needle, tmp_path):
    _, path = _tabular(tmp_path)
    _rewrite(path, arrays=arrays)
    with pytest.raises(CheckpointError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        QLearning.load(path, env=gym.make("FrozenLake-v1"))


def test_a_missing_array_is_refused_by_name(tmp_path):
    _, path = _tabular(tmp_path, DoubleQLearning)
    a, s = load_checkpoint(path)
    del a["q_b"]
    shutil.rmtree(path)
    save_checkpoint(path, a, s)
    with pytest.raises(CheckpointError, match="no array 'q_b'"):
        DoubleQLearning.load(path, env=gym.make("FrozenLake-v1"))


@pytest.mark.parametrize(
    "state,needle",
    [
        ({"episodes_done": -3}, "'episodes_done' must be an integer in [0, 2**63 - 1]; got -3"),
        ({"steps_done": 2.5}, "'steps_done' must be an integer in [0, 2**63 - 1]"),
        ({"steps_done": True}, "'steps_done' must be an integer in [0, 2**63 - 1]"),
        ({"steps_done": 10**24}, "got an integer of 80 bits"),  # past what a kernel counts
        ({"env_seeded": "yes"}, "'env_seeded' must be bool"),
        ({"rng": {"bit_generator": "MT19937"}}, "'rng' is not a generator state"),
        ({"rng": [1, 2]}, "'rng' must be dict"),
        ({"config": {"alpha": 5}}, "checkpoint: alpha=5.0 is outside (0, 1]"),
    ],
)
def test_a_json_field_of_the_wrong_type_is_refused_by_name(state, needle, tmp_path):
    _, path = _tabular(tmp_path)
    _rewrite(path, state=state)
    with pytest.raises(CheckpointError, match=re.escape(needle)):
        QLearning.load(path, env=gym.make("FrozenLake-v1"))


def test_a_bad_checkpoint_is_one_error_line_from_the_cli(tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "q-learning", "--env", "FrozenLake-v1", "--episodes", "20", "--out",
            str(run), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    _rewrite(run / "checkpoint", arrays={"q": np.zeros((16, 4, 2))})
    capsys.readouterr()
    assert main(["eval", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "'q'" in err
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "40"]) == 2
    assert "'q'" in capsys.readouterr().err


def test_check_state_names_a_missing_field():
    with pytest.raises(CheckpointError, match="no field 'n'"):
        check_state({}, {"n": ck.COUNTER}, "here")
    check_state({"n": 0, "x": None}, {"n": ck.COUNTER, "x": (dict, type(None))}, "here")


def test_the_manifest_records_a_rising_sequence(tmp_path):
    for i in range(3):
        save_checkpoint(tmp_path / "c", {"q": np.zeros(1)}, {"i": i})
    meta = json.loads((tmp_path / "c" / "state.json").read_text())
    assert meta["sequence"] == 3


def _first_kernel(arrays):
    return next(k for k, v in arrays.items() if k.endswith("kernel") and v.ndim == 2)


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
def test_a_transposed_deep_kernel_is_refused_not_reshaped(algo, tmp_path, capsys):
    from markovrl.algorithms import get_algorithm

    cls = get_algorithm(algo).load()
    env = gym.make("CartPole-v1")
    agent = cls(env, cls.Config(seed=0, net_arch=(8,)))
    path = agent.save(tmp_path / "checkpoint")
    a, _ = load_checkpoint(path)
    key = _first_kernel(a)
    _rewrite(path, arrays={key: np.ascontiguousarray(a[key].T)})
    with pytest.raises(CheckpointError, match=f"'{key}' has shape"):
        cls.load(path, env=gym.make("CartPole-v1"))
    _rewrite(path, arrays={key: a[key].astype(np.float64)})
    with pytest.raises(CheckpointError, match=f"'{key}' is float64"):
        cls.load(path, env=gym.make("CartPole-v1"))


@pytest.mark.parametrize("algo,field", [("dqn", "config"), ("dqn", "counters"), ("a2c", "steps")])
def test_a_missing_deep_field_is_refused_by_name_not_a_traceback(algo, field, tmp_path):
    from markovrl.algorithms import get_algorithm

    cls = get_algorithm(algo).load()
    path = cls(gym.make("CartPole-v1"), cls.Config(seed=0, net_arch=(8,))).save(tmp_path / "c")
    a, s = load_checkpoint(path)
    del s[field]
    shutil.rmtree(path)
    save_checkpoint(path, a, s)
    with pytest.raises(CheckpointError, match=f"no field '{field}'"):
        cls.load(path, env=gym.make("CartPole-v1"))
