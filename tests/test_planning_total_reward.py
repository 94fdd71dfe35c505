"""gamma = 1: the total-reward criterion of stochastic shortest paths (Bertsekas & Tsitsiklis 1991)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from markovrl import planning
from markovrl.errors import ConvergenceError
from markovrl.mdp import TabularMDP
from markovrl.planning import total_reward

PLANNERS = (
    planning.value_iteration,
    planning.q_value_iteration,
    planning.policy_iteration,
    planning.modified_policy_iteration,
)


def toy(name: str, gamma: float, **kw: object) -> TabularMDP:
    return TabularMDP.from_gymnasium(gym.make(name, **kw), gamma)


@pytest.mark.parametrize("map_name", ["4x4", "8x8"])
def test_frozen_lake_at_gamma_one_is_the_best_success_probability(map_name: str) -> None:
    mdp = toy("FrozenLake-v1", 1.0, map_name=map_name)
    # cross-check: value iteration at gamma -> 1 (a contraction, its own guarantee)
    near = planning.value_iteration(mdp.with_gamma(1.0 - 1e-9), tol=1e-13, max_iter=10**6)
    for fn in PLANNERS:
        for backend in ("numba", "numpy"):
            res = fn(mdp, backend=backend)  # type: ignore[operator]
            assert res.converged and res.gamma == 1.0
            np.testing.assert_allclose(res.V, near.V, atol=1e-6)
            assert np.all(res.V >= 0) and np.all(res.V <= 1 + 1e-12)  # a probability
            # the policy returned is optimal: its exact value is V*
            v_pi = planning.evaluate_policy(mdp, res.policy)
            np.testing.assert_allclose(v_pi, res.V, atol=1e-9)
    if map_name == "4x4":
        # the start's best success probability is 14/17 (0.8235...), also found by the LP
        assert res.V[0] == pytest.approx(14 / 17, abs=1e-9)


def test_cliff_walking_at_gamma_one_is_minus_thirteen() -> None:
    mdp = toy("CliffWalking-v1", 1.0)
    for fn in PLANNERS:
        for backend in ("numba", "numpy"):
            res = fn(mdp, backend=backend)  # type: ignore[operator]
            assert res.converged
            assert res.V[36] == -13.0  # up, 11 x right, down
            # every state's V* is minus its shortest-path length to the goal (no cliff)
            row, col = np.divmod(np.arange(48), 12)
            dist = (3 - row) + (11 - col)
            free = (row < 3) | (col == 0)
            np.testing.assert_array_equal(
                res.V[free & (np.arange(48) != 36)], -dist[free & (np.arange(48) != 36)]
            )


def test_frozen_lake_always_up_at_gamma_one() -> None:
    mdp = toy("FrozenLake-v1", 1.0)
    up = np.zeros((16, 4))
    up[:, 3] = 1.0
    v = planning.evaluate_policy(mdp, up).reshape(4, 4)
    # "up" keeps the top row on the top row forever, at reward 0
    np.testing.assert_array_equal(v[0], 0.0)
    # by hand: V14 = 1/3 (goal) + V13 / 3 (left) + V10 / 3, V13 = V14 / 3, V10 = 0
    assert v[3, 2] == pytest.approx(3 / 8, abs=1e-12)
    assert v[3, 1] == pytest.approx(1 / 8, abs=1e-12)
    assert planning.evaluate_policy(mdp, up, method="iterative")[14] == pytest.approx(3 / 8)


def test_infinite_and_undefined_policy_values() -> None:
    # CliffWalking "always left": never reaches the goal, -1 per step for ever
    mdp = toy("CliffWalking-v1", 1.0)
    left = np.zeros((48, 4))
    left[:, 3] = 1.0
    v = planning.evaluate_policy(mdp, left)
    assert np.all(v[:47] == -np.inf) and v[47] == 0.0
    # a two-state cycle +1, -1 never ends: its total oscillates, undefined
    P = np.zeros((3, 1, 3))
    P[0, 0, 1] = P[1, 0, 0] = P[2, 0, 2] = 1.0
    cyc = TabularMDP(P, np.array([[1.0], [-1.0], [0.0]]), 1.0, terminal=[2])
    with pytest.raises(ConvergenceError, match="undefined"):
        planning.evaluate_policy(cyc, np.ones((3, 1)))
    # a +2 / -1 cycle is worth +inf, a state that may fall into it or into a -inf loop undefined
    P = np.zeros((5, 1, 5))
    P[0, 0, 1] = P[1, 0, 0] = 1.0  # +2 / -1 loop
    P[2, 0, 2] = 1.0  # -1 self-loop
    P[3, 0, [0, 2]] = 0.5
    P[4, 0, 4] = 1.0
    mix = TabularMDP(P, np.array([[2.0], [-1.0], [-1.0], [0.0], [0.0]]), 1.0, terminal=[4])
    with pytest.raises(ConvergenceError, match="state 3 may end in a loop worth \\+inf"):
        planning.evaluate_policy(mix, np.ones((5, 1)))


def test_positive_loop_is_refused_naming_the_state() -> None:
    P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
    mdp = TabularMDP(P, np.array([[1.0, 0.0], [0.0, 0.0]]), 1.0, terminal=[1])
    for fn in PLANNERS:
        with pytest.raises(ConvergenceError, match=r"from state 0 .* r\(s=0, a=0\) = 1 > 0"):
            fn(mdp)  # type: ignore[operator]
    # positive rewards on the way to termination are fine: 1 + 1/2 (expected), finite
    P2 = np.array([[[0.5, 0.5]], [[0.0, 1.0]]])
    ok = TabularMDP(P2, np.array([[1.0], [0.0]]), 1.0, terminal=[1])
    assert planning.value_iteration(ok).V[0] == pytest.approx(2.0)


def test_minus_infinity_states_and_zero_reward_components() -> None:
    # 0: a trap with a -1 self-loop (V* = -inf); 1, 2: a zero-reward loop that may exit to
    # the terminal state 4 with +1 from state 2; 3: may step into the trap (-inf) or into 1
    S, A = 5, 2
    P = np.zeros((S, A, S))
    P[0, :, 0] = 1.0
    P[1, 0, 2] = P[1, 1, 2] = 1.0
    P[2, 0, 1] = 1.0
    P[2, 1, 4] = 1.0
    P[3, 0, 0] = 1.0
    P[3, 1, 1] = 1.0
    P[4, :, 4] = 1.0
    R = np.zeros((S, A))
    R[0] = -1.0
    R[2, 1] = 1.0
    R[3, 0] = 5.0
    mdp = TabularMDP(P, R, 1.0, terminal=[4])
    st = total_reward.episodic_structure(mdp)
    assert st.minus_inf.tolist() == [True, False, False, False, False]
    assert st.zero_component[1] == st.zero_component[2] >= 0
    for fn in PLANNERS:
        res = fn(mdp)  # type: ignore[operator]
        assert res.V[0] == -np.inf
        np.testing.assert_allclose(res.V[1:], [1.0, 1.0, 1.0, 0.0])
        assert res.actions[2] == 1 and res.actions[3] == 1  # exit for +1; never the trap
        assert res.Q[3, 0] == -np.inf
    # the same loop whose exit costs 5: staying for ever (0) is optimal
    R[2, 1] = -5.0
    res = planning.policy_iteration(TabularMDP(P, R, 1.0, terminal=[4]))
    np.testing.assert_allclose(res.V[1:], [0.0, 0.0, 0.0, 0.0])
    res = planning.value_iteration(TabularMDP(P, R, 1.0, terminal=[4]))
    np.testing.assert_allclose(res.V[1:], [0.0, 0.0, 0.0, 0.0])


def test_no_terminal_state_at_gamma_one() -> None:
    # every reward 0: staying is worth 0; every reward negative: -inf everywhere
    P = np.full((3, 2, 3), 1 / 3)
    assert np.all(planning.value_iteration(TabularMDP(P, np.zeros((3, 2)), 1.0)).V == 0.0)
    res = planning.value_iteration(TabularMDP(P, -np.ones((3, 2)), 1.0))
    assert np.all(res.V == -np.inf)
