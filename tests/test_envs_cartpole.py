"""CartPoleCopies steps n copies of Gymnasium's CartPole bit for bit as CartPoleEnv does."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TransformReward
from hypothesis import given, settings
from hypothesis import strategies as st

from markovrl.envs.cartpole_copies import CartPoleCopies


def _copies_of(env: gym.Env, n: int) -> CartPoleCopies:
    copies = CartPoleCopies.twin_of(env, n)
    assert copies is not None
    return copies


@settings(max_examples=25, deadline=None)
@given(
    seeds=st.lists(st.integers(0, 2**31 - 1), min_size=1, max_size=6),
    choice=st.integers(0, 2**32 - 1),
)
def test_each_copy_follows_its_own_cartpole_env_exactly(seeds: list[int], choice: int) -> None:
    # copy i and a CartPoleEnv reset with seeds[i] see the same actions; some copies sit
    # out some steps (the lockstep evaluation's ended episodes), keeping their state
    envs = [gym.make("CartPole-v1") for _ in seeds]
    copies = _copies_of(envs[0], len(seeds))
    obs = copies.reset(seeds).copy()
    for i, (env, s) in enumerate(zip(envs, seeds, strict=True)):
        o, _ = env.reset(seed=s)
        np.testing.assert_array_equal(obs[i], o)
        np.testing.assert_array_equal(copies.state[i], env.unwrapped.state)
    rng = np.random.default_rng(choice)
    alive = np.ones(len(seeds), bool)
    for _ in range(300):
        if not alive.any():
            break
        actions = rng.integers(0, 2, len(seeds))
        playing = alive & (rng.random(len(seeds)) < 0.8)
        before = copies.state.copy()
        obs = copies.step(actions, playing)
        for i, env in enumerate(envs):
            if not playing[i]:
                np.testing.assert_array_equal(copies.state[i], before[i])
                continue
            o, r, terminated, truncated, _ = env.step(int(actions[i]))
            assert r == 1.0
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(copies.state[i], env.unwrapped.state)
            assert bool(copies.terminated[i]) == terminated
            if terminated or truncated:
                alive[i] = False


def test_copies_take_the_env_s_own_constants_and_time_limit() -> None:
    env = gym.make("CartPole-v1", max_episode_steps=77)
    env.unwrapped.gravity = 24.0  # a heavier world than the default 9.8
    env.unwrapped.force_mag = 3.0
    copies = _copies_of(env, 1)
    assert copies.time_limit == 77
    copies.reset([5])
    env.reset(seed=5)
    for t in range(40):
        a = t % 2
        o, _, terminated, _, _ = env.step(a)
        np.testing.assert_array_equal(copies.step(np.array([a]), np.array([True]))[0], o)
        if terminated:
            break
    unlimited = gym.make("CartPole-v1", max_episode_steps=None).env  # below the TimeLimit
    assert _copies_of(unlimited, 2).time_limit == 0


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make("CartPole-v1", sutton_barto_reward=True),
        lambda: gym.make("CartPole-v1", render_mode="rgb_array"),
        lambda: TransformReward(gym.make("CartPole-v1"), lambda r: 2 * r),
        lambda: gym.make("Acrobot-v1"),
        lambda: gym.make("MountainCar-v0"),
    ],
    ids=["sutton-barto-reward", "rendering", "reward-wrapper", "acrobot", "mountain-car"],
)
def test_an_env_that_is_not_plain_cartpole_gets_no_copies(make: object) -> None:
    assert CartPoleCopies.twin_of(make(), 3) is None  # type: ignore[operator]


def test_semi_implicit_cartpole_gets_no_copies() -> None:
    env = gym.make("CartPole-v1")
    env.unwrapped.kinematics_integrator = "semi-implicit"
    assert CartPoleCopies.twin_of(env, 3) is None


def test_an_action_other_than_0_or_1_is_refused_by_copy() -> None:
    copies = _copies_of(gym.make("CartPole-v1"), 3)
    copies.reset([0, 1, 2])
    with pytest.raises(ValueError, match="copy 1 got 2"):
        copies.step(np.array([0, 2, 1]), np.ones(3, bool))
    # a copy that is not playing is not checked
    copies.step(np.array([0, 2, 1]), np.array([True, False, True]))


def test_reset_needs_one_seed_per_copy() -> None:
    copies = _copies_of(gym.make("CartPole-v1"), 3)
    with pytest.raises(ValueError, match="2 seeds for 3 copies"):
        copies.reset([0, 1])
    with pytest.raises(ValueError, match="n >= 1"):
        CartPoleCopies(0, copies.constants)
