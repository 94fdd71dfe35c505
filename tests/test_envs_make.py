"""markovrl.envs.make.copy_env: every copy of an env an agent steps or evaluates in returns
what the user's env returns, its wrappers included."""

from __future__ import annotations

import threading
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.wrappers import RecordEpisodeStatistics, TransformReward

from markovrl.envs.make import copy_env
from markovrl.errors import ConfigError


class TenfoldReward(gym.Wrapper):  # type: ignore[type-arg]
    """A user's own wrapper: not built on RecordConstructorArgs, so no spec can remake it."""

    def step(self, action: Any) -> Any:
        obs, r, term, trunc, info = self.env.step(action)
        return obs, 10.0 * float(r), term, trunc, info


def _first_rewards(env: Any, n: int = 5) -> list[float]:
    env.reset(seed=0)
    return [float(env.step(0)[1]) for _ in range(n)]


def test_a_wrapper_the_spec_records_is_remade_from_the_spec() -> None:
    env = TransformReward(RecordEpisodeStatistics(gym.make("CartPole-v1")), lambda r: 3.0 * r)
    twin = copy_env(env)
    assert twin is not env and twin.unwrapped is not env.unwrapped
    assert [type(w).__name__ for w in (twin, twin.env)] == [
        "TransformReward",
        "RecordEpisodeStatistics",
    ]
    assert _first_rewards(twin) == _first_rewards(env) == [3.0] * 5


def test_a_user_wrapper_is_copied_with_the_env() -> None:
    env = TenfoldReward(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="cannot be recreated"):
        gym.make(env.spec)  # what the copy used to be made with
    twin = copy_env(env)
    assert isinstance(twin, TenfoldReward) and twin.unwrapped is not env.unwrapped
    assert _first_rewards(twin) == _first_rewards(env) == [10.0] * 5


def test_an_env_that_cannot_be_copied_is_refused_by_name() -> None:
    env = TenfoldReward(gym.make("CartPole-v1"))
    env.unwrapped.lock = threading.Lock()  # deepcopy cannot copy a lock
    with pytest.raises(ConfigError, match=r"TenfoldReward.*n_envs=1"):
        copy_env(env)
    with pytest.raises(ConfigError, match="registered id"):
        copy_env(TenfoldReward(CartPoleEnv()))  # built by hand: no spec at all


def test_ppo_trains_and_evaluates_on_the_user_s_wrapper() -> None:
    pytest.importorskip("jax")
    from markovrl.deep.ppo import PPO, PPOConfig

    cfg = PPOConfig(n_envs=2, n_steps=16, batch_size=32, n_epochs=1, seed=1)
    agent = PPO(TenfoldReward(gym.make("CartPole-v1")), cfg)
    summary = agent.learn(96)
    assert all(isinstance(e.env, TenfoldReward) for e in agent._venv.envs)
    assert summary["mean_return_100"] >= 80.0  # every step paid 10, every episode >= 8 steps
    result = agent.evaluate(episodes=3)
    np.testing.assert_allclose(result.mean_return, 10.0 * result.mean_length)
