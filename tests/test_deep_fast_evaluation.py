"""Greedy evaluation with its episodes in lockstep (markovrl.deep.fast.evaluation) gives the
plain evaluation's result exactly: the same returns, lengths, truncations and cap."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from markovrl.agent import evaluate_policy_in_env
from markovrl.deep.dqn import DQN
from markovrl.deep.dqn_config import DQNConfig
from markovrl.deep.fast.evaluation import lockstep_evaluation
from markovrl.deep.fast.host import argmax_rows, mlp_argmax, pack_layers
from markovrl.deep.ppo import PPO
from markovrl.errors import ValidationError


def _linear(w: tuple[float, float, float, float]) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """A fixed linear policy as ``act`` (one observation) and ``rows`` (a batch)."""
    v = np.asarray(w, np.float32)

    def act(o: np.ndarray) -> int:
        return int(o @ v > 0)

    def rows(x: np.ndarray) -> np.ndarray:
        return (x @ v > 0).astype(np.int64)

    return act, rows


BALANCING = (0.0, 0.01, 1.0, 0.3)  # pushes the cart under the falling pole: lasts 500 steps
FALLING = (0.0, 0.0, -1.0, -0.3)  # pushes the other way: the pole falls within ~10 steps


@pytest.mark.parametrize("w", [BALANCING, FALLING, (0.3, -0.2, 0.5, 0.05)])
@pytest.mark.parametrize("cap", [None, 1, 60, 500, 800])
@pytest.mark.parametrize("episodes", [1, 7])
def test_lockstep_equals_the_plain_evaluation(
    w: tuple[float, float, float, float], cap: int | None, episodes: int
) -> None:
    env = gym.make("CartPole-v1")
    act, rows = _linear(w)
    plain = evaluate_policy_in_env(env, act, episodes, seed=10_000, max_episode_steps=cap)
    side_by_side = lockstep_evaluation(env, rows, episodes, seed=10_000, max_episode_steps=cap)
    assert side_by_side == plain


def test_lockstep_counts_truncations_as_the_plain_evaluation_does() -> None:
    # the balancing policy plays to CartPole-v1's limit of 500: every episode truncated
    rows = _linear(BALANCING)[1]
    result = lockstep_evaluation(gym.make("CartPole-v1"), rows, 5, seed=3)
    assert result is not None
    assert result.returns == (500.0,) * 5 and result.truncated == 5
    assert result.max_episode_steps == 500
    falls = lockstep_evaluation(gym.make("CartPole-v1"), _linear(FALLING)[1], 5, seed=3)
    assert falls is not None and falls.truncated == 0 and falls.mean_length < 20


def test_other_envs_and_bad_arguments() -> None:
    _, rows = _linear(BALANCING)
    assert lockstep_evaluation(gym.make("Acrobot-v1"), rows, 3) is None
    with pytest.raises(ValidationError, match="episodes must be >= 1"):
        lockstep_evaluation(gym.make("CartPole-v1"), rows, 0)
    with pytest.raises(ValidationError, match="max_episode_steps must be >= 1"):
        lockstep_evaluation(gym.make("CartPole-v1"), rows, 2, max_episode_steps=0)


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_argmax_rows_gives_each_row_its_action_alone(activation: str) -> None:
    rng = np.random.default_rng(0)
    dims = (4, 32, 16, 3)
    layers = [
        (
            rng.normal(size=(a, b)).astype(np.float32),
            rng.normal(size=b).astype(np.float32),
        )
        for a, b in itertools.pairwise(dims)
    ]
    packed = pack_layers(layers)
    x = rng.normal(size=(200, 4)).astype(np.float32)
    together = argmax_rows(packed, x, activation)
    alone = np.array([mlp_argmax(layers, x[i : i + 1], packed, activation)[0] for i in range(200)])
    np.testing.assert_array_equal(together, alone)
    assert len(set(together.tolist())) == 3  # every action is someone's argmax


def _trained_dqn(**overrides: Any) -> DQN:
    cfg = DQNConfig(seed=2, learning_starts=200, net_arch=(32,), eval_every=0, **overrides)
    agent = DQN(gym.make("CartPole-v1"), cfg)
    agent.learn(1500)
    return agent


@pytest.mark.parametrize("dueling", [False, True])
def test_a_dqn_evaluation_is_the_plain_one(dueling: bool) -> None:
    agent = _trained_dqn(dueling=dueling)
    env = gym.make("CartPole-v1")
    for seed in (0, 10_000):
        plain = evaluate_policy_in_env(env, agent.act, 10, seed=seed)
        assert agent.evaluate(episodes=10, seed=seed) == plain
        lockstep = agent._lockstep_evaluation(env, 10, seed)
        # the dueling head's numpy arithmetic is not row by row: it plays the plain way
        assert lockstep is None if dueling else lockstep == plain
    assert len(set(plain.returns)) > 1  # a policy whose episodes differ


@pytest.mark.parametrize("normalize_obs", [False, True])
def test_a_ppo_evaluation_is_the_plain_one(normalize_obs: bool) -> None:
    cfg = PPO.Config(seed=4, n_envs=2, n_steps=64, net_arch=(16,), normalize_obs=normalize_obs)
    agent = PPO(gym.make("CartPole-v1"), cfg)
    agent.learn(1024)
    env = gym.make("CartPole-v1")
    for seed in (0, 77):
        plain = evaluate_policy_in_env(env, agent.act, 8, seed=seed)
        assert agent.evaluate(episodes=8, seed=seed) == plain
        assert agent._lockstep_evaluation(env, 8, seed) == plain
    assert len(set(plain.returns)) > 1
    slow = PPO(gym.make("CartPole-v1"), PPO.Config(seed=4, n_envs=2, fast=False))
    assert slow._lockstep_evaluation(env, 8, 0) is None  # fast=False: the plain path
