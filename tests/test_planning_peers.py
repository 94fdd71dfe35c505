"""Backward induction, average reward, linear programming, infeasible actions and QuantEcon's
state-action pairs, against closed forms and the peers' published values."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from markovrl import planning
from markovrl.errors import InvalidMDP, InvalidPolicy, ValidationError
from markovrl.mdp import TabularMDP

SWEEPERS = (
    planning.value_iteration,
    planning.q_value_iteration,
    planning.policy_iteration,
    planning.modified_policy_iteration,
    planning.linear_programming,
)


def forest(gamma: float) -> TabularMDP:
    """pymdptoolbox's ``example.forest()`` (S=3, r1=4, r2=2, p=0.1): wait (0) or cut (1)."""
    p = 0.1
    P = np.zeros((3, 2, 3))
    P[:, 0, 0] = p
    P[0, 0, 1] = P[1, 0, 2] = P[2, 0, 2] = 1 - p
    P[:, 1, 0] = 1.0
    R = np.array([[0.0, 0.0], [0.0, 1.0], [4.0, 2.0]])
    return TabularMDP(P, R, gamma)


def random_mdp(seed: int, S: int, A: int, gamma: float, dense: bool = False) -> TabularMDP:
    rng = np.random.default_rng(seed)
    P = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            nxt = np.arange(S) if dense else rng.choice(S, size=3, replace=False)
            P[s, a, nxt] = rng.dirichlet(np.ones(nxt.size))
    return TabularMDP(P, rng.normal(size=(S, A)), gamma)


# --------------------------------------------------------------------------- finite horizon
def test_backward_induction_matches_pymdptoolbox_doctest() -> None:
    fh = planning.backward_induction(forest(0.9), 3)
    # mdptoolbox.mdp.FiniteHorizon(P, R, 0.9, 3): its V is (S, N+1), policy (S, N)
    published_V = np.array(
        [[2.6973, 0.81, 0.0, 0.0], [5.9373, 3.24, 1.0, 0.0], [9.9373, 7.24, 4.0, 0.0]]
    )
    published_policy = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0]])
    np.testing.assert_allclose(fh.V.T, published_V, atol=1e-12)
    np.testing.assert_array_equal(fh.actions.T, published_policy)


def test_backward_induction_matches_the_peers_live() -> None:
    mdptoolbox = pytest.importorskip("mdptoolbox.mdp")
    qe = pytest.importorskip("quantecon.markov")
    mdp = random_mdp(3, 12, 3, 0.95)
    h = np.random.default_rng(1).normal(size=12)
    fh = planning.backward_induction(mdp, 25, terminal_values=h)
    P = mdp.dense_P()
    ref = mdptoolbox.FiniteHorizon([P[:, a, :] for a in range(3)], mdp.r, 0.95, 25, h=h)
    ref.run()
    np.testing.assert_allclose(fh.V.T, ref.V, atol=1e-12)
    vs, sigmas = qe.backward_induction(qe.DiscreteDP(mdp.r, P, 0.95), 25, v_term=h)
    np.testing.assert_allclose(fh.V, vs, atol=1e-12)
    np.testing.assert_array_equal(fh.actions, sigmas)
    # a long horizon approaches the infinite-horizon V* at rate gamma^T
    long = planning.backward_induction(mdp, 600)
    v_star = planning.policy_iteration(mdp).V
    assert np.abs(long.V[0] - v_star).max() < 0.95**600 * 100
    with pytest.raises(ValidationError, match="horizon"):
        planning.backward_induction(mdp, 0)


# --------------------------------------------------------------------------- average reward
def test_relative_value_iteration_closed_forms() -> None:
    # Puterman (1994) 3.1: s2 is absorbing at -1, so g* = -1; with h(s2) = 0,
    # a11: h1 = 5 + 1 + (h1 + h2) / 2 -> 12, a12: h1 = 10 + 1 + h2 -> 11: a11 is optimal
    P = np.array([[[0.5, 0.5], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
    mdp = TabularMDP(P, np.array([[5.0, 10.0], [-1.0, -1.0]]), 1.0)
    res = planning.relative_value_iteration(mdp, tol=1e-10, reference_state=1)
    assert res.gain == pytest.approx(-1.0, abs=1e-9)
    np.testing.assert_allclose(res.bias, [12.0, 0.0], atol=1e-8)
    assert res.actions[0] == 0
    lo, hi = res.gain_bounds
    assert lo <= -1.0 + 1e-12 and hi >= -1.0 - 1e-12 and hi - lo < 1e-10
    # a periodic choice: loop at 0 for 1 a step, or the cycle 0 -> 1 -> 2 -> 0 paying 3, 3, 0
    # (2 a step); bias with h(0) = 0: h(1) = 2 - 3 = -1, h(2) = 2 - 1 - 3 = -2
    P = np.zeros((3, 2, 3))
    P[0, 0, 0] = P[0, 1, 1] = 1.0
    P[1, :, 2] = P[2, :, 0] = 1.0
    R = np.array([[1.0, 3.0], [3.0, 3.0], [0.0, 0.0]])
    res = planning.relative_value_iteration(TabularMDP(P, R, 1.0), tol=1e-10)
    assert res.gain == pytest.approx(2.0, abs=1e-9)
    np.testing.assert_allclose(res.bias, [0.0, -1.0, -2.0], atol=1e-8)
    assert res.actions[0] == 1


def test_gain_is_the_blackwell_limit() -> None:
    # for a unichain MDP, (1 - gamma) V*_gamma -> g* as gamma -> 1
    mdp = random_mdp(5, 15, 3, 1.0, dense=True)
    res = planning.relative_value_iteration(mdp, tol=1e-10)
    near = planning.policy_iteration(mdp.with_gamma(1 - 1e-7), tol=1e-12)
    np.testing.assert_allclose(1e-7 * near.V, res.gain, atol=1e-5)
    np.testing.assert_array_equal(near.actions, res.actions)


# --------------------------------------------------------------------------- linear programming
@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_linear_program_equals_policy_iteration(gamma: float) -> None:
    mdp = random_mdp(7, 40, 4, gamma)
    lp = planning.linear_programming(mdp)
    pi = planning.policy_iteration(mdp, tol=1e-12)
    np.testing.assert_allclose(lp.V, pi.V, atol=1e-7 / (1 - gamma))
    np.testing.assert_array_equal(lp.actions, pi.actions)
    assert planning.solve(mdp, "linear-programming").method == "linear-programming"


def test_linear_program_at_gamma_one() -> None:
    fl = TabularMDP.from_gymnasium(gym.make("FrozenLake-v1"), 1.0)
    assert planning.linear_programming(fl).V[0] == pytest.approx(14 / 17, abs=1e-9)
    cw = TabularMDP.from_gymnasium(gym.make("CliffWalking-v1"), 1.0)
    assert planning.linear_programming(cw).V[36] == -13.0


# --------------------------------------------------------------------------- infeasible actions
def test_infeasible_actions_quantecon_example() -> None:
    # QuantEcon's DiscreteDP docstring: R = [[5, 10], [-1, -inf]], beta = 0.95:
    # v = [-8.57142857, -20], sigma = [0, 0]
    P = np.array([[[0.5, 0.5], [0.0, 1.0]], [[0.0, 1.0], [0.5, 0.5]]])
    dense = TabularMDP(P, np.array([[5.0, 10.0], [-1.0, -np.inf]]), 0.95)
    # the same MDP as state-action pairs (the docstring's second form)
    pairs = TabularMDP.from_state_action_pairs(
        [5.0, 10.0, -1.0], [[0.5, 0.5], [0.0, 1.0], [0.0, 1.0]], 0.95, [0, 0, 1], [0, 1, 0]
    )
    assert dense.feasible.tolist() == pairs.feasible.tolist() == [[True, True], [True, False]]
    for mdp in (dense, pairs):
        for fn in SWEEPERS:
            res = fn(mdp) if fn is planning.linear_programming else fn(mdp, tol=1e-10)  # type: ignore[operator]
            np.testing.assert_allclose(res.V, [-60 / 7, -20.0], atol=1e-8)
            assert res.actions.tolist() == [0, 0]
            assert res.Q[1, 1] == -np.inf
        fh = planning.backward_induction(mdp, 3)
        assert np.all(fh.actions[:, 1] == 0)
    with pytest.raises(InvalidPolicy, match="action 1 in state 1, which is infeasible"):
        planning.evaluate_policy(dense, np.full((2, 2), 0.5))
    with pytest.raises(InvalidMDP, match="state 1 has no feasible action"):
        TabularMDP(P, np.array([[5.0, 10.0], [-np.inf, -np.inf]]), 0.95)
    with pytest.raises(InvalidMDP, match="listed more than once"):
        TabularMDP.from_state_action_pairs([1.0, 2.0], [[1.0], [1.0]], 0.9, [0, 0], [0, 0])


def test_infeasible_actions_match_quantecon_live() -> None:
    qe = pytest.importorskip("quantecon.markov")
    rng = np.random.default_rng(11)
    S, A = 30, 4
    mdp0 = random_mdp(11, S, A, 0.9)
    R = mdp0.r.copy()
    R[rng.random((S, A)) < 0.4] = -np.inf
    R[np.arange(S), rng.integers(0, A, size=S)] = rng.normal(size=S)  # one feasible at least
    mdp = TabularMDP(mdp0.P, R, 0.9)
    ddp = qe.DiscreteDP(R, mdp.dense_P(), 0.9)
    ref = ddp.solve(method="policy_iteration")
    for fn in SWEEPERS:
        res = fn(mdp) if fn is planning.linear_programming else fn(mdp, tol=1e-9)  # type: ignore[operator]
        np.testing.assert_allclose(res.V, ref.v, atol=1e-7)
        np.testing.assert_array_equal(res.actions, ref.sigma)
    # QuantEcon's own state-action-pair input of the same MDP
    s_idx, a_idx = np.nonzero(np.isfinite(R))
    pairs = TabularMDP.from_state_action_pairs(
        R[s_idx, a_idx], mdp.dense_P()[s_idx, a_idx], 0.9, s_idx, a_idx
    )
    np.testing.assert_allclose(planning.policy_iteration(pairs).V, ref.v, atol=1e-9)
