"""Replay buffers refuse, before allocating, a capacity that cannot fit in memory."""

from __future__ import annotations

import re

import numpy as np
import pytest

from markovrl.deep.frame_replay import FrameReplayBuffer
from markovrl.deep.memory import available_memory
from markovrl.deep.replay import ReplayBuffer
from markovrl.errors import ConfigError


def _fits(message: str) -> int:
    m = re.search(r"about ([\d,]+) would fit", message)
    assert m, message
    return int(m.group(1).replace(",", ""))


def test_a_cartpole_buffer_of_ten_billion_is_refused_naming_what_fits() -> None:
    # CartPole: s and s' are 4 float32 each (32 bytes), action 4, reward 4, two flags: 42
    with pytest.raises(ConfigError) as err:
        ReplayBuffer(10_000_000_000, (4,), np.float32)
    msg = str(err.value)
    assert "10,000,000,000 transitions needs 420.00 GB (42 bytes each)" in msg
    assert "lower buffer_size" in msg
    fits = _fits(msg)
    assert 0 < fits <= 0.8 * available_memory() / 42 + 1
    buf = ReplayBuffer(min(fits, 1000), (4,), np.float32)  # what it names does fit
    assert buf.bytes_per_transition == 42


def test_breakout_transitions_count_both_stacks() -> None:
    # two 84x84x4 uint8 stacks per transition: 56,448 bytes + 10; a million is 56.46 GB
    if available_memory() >= 56.5e9:
        pytest.skip("this machine has 56 GB free")
    with pytest.raises(ConfigError, match=r"needs 56\.46 GB \(56,458 bytes each\)"):
        ReplayBuffer(1_000_000, (84, 84, 4), np.uint8)


def test_prioritized_replay_counts_its_sum_tree() -> None:
    plain = ReplayBuffer(10, (4,), np.float32)
    prio = ReplayBuffer(10, (4,), np.float32, prioritized=True)
    assert prio.bytes_per_transition - plain.bytes_per_transition == 16


def test_the_frame_store_refuses_too_many_frames() -> None:
    # one 84x84 frame per slot plus its metadata: 10^8 slots are about 706 GB
    with pytest.raises(ConfigError, match="a frame replay buffer of 100,000,000 transitions"):
        FrameReplayBuffer(100_000_000)


def test_the_cli_refuses_before_training(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    from markovrl.cli import main

    argv = ["train", "dqn", "--env", "CartPole-v1", "--steps", "2000", "--quiet"]
    argv += ["--set", "buffer_size=10000000000", "--out", str(tmp_path / "run")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: a replay buffer of 10,000,000,000"), err


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
def test_a_network_too_wide_for_the_machine_is_refused_before_it_exists(
    algo: str, capsys: pytest.CaptureFixture[str], tmp_path
) -> None:
    # one hidden layer of 10**10 units on CartPole: (4 + 1) x 10**10 weights and biases in,
    # 2 x 10**10 + 2 out for DQN (a policy and a value head for PPO, on separate torsos):
    # terabytes, counted from the shapes, where the allocator used to fail ("a bug")
    pytest.importorskip("jax")
    from markovrl.cli import main

    argv = ["train", algo, "--env", "CartPole-v1", "--steps", "64", "--quiet"]
    argv += ["--set", "net_arch=[10000000000]", "--out", str(tmp_path / "run")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lower net_arch" in err[0], err
    params = 70_000_000_002 if algo == "dqn" else 130_000_000_003
    assert f"has {params:,} parameters" in err[0]
    assert not (tmp_path / "run").exists()


def test_available_memory_is_what_psutil_reports():
    psutil = pytest.importorskip("psutil")
    ours, theirs = available_memory(), psutil.virtual_memory().available
    assert abs(ours - theirs) <= 0.05 * theirs  # read moments apart: memory moves a little
