"""Tests of markovrl.mdp: the MDP (S, A, P, R, gamma) of text 1.3, returns (2.1), Gymnasium models."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from markovrl.errors import InvalidMDP, InvalidPolicy, NoModelError
from markovrl.mdp import TabularMDP, discounted_return
from markovrl.policies import uniform


def _two_state() -> tuple[np.ndarray, np.ndarray]:
    P = np.array([[[0.5, 0.5], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
    R = np.array([[1.0, 0.0], [0.0, 0.0]])
    return P, R


def _frozen_lake() -> tuple[gym.Env, TabularMDP]:
    env = gym.make("FrozenLake-v1", map_name="4x4", is_slippery=True)
    return env, TabularMDP.from_gymnasium(env, gamma=0.9)


# ----------------------------------------------------------------- validation
def test_bad_rows_are_named_by_state_action_and_sum() -> None:
    P, R = _two_state()
    P = P.copy()
    P[1, 0] = [0.2, 0.3]
    P[0, 1] = [0.7, 0.7]
    with pytest.raises(InvalidMDP) as exc:
        TabularMDP(P, R, gamma=0.9)
    msg = str(exc.value)
    assert "P[s=0, a=1] sums to 1.4, not 1" in msg
    assert "P[s=1, a=0] sums to 0.5, not 1" in msg
    assert "P[s=0, a=0]" not in msg and "P[s=1, a=1]" not in msg


def test_sparse_bad_row_is_named_too() -> None:
    P = sp.csr_matrix(np.array([[0.5, 0.5], [0.0, 1.0], [0.0, 0.25], [0.0, 1.0]]))
    with pytest.raises(InvalidMDP, match=r"P\[s=1, a=0\] sums to 0.25, not 1"):
        TabularMDP(P, np.zeros((2, 2)), gamma=0.5)


@pytest.mark.parametrize("gamma", [1.2, -0.1, float("nan"), float("inf")])
def test_gamma_outside_unit_interval_is_refused(gamma: float) -> None:
    P, R = _two_state()
    with pytest.raises(InvalidMDP, match=r"gamma=.* is outside \[0, 1\]"):
        TabularMDP(P, R, gamma=gamma)


def test_gamma_on_the_edges_is_accepted() -> None:
    P, R = _two_state()
    assert TabularMDP(P, R, gamma=0.0).gamma == 0.0
    assert TabularMDP(P, R, gamma=1.0).gamma == 1.0


@pytest.mark.parametrize(
    ("P", "R", "needle"),
    [
        (
            np.ones((2, 2)) / 2,
            np.zeros((2, 2)),
            r"dense P must have shape \(S, A, S\); got \(2, 2\)",
        ),
        (np.ones((2, 2, 3)) / 3, np.zeros((2, 2)), r"dense P must have shape \(S, A, S\)"),
        (None, np.zeros((3, 2)), r"R must have shape \(S, A\) = \(2, 2\)"),
        (None, np.zeros((2, 2, 3)), r"\(S, A, S\) = \(2, 2, 2\); got \(2, 2, 3\)"),
        (
            sp.csr_matrix(np.ones((3, 2)) / 2),
            np.zeros((1, 2)),
            r"sparse P must have shape \(S\*A, S\)",
        ),
        (
            np.array([[[1.5, -0.5], [0, 1]], [[0, 1], [0, 1]]]),
            np.zeros((2, 2)),
            r"P\[s=0, a=0\] has a negative probability -0.5 for s'=1",
        ),
        (
            np.array([[[np.nan, 1], [0, 1]], [[0, 1], [0, 1]]]),
            np.zeros((2, 2)),
            "NaN or infinite",
        ),
        (None, np.array([[np.inf, 0], [0, 0]]), r"R contains NaN or \+inf"),
    ],
)
def test_shape_and_value_errors(P: object, R: np.ndarray, needle: str) -> None:
    if P is None:
        P = _two_state()[0]
    with pytest.raises(InvalidMDP, match=needle):
        TabularMDP(P, R, gamma=0.9)


def test_terminal_and_initial_checks() -> None:
    P, R = _two_state()
    with pytest.raises(InvalidMDP, match=r"terminal states must be in 0..1; got \[2\]"):
        TabularMDP(P, R, 0.9, terminal=[2])
    with pytest.raises(InvalidMDP, match=r"terminal mask must have shape \(2,\)"):
        TabularMDP(P, R, 0.9, terminal=np.array([True, False, False]))
    with pytest.raises(InvalidMDP, match=r"initial state 5 is not in 0\.\.1"):
        TabularMDP(P, R, 0.9, initial=5)
    mdp = TabularMDP(P, R, 0.9, terminal=[1])
    np.testing.assert_array_equal(mdp.initial, [1.0, 0.0])  # uniform over non-terminal


def test_policy_validation_names_the_state() -> None:
    P, R = _two_state()
    mdp = TabularMDP(P, R, 0.9)
    with pytest.raises(InvalidPolicy, match=r"shape \(S, A\) = \(2, 2\)"):
        mdp.check_policy(np.ones((3, 2)) / 2)
    with pytest.raises(InvalidPolicy, match=r"pi\(\. \| s=1\) sums to 0.8, not 1"):
        mdp.check_policy([[0.5, 0.5], [0.4, 0.4]])


def test_expected_reward_from_transition_rewards() -> None:
    # R(s, a, s') given: r(s, a) = sum_s' P(s'|s,a) R(s,a,s')  (text 2.2)
    P, _ = _two_state()
    R3 = np.zeros((2, 2, 2))
    R3[0, 0] = [10.0, -2.0]
    mdp = TabularMDP(P, R3, 0.9)
    assert mdp.r[0, 0] == pytest.approx(0.5 * 10 - 0.5 * 2)
    assert mdp.r[1].tolist() == [0.0, 0.0]


# ----------------------------------------------------------------- Gymnasium models
def test_frozen_lake_model_sums_duplicate_next_states() -> None:
    env, mdp = _frozen_lake()
    model = env.unwrapped.P
    assert (mdp.n_states, mdp.n_actions) == (16, 4)
    P = mdp.dense_P()
    # slippery left from the corner 0 slides up, left or down with 1/3 each; up and left
    # hit walls, so the model lists next state 0 twice, which must add to 2/3
    assert [s2 for _, s2, _, _ in model[0][0]].count(0) == 2
    assert P[0, 0, 0] == pytest.approx(2 / 3)
    assert P[0, 0, 4] == pytest.approx(1 / 3)
    ref = np.zeros((16, 4, 16))
    rew = np.zeros((16, 4))
    for s in range(16):
        for a in range(4):
            for p, s2, r, _ in model[s][a]:
                ref[s, a, s2] += p
                rew[s, a] += p * r
    np.testing.assert_allclose(P, ref, atol=1e-15)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(mdp.r, rew, atol=1e-15)
    # holes and the goal terminate
    assert np.flatnonzero(mdp.terminal).tolist() == [5, 7, 11, 12, 15]
    assert mdp.initial[0] == 1.0
    # reaching the goal from 14 moving right: 1/3 straight there, reward 1 on that move
    assert mdp.r[14, 2] == pytest.approx(1 / 3)


def test_cliff_walking_model() -> None:
    env = gym.make("CliffWalking-v1")
    mdp = TabularMDP.from_gymnasium(env, gamma=1.0)
    assert (mdp.n_states, mdp.n_actions) == (48, 4)
    P = mdp.dense_P()
    np.testing.assert_allclose(P.sum(axis=2), 1.0)
    assert set(np.unique(P)) <= {0.0, 1.0}  # deterministic
    assert np.flatnonzero(mdp.terminal).tolist() == [47]
    # from the start (36), right (1) steps into the cliff: -100 and back to the start
    assert mdp.r[36, 1] == -100.0 and P[36, 1, 36] == 1.0
    assert mdp.r[36, 0] == -1.0 and P[36, 0, 24] == 1.0  # up
    # the shortest path (up, 11 x right, down) returns -13
    s, total = 36, 0.0
    rng = np.random.default_rng(0)
    for a in [0] + [1] * 11 + [2]:
        s, r, done = mdp.step(s, a, rng)
        total += r
    assert (s, done, total) == (47, True, -13.0)


def test_env_without_model_is_refused() -> None:
    env = gym.make("CartPole-v1")
    with pytest.raises(NoModelError, match="CartPole-v1 has no exact model"):
        TabularMDP.from_gymnasium(env)


# ----------------------------------------------------------------- the induced chain
def test_induced_chain_is_P_pi() -> None:
    _, mdp = _frozen_lake()
    rng = np.random.default_rng(3)
    w = rng.random((16, 4))
    pi = w / w.sum(axis=1, keepdims=True)
    chain = mdp.induced_chain(pi)
    expected = np.einsum("sa,sat->st", pi, mdp.dense_P())
    np.testing.assert_allclose(chain.dense(), expected, atol=1e-15)
    np.testing.assert_allclose(mdp.P_pi(pi).toarray(), expected, atol=1e-15)
    np.testing.assert_allclose(mdp.r_pi(pi), (pi * mdp.r).sum(axis=1))
    # the chain's absorption probability into the goal is the value of the policy
    # for "reward 1 at the goal, gamma = 1": two floors of the library agree
    ab = chain.absorption_probabilities()
    goal = ab.probabilities[:, [15 in c for c in ab.classes].index(True)]
    T = list(ab.transient)
    Ppi = expected
    v = np.linalg.solve(np.eye(len(T)) - Ppi[np.ix_(T, T)], Ppi[T, 15])
    np.testing.assert_allclose(goal, v, atol=1e-12)
    assert set(chain.absorbing_states) == {5, 7, 11, 12, 15}


def test_induced_chain_makes_terminal_states_absorbing() -> None:
    P, R = _two_state()
    P = P.copy()
    P[1] = [[1.0, 0.0], [1.0, 0.0]]  # terminal state 1 would jump back to 0
    mdp = TabularMDP(P, R, 0.9, terminal=[1])
    chain = mdp.induced_chain(uniform(2, 2))
    np.testing.assert_allclose(chain.dense(), [[0.25, 0.75], [0.0, 1.0]])
    assert chain.absorbing_states == (1,)


# ----------------------------------------------------------------- trajectories, returns
def test_trajectory_reproducible_with_a_seed() -> None:
    _, mdp = _frozen_lake()
    pi = uniform(16, 4)
    a = mdp.sample_trajectory(pi, np.random.default_rng(11))
    b = mdp.sample_trajectory(pi, np.random.default_rng(11))
    for field in ("states", "actions", "rewards"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.terminated == b.terminated
    assert a.states[0] == 0 and len(a.states) == len(a.actions) + 1 == len(a.rewards) + 1
    if a.terminated:
        assert mdp.terminal[a.states[-1]] and not mdp.terminal[a.states[:-1]].any()
    # every transition in it is possible under the model
    P = mdp.dense_P()
    for s, act, s2 in zip(a.states[:-1], a.actions, a.states[1:], strict=True):
        assert P[s, act, s2] > 0
    # rewards: 1 only on arriving at the goal
    np.testing.assert_array_equal(a.rewards, (a.states[1:] == 15).astype(float))
    np.testing.assert_allclose(a.returns(0.9), discounted_return(a.rewards, 0.9))
    many = [mdp.sample_trajectory(pi, np.random.default_rng(k)) for k in range(5)]
    assert len({tuple(t.states) for t in many}) > 1


def test_step_frequencies_match_P() -> None:
    _, mdp = _frozen_lake()
    rng = np.random.default_rng(0)
    s, a, n = 6, 1, 6000  # state 6, down: 1/3 each to 5 (hole), 10, 7 (hole)
    nxt, probs, _ = mdp.next_state_distribution(s, a)
    counts = {int(k): 0 for k in nxt}
    for _ in range(n):
        s2, _, _ = mdp.step(s, a, rng)
        counts[s2] += 1
    observed = np.array([counts[int(k)] for k in nxt], dtype=float)
    expected = n * probs
    chi2 = float(((observed - expected) ** 2 / expected).sum())
    assert chi2 < 18.4  # chi-square, 2 dof: P(> 18.4) = 1e-4
    assert sorted(counts) == [5, 7, 10]


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-100, 100, allow_nan=False), min_size=0, max_size=30),
    st.floats(0.0, 1.0),
)
def test_discounted_return_recursion_and_direct_sum(rewards: list[float], gamma: float) -> None:
    G = discounted_return(rewards, gamma)
    assert G.shape == (len(rewards),)
    r = np.asarray(rewards)
    for t in range(len(rewards)):
        nxt = G[t + 1] if t + 1 < len(rewards) else 0.0
        assert G[t] == pytest.approx(r[t] + gamma * nxt, abs=1e-9)
        direct = sum(gamma**k * r[t + k] for k in range(len(rewards) - t))
        assert G[t] == pytest.approx(direct, rel=1e-9, abs=1e-7)


def test_discounted_return_text_example_and_gamma_check() -> None:
    np.testing.assert_allclose(discounted_return([0, 0, 1], 0.9), [0.81, 0.9, 1.0])
    with pytest.raises(InvalidMDP, match=r"gamma=1.5 is outside \[0, 1\]"):
        discounted_return([1.0], 1.5)
