"""CartPoleCopies steps n copies of Gymnasium's CartPole bit for bit as CartPoleEnv does."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TransformReward
from hypothesis import given, settings
from hypothesis import strategies as st

from markovrl.envs.cartpole_copies import CartPoleCopies, CartPoleVector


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


def _vector_pair(n: int, limit: int) -> tuple[Any, CartPoleVector]:
    from markovrl.deep.collector import make_vector_env

    env = gym.make("CartPole-v1", max_episode_steps=limit)
    plain = make_vector_env(env, n)
    twin = make_vector_env(env, n, fast=True)
    assert isinstance(twin, CartPoleVector) and not isinstance(plain, CartPoleVector)
    return plain, twin


def _same_episodes_under_way(plain: Any, twin: CartPoleVector) -> None:
    for a, b in zip(plain.envs, twin.envs, strict=True):
        assert a.start == b.start
        np.testing.assert_array_equal(a.action_array(), b.action_array())


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    limit=st.sampled_from([7, 40, 500]),
    n=st.integers(1, 5),
)
def test_the_vector_twin_is_the_sync_vector_env_of_recorded_cartpoles(
    seed: int, limit: int, n: int
) -> None:
    # same observations, rewards, ends, final observations and episodes under way, through
    # terminations, truncations and same-step autoresets from each copy's own generator
    plain, twin = _vector_pair(n, limit)
    seeds = [seed + i for i in range(n)]
    o1, _ = plain.reset(seed=seeds)
    o2, _ = twin.reset(seed=seeds)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(seed)
    ends = 0
    for _ in range(700):
        lean = (o1[:, 2] + 0.3 * o1[:, 3] > 0).astype(np.int64)  # balances: reaches the limit
        actions = np.where(rng.random(n) < 0.1, 1 - lean, lean)
        o1, r1, t1, tr1, i1 = plain.step(actions)
        o2, r2, t2, tr2, i2 = twin.step(actions)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(tr1, tr2)
        done = t1 | tr1
        ends += int(done.sum())
        for i in np.flatnonzero(done):
            np.testing.assert_array_equal(i1["final_obs"][i], i2["final_obs"][i])
    _same_episodes_under_way(plain, twin)
    assert ends >= n


def test_episodes_under_way_replay_across_the_two_vector_envs() -> None:
    # a checkpoint's episodes (start + actions) from one vector env rebuild in the other,
    # and both then go on alike, the copies' generators included
    plain, twin = _vector_pair(3, 500)
    o1, _ = plain.reset(seed=[4, 5, 6])
    rng = np.random.default_rng(1)
    for _ in range(90):  # past several random-action episode ends
        o1 = plain.step(rng.integers(0, 2, 3))[0]
    twin.reset(seed=[0, 0, 0])
    for i, rec in enumerate(twin.envs):
        obs, ret = rec.replay(dict(plain.envs[i].start), plain.envs[i].action_array())
        np.testing.assert_array_equal(obs, o1[i])
        assert ret == len(plain.envs[i].action_array())
    _same_episodes_under_way(plain, twin)
    for _ in range(60):
        a = rng.integers(0, 2, 3)
        np.testing.assert_array_equal(plain.step(a)[0], twin.step(a)[0])
    back, _ = _vector_pair(3, 500)
    back.reset(seed=[9, 9, 9])
    for i, rec in enumerate(back.envs):
        rec.replay(dict(twin.envs[i].start), twin.envs[i].action_array())
    _same_episodes_under_way(back, twin)


def test_the_vector_twin_is_only_made_of_a_plain_cartpole_when_fast() -> None:
    from gymnasium.vector import SyncVectorEnv

    from markovrl.deep.collector import make_vector_env

    assert isinstance(make_vector_env("CartPole-v1", 2, fast=True), CartPoleVector)
    assert isinstance(make_vector_env("CartPole-v1", 2), SyncVectorEnv)
    assert isinstance(make_vector_env("Acrobot-v1", 2, fast=True), SyncVectorEnv)
    heavy = gym.make("CartPole-v1", sutton_barto_reward=True)
    assert isinstance(make_vector_env(heavy, 2, fast=True), SyncVectorEnv)
    with pytest.raises(ValueError, match="no reset options"):
        make_vector_env("CartPole-v1", 2, fast=True).reset(seed=[0, 1], options={"low": 0.0})
