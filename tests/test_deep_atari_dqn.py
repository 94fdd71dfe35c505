"""DQN on Breakout from pixels: Nature wrappers, frame replay and the presets, end to end (short)."""

from __future__ import annotations

import numpy as np
import pytest

from markovrl.deep.atari import EVAL_EPSILON
from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.deep.frame_replay import FrameReplayBuffer
from markovrl.envs.make import make_env
from markovrl.errors import ConfigError
from markovrl.training import resolve

SMALL = {
    "torso": "nature_cnn",
    "buffer_size": 2_000,
    "learning_starts": 100,
    "batch_size": 8,
    "train_freq": 4,
    "target_update_interval": 100,
    "target_update_unit": "env_steps",
    "exploration_steps": 200,
    "log_interval": 100,
}


def test_breakout_smoke_train_save_load_evaluate_record(tmp_path):
    agent = DQN(make_env("ALE/Breakout-v5"), DQNConfig(**SMALL))
    # a raw ALE env is rebuilt with the Nature preprocessing, replay stores frames once
    assert agent.obs_shape == (84, 84, 4) and agent.obs_dtype == np.uint8
    assert isinstance(agent.buffer, FrameReplayBuffer)
    out = agent.learn(300)
    assert out["steps"] == 300
    # one gradient step every 4 env steps once learning started after step 100
    assert agent.n_updates == (300 - 100) // 4
    assert agent.episodes >= 1  # life-loss episodes end often under random play
    batch = agent.buffer.sample(np.random.default_rng(0), 8)
    assert batch.obs.shape == (8, 84, 84, 4) and batch.obs.dtype == np.uint8
    agent.save(tmp_path / "ckpt")
    again = DQN.load(tmp_path / "ckpt", env=make_env("ALE/Breakout-v5"))
    obs = agent.buffer.sample(np.random.default_rng(1), 4).obs
    np.testing.assert_array_equal(agent.act(obs), again.act(obs))
    assert len(again.buffer) == len(agent.buffer)
    # evaluation plays whole games (5 lives), not the training env's single lives
    res = again.evaluate(episodes=1, seed=3)
    assert res.mean_length > 20
    info = again.record(tmp_path / "episode.gif", seed=3)
    assert (tmp_path / "episode.gif").stat().st_size > 1000
    assert info["frames"] == info["length"] + 1


def test_presets_state_the_papers_settings():
    nature = resolve("dqn", preset="nature", steps=20_000)
    c = nature.config
    assert nature.env_id == "ALE/Breakout-v5"
    assert (c.optimizer, c.learning_rate, c.buffer_size) == ("rmsprop", 2.5e-4, 1_000_000)
    assert (c.learning_starts, c.target_update_interval, c.exploration_steps) == (
        50_000,
        10_000,
        1_000_000,
    )
    assert (c.exploration_final_eps, c.gamma, c.batch_size, c.train_freq) == (0.1, 0.99, 32, 4)
    assert c.loss == "huber" and c.replay == "frames" and c.torso == "nature_cnn"
    fast = resolve("dqn", preset="atari-fast", steps=20_000).config
    assert (fast.optimizer, fast.learning_rate, fast.learning_starts) == ("adam", 1e-4, 80_000)
    assert (fast.target_update_interval, fast.exploration_final_eps) == (1_000, 0.01)
    assert EVAL_EPSILON == 0.05


def test_a_short_run_shrinks_learning_starts_with_a_warning_when_asked():
    cfg = DQNConfig(**{**SMALL, "learning_starts": 5_000, "short_runs": "shrink"})
    agent = DQN(make_env("ALE/Breakout-v5"), cfg)
    with pytest.warns(UserWarning, match="learning starts after 20 steps"):
        agent.learn(200)
    assert agent.config.learning_starts == 20
    strict = DQN(make_env("ALE/Breakout-v5"), DQNConfig(**{**SMALL, "learning_starts": 5_000}))
    with pytest.raises(ConfigError, match="beyond the run"):
        strict.learn(200)


def test_atari_needs_the_cnn_and_uniform_frame_replay():
    with pytest.raises(ConfigError, match="nature_cnn"):
        DQN(make_env("ALE/Breakout-v5"), DQNConfig(buffer_size=1000))
    with pytest.raises(ConfigError, match="prioritized"):
        DQN(make_env("ALE/Breakout-v5"), DQNConfig(**{**SMALL, "prioritized": True}))


def test_device_gpu_without_cuda_is_one_clear_error(monkeypatch):
    from markovrl import training

    if training._has_cuda_plugin():
        pytest.skip("this machine has JAX's CUDA backend")
    monkeypatch.delenv("JAX_PLATFORMS", raising=False)
    with pytest.raises(ConfigError, match=r"jax\[cuda12\]"):
        training.set_device("gpu")
