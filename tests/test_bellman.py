"""The Bellman equations of markovrl.bellman against hand-computed values, on numpy and JAX."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

from markovrl import bellman

jnp_mod = pytest.importorskip("jax.numpy")

BACKENDS = ["numpy", "jax"]


def xp_of(name: str) -> Any:
    return np if name == "numpy" else jnp_mod


def arr(xp: Any, x: Any) -> Any:
    return xp.asarray(np.asarray(x, dtype=np.float32 if xp is not np else np.float64))


def close(a: Any, b: Any) -> None:
    np.testing.assert_allclose(np.asarray(a), np.asarray(b, dtype=np.float64), rtol=1e-6, atol=1e-6)


# A 2-state, 2-action model computed by hand:
#   P(.|0,0) = [1, 0]   P(.|0,1) = [0.5, 0.5]   P(.|1,0) = [0, 1]   P(.|1,1) = [1, 0]
#   r = [[1, 0], [2, -1]], gamma = 0.5, V = [4, 2]
P_DENSE = np.array([[[1.0, 0.0], [0.5, 0.5]], [[0.0, 1.0], [1.0, 0.0]]])
R = np.array([[1.0, 0.0], [2.0, -1.0]])
V = np.array([4.0, 2.0])
GAMMA = 0.5
Q_OF_V = [
    [1 + 0.5 * 4, 0 + 0.5 * (0.5 * 4 + 0.5 * 2)],
    [2 + 0.5 * 2, -1 + 0.5 * 4],
]  # [[3, 1.5], [3, 1]]
# state 1 terminal: V(1) counts 0 as a successor
Q_OF_V_TERMINAL = [[3.0, 0.5 * 0.5 * 4], [2.0, -1 + 0.5 * 4]]  # [[3, 1], [2, 1]]


@pytest.mark.parametrize("be", BACKENDS)
def test_bellman_target_is_r_plus_discounted_next_value(be: str) -> None:
    xp = xp_of(be)
    close(bellman.bellman_target(arr(xp, 1.0), 0.9, arr(xp, 2.0)), 2.8)
    # batched: the second transition terminated, so its discount is 0
    y = bellman.bellman_target(arr(xp, [1.0, 0.0]), arr(xp, [0.9, 0.0]), arr(xp, [2.0, 5.0]))
    close(y, [2.8, 0.0])


@pytest.mark.parametrize("be", BACKENDS)
def test_bellman_error_is_target_minus_value(be: str) -> None:
    xp = xp_of(be)
    close(bellman.bellman_error(arr(xp, [3.0, -1.0]), arr(xp, [1.0, 1.0])), [2.0, -2.0])


@pytest.mark.parametrize("be", BACKENDS)
def test_greedy_value_and_v_from_q(be: str) -> None:
    xp = xp_of(be)
    q = arr(xp, [[1.0, 3.0, 2.0], [0.0, -1.0, -2.0]])
    close(bellman.greedy_value(q), [3.0, 0.0])
    pi = arr(xp, [[0.25, 0.75, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    close(bellman.v_from_q(q, pi), [0.25 + 2.25, -1.0])


@pytest.mark.parametrize("be", BACKENDS)
def test_q_learning_target_terminated_vs_truncated(be: str) -> None:
    xp = xp_of(be)
    gamma = 0.9
    q_next = arr(xp, [[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]])
    r = arr(xp, [1.0, 1.0, 1.0])
    terminated = np.array([0.0, 1.0, 0.0])  # the third transition was truncated by a time limit
    discount = arr(xp, gamma * (1.0 - terminated))
    y = bellman.q_learning_target(r, discount, q_next)
    # terminated: no bootstrap; truncated (not terminated): bootstraps like any other step
    close(y, [1 + 0.9 * 2, 1.0, 1 + 0.9 * 2])


@pytest.mark.parametrize("be", BACKENDS)
def test_targets_broadcast_over_leading_batch_axes(be: str) -> None:
    xp = xp_of(be)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(2, 3, 4))
    r = rng.normal(size=(2, 3))
    d = np.full((2, 3), 0.5)
    y = bellman.q_learning_target(arr(xp, r), arr(xp, d), arr(xp, q))
    close(y, r + 0.5 * q.max(axis=-1))


@pytest.mark.parametrize("be", BACKENDS)
def test_sarsa_takes_the_next_action(be: str) -> None:
    xp = xp_of(be)
    q_next = arr(xp, [[1.0, 2.0], [3.0, 4.0]])
    a_next = xp.asarray(np.array([0, 1]))
    close(
        bellman.sarsa_target(arr(xp, [1.0, 1.0]), arr(xp, [0.5, 0.5]), q_next, a_next), [1.5, 3.0]
    )


@pytest.mark.parametrize("be", BACKENDS)
def test_expected_sarsa_averages_under_pi(be: str) -> None:
    xp = xp_of(be)
    y = bellman.expected_sarsa_target(
        arr(xp, [0.0]), arr(xp, [1.0]), arr(xp, [[1.0, 3.0]]), arr(xp, [[0.5, 0.5]])
    )
    close(y, [2.0])


@pytest.mark.parametrize("be", BACKENDS)
def test_double_q_selects_with_one_estimate_values_with_the_other(be: str) -> None:
    xp = xp_of(be)
    q_value = arr(xp, [[10.0, 20.0]])
    q_select = arr(xp, [[5.0, 1.0]])  # selects action 0
    y = bellman.double_q_learning_target(arr(xp, [0.0]), arr(xp, [0.5]), q_value, q_select)
    close(y, [5.0])  # 0.5 * Q_value(s', 0); Q-learning on q_value would give 10
    close(bellman.q_learning_target(arr(xp, [0.0]), arr(xp, [0.5]), q_value), [10.0])


@pytest.mark.parametrize("be", BACKENDS)
def test_q_backup_dense_model(be: str) -> None:
    xp = xp_of(be)
    q = bellman.q_backup(arr(xp, R), GAMMA, arr(xp, P_DENSE), arr(xp, V))
    close(q, Q_OF_V)
    qt = bellman.q_backup(
        arr(xp, R), GAMMA, arr(xp, P_DENSE), arr(xp, V), xp.asarray([False, True])
    )
    close(qt, Q_OF_V_TERMINAL)


def test_q_backup_sparse_model_equals_dense() -> None:
    Ps = sp.csr_matrix(P_DENSE.reshape(4, 2))
    close(bellman.q_backup(R, GAMMA, Ps, V), Q_OF_V)
    close(bellman.q_backup(R, GAMMA, Ps, V, np.array([False, True])), Q_OF_V_TERMINAL)


@pytest.mark.parametrize("be", BACKENDS)
def test_optimality_and_expectation_backups(be: str) -> None:
    xp = xp_of(be)
    r, P = arr(xp, R), arr(xp, P_DENSE)
    close(bellman.bellman_optimality_v(r, GAMMA, P, arr(xp, V)), [3.0, 3.0])
    close(
        bellman.bellman_optimality_v(r, GAMMA, P, arr(xp, V), xp.asarray([False, True])), [3.0, 2.0]
    )
    pi = arr(xp, [[0.5, 0.5], [1.0, 0.0]])
    close(bellman.bellman_expectation_v(r, GAMMA, P, arr(xp, V), pi), [2.25, 3.0])
    # Q whose greedy value is V = [4, 2]: the optimality backup on Q is q_backup of that V
    q = arr(xp, [[4.0, 0.0], [1.0, 2.0]])
    close(bellman.bellman_optimality_q(r, GAMMA, P, q), Q_OF_V)
    # under pi2, V(s') = sum_a pi2 Q = [2, 2]
    pi2 = arr(xp, [[0.5, 0.5], [0.0, 1.0]])
    close(bellman.bellman_expectation_q(r, GAMMA, P, q, pi2), [[2.0, 1.0], [3.0, 0.0]])


def test_backups_batched_over_values() -> None:
    """A batch of value functions (B, S) backs up to (B, S, A) with the dense model."""
    vs = np.stack([V, 2 * V])
    q = np.stack([bellman.q_backup(R, GAMMA, P_DENSE, v) for v in vs])
    close(q[0], Q_OF_V)
    close(q[1] - q[0], GAMMA * (P_DENSE @ V))


def test_jax_targets_jit_and_match_numpy() -> None:
    jax = pytest.importorskip("jax")
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5, 4)).astype(np.float32)
    r = rng.normal(size=5).astype(np.float32)
    d = (0.99 * (rng.random(5) > 0.3)).astype(np.float32)
    f = jax.jit(bellman.q_learning_target)
    close(
        f(jnp_mod.asarray(r), jnp_mod.asarray(d), jnp_mod.asarray(q)),
        bellman.q_learning_target(r, d, q),
    )
