"""GAE(lambda) against a slow reference loop, closed forms, and truncation in real rollouts."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("jax")

from markovrl.deep.actor_critic import RolloutCollector, make_vector_env
from markovrl.deep.advantages import gae


def reference_gae(
    r: np.ndarray,
    v: np.ndarray,
    nv: np.ndarray,
    term: np.ndarray,
    trunc: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """A_t = sum_k (gamma lambda)^(k-t) delta_k up to the episode's last step in the rollout."""
    T, N = r.shape
    adv = np.zeros((T, N))
    for e in range(N):
        for t in range(T):
            total = 0.0
            for k in range(t, T):
                bootstrap = 0.0 if term[k, e] else gamma * float(nv[k, e])
                delta = float(r[k, e]) + bootstrap - float(v[k, e])
                total += (gamma * lam) ** (k - t) * delta
                if term[k, e] or trunc[k, e]:
                    break
            adv[t, e] = total
    return adv


@pytest.mark.parametrize("lam", [0.0, 0.8, 0.95, 1.0])
def test_gae_matches_reference_loop(lam: float) -> None:
    rng = np.random.default_rng(3)
    T, N, gamma = 37, 5, 0.97
    r = rng.normal(size=(T, N)).astype(np.float32)
    v = rng.normal(size=(T, N)).astype(np.float32)
    nv = rng.normal(size=(T, N)).astype(np.float32)
    term = rng.random((T, N)) < 0.1
    trunc = (rng.random((T, N)) < 0.1) & ~term
    adv, ret = gae(r, v, nv, term, trunc, gamma, lam)
    want = reference_gae(r, v, nv, term, trunc, gamma, lam)
    np.testing.assert_allclose(np.asarray(adv), want, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(ret), want + v, rtol=1e-4, atol=1e-4)


def test_lambda_one_gives_discounted_return_bootstrapped_only_at_truncation() -> None:
    gamma = 0.9
    r = np.ones((3, 2), np.float32)
    v = np.zeros((3, 2), np.float32)
    nv = np.zeros((3, 2), np.float32)  # V(s_{t+1}) = v[t + 1] = 0 inside the episode
    nv[2] = 5.0  # the final observation's value
    term = np.array([[0, 0], [0, 0], [0, 1]], bool)  # env 1 terminates at the last step
    trunc = np.array([[0, 0], [0, 0], [1, 0]], bool)  # env 0 is cut by a time limit there
    _, ret = gae(r, v, nv, term, trunc, gamma, 1.0)
    ret = np.asarray(ret)
    # truncated: 1 + g + g^2 (1 + g V(final)); terminated: 1 + g + g^2, no bootstrap
    assert ret[0, 0] == pytest.approx(1 + gamma + gamma**2 * (1 + gamma * 5.0), rel=1e-6)
    assert ret[0, 1] == pytest.approx(1 + gamma + gamma**2, rel=1e-6)


def test_lambda_zero_is_the_td_error() -> None:
    gamma = 0.5
    r = np.array([[1.0], [2.0]], np.float32)
    v = np.array([[0.5], [1.0]], np.float32)
    nv = np.array([[1.0], [4.0]], np.float32)
    adv, _ = gae(r, v, nv, np.zeros((2, 1), bool), np.zeros((2, 1), bool), gamma, 0.0)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], [1 + 0.5 * 1 - 0.5, 2 + 0.5 * 4 - 1])


class Counter(gymnasium.Env[np.ndarray, np.int64]):
    """obs = [steps taken]; reward 1; terminates at ``end`` steps if ``end`` is set."""

    def __init__(self, end: int | None = None) -> None:
        self.observation_space = spaces.Box(0.0, 100.0, (1,), np.float32)
        self.action_space = spaces.Discrete(2)
        self.end = end
        self.k = 0

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.k = 0
        return np.array([0.0], np.float32), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.k += 1
        return np.array([float(self.k)], np.float32), 1.0, self.end == self.k, False, {}


@pytest.mark.parametrize("end", [None, 3])
def test_collector_bootstraps_the_final_observation_at_truncation_only(end: int | None) -> None:
    # a 3-step time limit; with end=3 the episode terminates at the same step instead
    env = gymnasium.wrappers.TimeLimit(Counter(end), max_episode_steps=3)
    venv = make_vector_env(env, 2)

    def value(o: np.ndarray) -> np.ndarray:
        return 10.0 * np.asarray(o)[:, 0]  # a known critic: V(s) = 10 * steps taken

    def policy(o: np.ndarray, key: Any) -> tuple[np.ndarray, Any]:
        n = len(o)
        return np.stack([np.zeros(n), np.zeros(n), value(o)], axis=1), key

    c = RolloutCollector(venv, lambda o: np.asarray(o, np.float32), policy, value)
    c.reset(0)
    ro, _ = c.collect(7, None)
    # the obs at t are 0,1,2,0,1,2,0: an episode ends at t = 2 and t = 5 (the 3rd step)
    np.testing.assert_array_equal(ro.obs[:, 0, 0], [0, 1, 2, 0, 1, 2, 0])
    ended = np.zeros(7, bool)
    ended[[2, 5]] = True
    assert np.array_equal(ro.terminated[:, 0] | ro.truncated[:, 0], ended)
    if end is None:
        assert ro.truncated[[2, 5], 0].all() and not ro.terminated.any()
        # V of the final observation (3 steps taken), not of the reset one (0)
        np.testing.assert_allclose(ro.next_values[[2, 5], 0], [30.0, 30.0])
    else:
        assert ro.terminated[[2, 5], 0].all() and not ro.truncated.any()
    np.testing.assert_allclose(ro.next_values[[0, 1, 3, 4], 0], [10, 20, 10, 20])
    np.testing.assert_allclose(ro.next_values[6, 0], 10.0)  # end of rollout: V(last obs)
    assert ro.episode_returns == [3.0, 3.0, 3.0, 3.0] and ro.episode_lengths == [3] * 4
    gamma = 0.5
    _, ret = gae(ro.rewards, ro.values, ro.next_values, ro.terminated, ro.truncated, gamma, 1.0)
    tail = gamma**3 * 30.0 if end is None else 0.0
    assert float(np.asarray(ret)[0, 0]) == pytest.approx(1 + gamma + gamma**2 + tail)


def test_explained_variance_is_one_for_a_perfect_critic_and_zero_for_a_constant_one() -> None:
    from markovrl.deep.actor_critic import explained_variance

    g = np.random.default_rng(0).normal(size=200).astype(np.float32)
    assert explained_variance(g, g) == pytest.approx(1.0)
    assert explained_variance(np.full_like(g, g.mean()), g) == pytest.approx(0.0, abs=1e-5)
    # a critic off by noise as large as the returns' own spread explains nothing or worse
    assert explained_variance(g + np.random.default_rng(1).normal(size=200), g) < 0.2
