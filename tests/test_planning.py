"""Dynamic programming against closed forms, independent dense solves and the stopping rule."""

from __future__ import annotations

from itertools import product

import gymnasium as gym
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from markovrl import bellman, planning
from markovrl.errors import (
    InvalidMDP,
    InvalidPolicy,
    NoModelError,
    ValidationError,
)
from markovrl.mdp import TabularMDP
from markovrl.planning import kernels
from markovrl.planning.common import Model


def random_mdp(
    seed: int, S: int, A: int, gamma: float, n_terminal: int = 0, branching: int = 3
) -> TabularMDP:
    """A random sparse MDP: each (s, a) reaches ``branching`` random states."""
    rng = np.random.default_rng(seed)
    P = np.zeros((S, A, S))
    for s, a in product(range(S), range(A)):
        nxt = rng.choice(S, size=min(branching, S), replace=False)
        P[s, a, nxt] = rng.dirichlet(np.ones(nxt.size))
    R = rng.normal(size=(S, A, S))
    return TabularMDP(P, R, gamma, terminal=list(range(S - n_terminal, S)))


def best_deterministic_value(mdp: TabularMDP) -> np.ndarray:
    """V* by enumerating every deterministic policy with numpy.linalg (tiny MDPs only)."""
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.dense_P()
    keep = ~mdp.terminal
    best = np.full(S, -np.inf)
    for acts in product(range(A), repeat=S):
        Pp = P[np.arange(S), list(acts)] * keep[None, :] * keep[:, None]
        rp = mdp.r[np.arange(S), list(acts)] * keep
        best = np.maximum(best, np.linalg.solve(np.eye(S) - mdp.gamma * Pp, rp))
    return best


# --------------------------------------------------------------------------- closed forms
def puterman_two_state(gamma: float) -> TabularMDP:
    """Puterman (1994) section 3.1: s1 has a11 (reward 5, stay or move with 1/2 each) and
    a12 (reward 10, move to s2); s2 has a21 (reward -1, stay). A missing action is a copy."""
    P = np.array([[[0.5, 0.5], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
    R = np.array([[5.0, 10.0], [-1.0, -1.0]])
    return TabularMDP(P, R, gamma)


@pytest.mark.parametrize("method", planning.METHODS)
def test_puterman_two_state_example_within_eps_over_2(method: str) -> None:
    gamma, tol = 0.95, 1e-4
    v2 = -1 / (1 - gamma)  # -20
    v1 = max((5 + gamma * 0.5 * v2) / (1 - gamma * 0.5), 10 + gamma * v2)  # a11: -8.5714
    res = planning.solve(puterman_two_state(gamma), method, tol=tol)  # type: ignore[arg-type]
    assert res.converged
    np.testing.assert_allclose(res.V, [v1, v2], atol=tol / 2)
    assert res.actions[0] == 0


def test_we_do_not_stop_early_like_the_span_rule() -> None:
    """pymdptoolbox's small() example at gamma 0.99: its span rule stops at V = [150.9, 144.7];
    the true value is [392.3, 386.2]. Our rule stops within tol/2 of it."""
    P_atoms = np.array([[[0.5, 0.5], [0.8, 0.2]], [[0.0, 1.0], [0.1, 0.9]]])  # [a, s, s']
    R = np.array([[5.0, 10.0], [-1.0, 2.0]])
    mdp = TabularMDP(P_atoms.transpose(1, 0, 2), R, 0.99)
    v_star = best_deterministic_value(mdp)
    np.testing.assert_allclose(v_star, [392.299107, 386.160714], atol=1e-5)
    tol = 0.01
    for sweep in ("gauss-seidel", "jacobi"):
        res = planning.value_iteration(mdp, tol=tol, sweep=sweep)  # type: ignore[arg-type]
        assert np.max(np.abs(res.V - v_star)) < tol / 2
        assert np.max(np.abs(planning.evaluate_policy(mdp, res.policy) - v_star)) < tol


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_greedy_policy_is_tol_optimal_on_random_mdps(gamma: float) -> None:
    for seed in range(3):
        mdp = random_mdp(seed, 5, 3, gamma, n_terminal=1)
        v_star = best_deterministic_value(mdp)
        tol = 1e-3
        for sweep in ("gauss-seidel", "jacobi"):
            res = planning.value_iteration(mdp, tol=tol, sweep=sweep)  # type: ignore[arg-type]
            assert np.max(np.abs(res.V - v_star)) < tol / 2
            v_pi = planning.evaluate_policy(mdp, res.policy)
            assert np.all(v_pi >= v_star - tol)


def test_episodic_gamma_one_closed_form() -> None:
    """A corridor 0..4 into terminal 4: action 0 moves right (reward -1); action 1 moves with
    probability 1/2 (reward -0.2), i.e. -0.4 per cell in expectation: V*(s) = -0.4 (4 - s)."""
    S = 5
    P = np.zeros((S, 2, S))
    for s in range(S - 1):
        P[s, 0, s + 1] = 1.0
        P[s, 1, s] = P[s, 1, s + 1] = 0.5
    P[S - 1, :, S - 1] = 1.0
    R = np.array([[-1.0, -0.2]] * S)
    mdp = TabularMDP(P, R, 1.0, terminal=[S - 1])
    expected = -0.4 * (4 - np.arange(S))
    for method in planning.METHODS:
        res = planning.solve(mdp, method, tol=1e-8)  # type: ignore[arg-type]
        np.testing.assert_allclose(res.V, expected, atol=1e-6)
        assert res.actions[:4].tolist() == [1, 1, 1, 1]


# --------------------------------------------------------------------------- agreement
@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    S=st.integers(1, 12),
    A=st.integers(1, 4),
    gamma=st.floats(0.0, 0.97),
    n_terminal=st.integers(0, 2),
)
def test_value_and_policy_iteration_agree(
    seed: int, S: int, A: int, gamma: float, n_terminal: int
) -> None:
    mdp = random_mdp(seed, S, A, gamma, n_terminal=min(n_terminal, S))
    tol = 1e-6
    vi = planning.value_iteration(mdp, tol=tol, sweep="gauss-seidel")
    vi_j = planning.value_iteration(mdp, tol=tol, sweep="jacobi")
    pi = planning.policy_iteration(mdp)
    pi_cold = planning.policy_iteration(mdp, warm_start=0)
    mpi = planning.modified_policy_iteration(mdp, tol=tol, m=5)
    mpi_j = planning.modified_policy_iteration(mdp, tol=tol, m=5, sweep="jacobi")
    qvi = planning.q_value_iteration(mdp, tol=tol, sweep="gauss-seidel")
    qvi_j = planning.q_value_iteration(mdp, tol=tol, sweep="jacobi")
    assert pi.converged and vi.converged and vi_j.converged
    for res in (vi, vi_j, mpi, mpi_j, qvi, qvi_j):
        np.testing.assert_allclose(res.V, pi.V, atol=tol / 2)
    np.testing.assert_allclose(pi_cold.V, pi.V, atol=1e-8)
    # Gauss-Seidel stops only on a certified Jacobi change
    assert qvi.sweeps[-1] == "jacobi" and qvi.residuals[-1] < planning_threshold(tol, gamma)
    assert vi.sweeps[-1] == "jacobi-span" or (
        vi.sweeps[-1] == "jacobi" and vi.residuals[-1] < planning_threshold(tol, gamma)
    )
    assert set(vi_j.sweeps) <= {"jacobi", "jacobi-span"}
    if mdp.terminal.any():  # the span rule is for models without terminal states
        assert "jacobi-span" not in vi.sweeps + vi_j.sweeps
    # every greedy policy found is tol-optimal
    for res in (vi, vi_j, mpi, qvi, qvi_j):
        assert np.all(planning.evaluate_policy(mdp, res.policy) >= pi.V - tol)


def planning_threshold(tol: float, gamma: float) -> float:
    from markovrl.planning.common import stop_threshold

    return stop_threshold(tol, gamma)


def test_gauss_seidel_stops_only_after_a_jacobi_certificate() -> None:
    """Every Jacobi sweep but the last failed the rule (so sweeping went on); the last one
    met it; no run ends on a Gauss-Seidel sweep. The kinds are recorded per sweep."""
    for seed, gamma in product(range(6), (0.9, 0.99)):
        mdp = random_mdp(seed, 30, 3, gamma, n_terminal=1, branching=5)
        tol = 1e-6
        thr = planning_threshold(tol, gamma)
        res = planning.value_iteration(mdp, tol=tol)  # default: Gauss-Seidel
        kinds = np.array(res.sweeps)
        assert kinds.shape == res.residuals.shape and kinds[0] == "gauss-seidel"
        jac = np.flatnonzero(kinds == "jacobi")
        assert jac[-1] == kinds.size - 1 and res.residuals[-1] < thr
        assert np.all(res.residuals[jac[:-1]] >= thr)
        ref = planning.value_iteration(mdp, tol=tol, sweep="jacobi")
        assert res.iterations < ref.iterations  # fewer sweeps for the same guarantee
        np.testing.assert_allclose(res.V, ref.V, atol=tol)


@pytest.mark.parametrize("gamma", [0.0, 0.6, 0.95])
def test_exact_evaluation_equals_iterative(gamma: float) -> None:
    mdp = random_mdp(7, 30, 3, gamma, n_terminal=2)
    pi = np.random.default_rng(3).dirichlet(np.ones(3), size=30)
    exact = planning.evaluate_policy(mdp, pi, method="exact")
    for backend in ("numba", "numpy"):
        it = planning.evaluate_policy(mdp, pi, method="iterative", tol=1e-10, backend=backend)  # type: ignore[arg-type]
        np.testing.assert_allclose(it, exact, atol=1e-8)
    assert np.all(exact[mdp.terminal] == 0.0)


def test_exact_evaluation_krylov_path_matches_direct(monkeypatch: pytest.MonkeyPatch) -> None:
    mdp = random_mdp(11, 200, 2, 0.9, n_terminal=3)
    pi = np.full((200, 2), 0.5)
    direct = planning.evaluate_policy(mdp, pi)
    from markovrl.planning import evaluation

    monkeypatch.setattr(evaluation, "DIRECT_SOLVE_MAX_STATES", 10)
    krylov = planning.evaluate_policy(mdp, pi, tol=1e-9)
    np.testing.assert_allclose(krylov, direct, atol=1e-9)


def test_v_pi_is_sum_of_pi_times_q_pi() -> None:
    mdp = random_mdp(5, 20, 4, 0.9, n_terminal=2)
    pi = np.random.default_rng(0).dirichlet(np.ones(4), size=20)
    res = planning.policy_evaluation(mdp, pi)
    np.testing.assert_allclose(bellman.v_from_q(res.Q, pi), res.V, atol=1e-10)
    # and Q^pi satisfies its own Bellman expectation equation
    q2 = bellman.bellman_expectation_q(mdp.r, mdp.gamma, mdp.P, res.Q, pi, mdp.terminal)
    np.testing.assert_allclose(q2[~mdp.terminal], res.Q[~mdp.terminal], atol=1e-10)


def test_dense_and_sparse_models_give_the_same_solution() -> None:
    mdp = random_mdp(2, 15, 3, 0.9, n_terminal=1)
    dense = TabularMDP(mdp.dense_P(), mdp.r, 0.9, terminal=mdp.terminal)
    R = mdp.P.copy()
    R.data = mdp.transition_rewards
    sparse = TabularMDP(sp.csr_matrix(mdp.P), R, 0.9, terminal=mdp.terminal)
    a = planning.value_iteration(dense, tol=1e-8)
    b = planning.value_iteration(sparse, tol=1e-8)
    c = planning.value_iteration(sparse, tol=1e-8, backend="numpy")
    np.testing.assert_allclose(a.V, b.V, atol=1e-8)
    np.testing.assert_allclose(b.V, c.V, atol=1e-12)
    assert a.actions.tolist() == b.actions.tolist() == c.actions.tolist()
    # the pure backups accept the dense (S, A, S) model too
    q_dense = bellman.q_backup(mdp.r, 0.9, mdp.dense_P(), b.V, mdp.terminal)
    np.testing.assert_allclose(q_dense[~mdp.terminal], b.Q[~mdp.terminal], atol=1e-12)


# --------------------------------------------------------------------------- Gymnasium models
def dense_toy_text(env: gym.Env, gamma: float) -> np.ndarray:  # type: ignore[type-arg]
    """V* of a toy-text env from its P dict, independently of TabularMDP (numpy.linalg PI)."""
    u = env.unwrapped
    S, A = u.observation_space.n, u.action_space.n  # type: ignore[attr-defined]
    P = np.zeros((S, A, S))
    r = np.zeros((S, A))
    terminal = np.zeros(S, dtype=bool)
    for s in range(S):
        for a in range(A):
            for p, s2, rew, done in u.P[s][a]:  # type: ignore[attr-defined]
                P[s, a, s2] += p
                r[s, a] += p * rew
                terminal[s2] |= bool(done)
    keep = ~terminal
    acts = np.zeros(S, dtype=int)
    for _ in range(200):
        Pp = P[np.arange(S), acts] * keep[None, :]
        v = np.linalg.solve(np.eye(S) - gamma * Pp * keep[:, None], r[np.arange(S), acts] * keep)
        q = r + gamma * P @ (v * keep)
        new = np.where(q.max(axis=1) > q[np.arange(S), acts] + 1e-12, q.argmax(axis=1), acts)
        if np.array_equal(new, acts):
            return np.where(terminal, 0.0, v)
        acts = new
    raise AssertionError("dense policy iteration did not settle")


@pytest.mark.parametrize("map_name", ["4x4", "8x8"])
@pytest.mark.parametrize("slippery", [True, False])
def test_frozenlake_against_independent_dense_solve(map_name: str, slippery: bool) -> None:
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=slippery)
    gamma = 0.95
    v_star = dense_toy_text(env, gamma)
    mdp = TabularMDP.from_gymnasium(env, gamma)
    tol = 1e-7
    for sweep in ("gauss-seidel", "jacobi"):
        vi = planning.value_iteration(mdp, tol=tol, sweep=sweep)  # type: ignore[arg-type]
        np.testing.assert_allclose(vi.V, v_star, atol=tol / 2)
    pi = planning.policy_iteration(mdp)
    np.testing.assert_allclose(pi.V, v_star, atol=1e-9)
    assert vi.V[0] > 0  # the goal is reachable from the start


def test_frozenlake_greedy_policy_reaches_goal() -> None:
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=False)
    mdp = TabularMDP.from_gymnasium(env, 0.9)
    res = planning.value_iteration(mdp)
    obs, _ = env.reset(seed=0)
    total = 0.0
    for _ in range(100):
        obs, r, term, trunc, _ = env.step(int(res.actions[obs]))
        total += float(r)
        if term or trunc:
            break
    assert total == 1.0
    assert res.V[0] == pytest.approx(0.9**13, abs=1e-6)  # 14 moves to the goal, reward 1


def test_gridmaze_greedy_policy_reaches_goal() -> None:
    try:
        env = gym.make("markovrl/GridMaze-v0")
    except gym.error.Error:
        pytest.skip("markovrl/GridMaze-v0 is not registered")
    mdp = TabularMDP.from_gymnasium(env, 0.9)
    res = planning.value_iteration(mdp)
    obs, _ = env.reset(seed=0)
    for _ in range(200):
        obs, _r, term, trunc, _ = env.step(int(res.actions[int(obs)]))
        if term or trunc:
            break
    assert term and mdp.terminal[int(obs)]
    pi = planning.policy_iteration(mdp)
    np.testing.assert_allclose(pi.V, res.V, atol=1e-6)


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_span_rule_stops_early_with_the_same_guarantee(gamma: float) -> None:
    # MacQueen's bounds: min(LV - V) and max(LV - V) bracket V* - LV within gamma / (1 - gamma);
    # on a fast-mixing random MDP their span shrinks far faster than the sup-norm change
    mdp = random_mdp(4, 300, 3, gamma, branching=5)
    tol = 1e-6
    star = planning.policy_iteration(mdp, tol=1e-12)
    sup_sweeps = np.log(planning_threshold(tol, gamma) / 10) / np.log(gamma)
    for sweep in ("jacobi", "auto"):  # auto: Jacobi, the model has no terminal state
        res = planning.value_iteration(mdp, tol=tol, sweep=sweep)  # type: ignore[arg-type]
        assert res.sweeps[-1] == "jacobi-span" and res.iterations < sup_sweeps / 3
        assert set(res.sweeps[:-1]) == {"jacobi"}
        assert np.abs(res.V - star.V).max() < tol / 2
        assert np.all(planning.evaluate_policy(mdp, res.policy) >= star.V - tol)
    assert planning.value_iteration(mdp, backend="numpy", tol=tol).sweeps[-1] == "jacobi-span"


# --------------------------------------------------------------------------- kernels
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernels_match_the_pure_bellman_functions(seed: int) -> None:
    mdp = random_mdp(seed, 40, 3, 0.9, n_terminal=4, branching=4)
    m = Model(mdp)
    rng = np.random.default_rng(seed)
    v = np.where(mdp.terminal, 0.0, rng.normal(size=40))
    blocks = kernels.n_blocks(40)
    nt = ~mdp.terminal

    out = np.empty(40)
    bounds = np.zeros(2)
    d = kernels.optimality_sweep(
        m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, v, out, blocks, False, bounds
    )
    ref = np.where(nt, bellman.bellman_optimality_v(mdp.r, 0.9, mdp.P, v, mdp.terminal), 0.0)
    np.testing.assert_allclose(out, ref, rtol=1e-13, atol=1e-13)
    assert d == pytest.approx(np.max(np.abs(ref - v)), rel=1e-12)
    np.testing.assert_allclose(bounds, [np.min(ref - v), np.max(ref - v)], rtol=1e-12)
    # the fixed-width (ELL) copy of P: the same sums, bit for bit
    assert m.ell is not None and m.ell[0].shape == (120, 4)
    out_ell = np.empty(40)
    bounds_ell = np.zeros(2)
    d_ell = kernels.optimality_sweep_ell(
        m.ell[0], m.ell[1], m.r, m.nonterminal, 0.9, v, out_ell, blocks, bounds_ell
    )
    np.testing.assert_array_equal(out_ell, out)
    assert d_ell == d and np.array_equal(bounds_ell, bounds)
    v_gs, v_gs_ell = v.copy(), v.copy()
    for forward in (True, False):
        a = kernels.optimality_gs_sweep(
            m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, v_gs, forward, False
        )
        b = kernels.optimality_gs_sweep_ell(
            m.ell[0], m.ell[1], m.r, m.nonterminal, 0.9, v_gs_ell, forward
        )
        assert a == b
    np.testing.assert_array_equal(v_gs, v_gs_ell)

    pi = rng.dirichlet(np.ones(3), size=40)
    kernels.expectation_sweep(
        m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, pi, v, out, blocks
    )
    ref = np.where(nt, bellman.bellman_expectation_v(mdp.r, 0.9, mdp.P, v, pi, mdp.terminal), 0.0)
    np.testing.assert_allclose(out, ref, rtol=1e-13, atol=1e-13)

    acts = rng.integers(0, 3, size=40)
    kernels.policy_sweep(m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, acts, v, out, blocks)
    one_hot = np.eye(3)[acts]
    ref = np.where(
        nt, bellman.bellman_expectation_v(mdp.r, 0.9, mdp.P, v, one_hot, mdp.terminal), 0.0
    )
    np.testing.assert_allclose(out, ref, rtol=1e-13, atol=1e-13)

    q = np.empty((40, 3))
    v_any = rng.normal(size=40)  # q_from_v must ignore terminal successors' values
    kernels.q_from_v(m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, v_any, q)
    np.testing.assert_allclose(
        q, bellman.q_backup(mdp.r, 0.9, mdp.P, v_any, mdp.terminal), rtol=1e-13, atol=1e-13
    )

    qq = rng.normal(size=(40, 3))
    qn = np.empty_like(qq)
    kernels.optimality_q_sweep(
        m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, qq.max(axis=1), qq, qn, blocks
    )
    np.testing.assert_allclose(
        qn,
        bellman.bellman_optimality_q(mdp.r, 0.9, mdp.P, qq, mdp.terminal),
        rtol=1e-13,
        atol=1e-13,
    )

    new = np.empty(40, dtype=np.int64)
    kernels.improve(m.indptr, m.indices, m.data, m.r, m.nonterminal, 0.9, v, acts, new, 0.0)
    greedy = np.argmax(bellman.q_backup(mdp.r, 0.9, mdp.P, v, mdp.terminal), axis=1)
    assert np.array_equal(new[nt], greedy[nt])


@pytest.mark.parametrize("forward", [True, False])
def test_gauss_seidel_kernels_match_the_pure_backup_state_by_state(forward: bool) -> None:
    """In place: state s is backed up (by the pure function) from the values already updated
    earlier in the sweep's order and the old ones elsewhere."""
    S, A, g = 40, 3, 0.9
    mdp = random_mdp(5, S, A, g, n_terminal=4, branching=4)
    m = Model(mdp)
    rng = np.random.default_rng(1)
    v0 = np.where(mdp.terminal, 0.0, rng.normal(size=S))
    order = range(S) if forward else range(S - 1, -1, -1)
    acts = rng.integers(0, A, size=S)
    one_hot = np.eye(A)[acts]
    ref_v, ref_p = v0.copy(), v0.copy()
    for s in order:
        ref_v[s] = (
            0.0
            if mdp.terminal[s]
            else bellman.bellman_optimality_v(mdp.r, g, mdp.P, ref_v, mdp.terminal)[s]
        )
        ref_p[s] = (
            0.0
            if mdp.terminal[s]
            else bellman.bellman_expectation_v(mdp.r, g, mdp.P, ref_p, one_hot, mdp.terminal)[s]
        )
    v = v0.copy()
    d = kernels.optimality_gs_sweep(
        m.indptr, m.indices, m.data, m.r, m.nonterminal, g, v, forward, False
    )
    np.testing.assert_allclose(v, ref_v, rtol=1e-13, atol=1e-13)
    assert d == pytest.approx(np.max(np.abs(ref_v - v0)), rel=1e-12)
    v = v0.copy()
    kernels.policy_gs_sweep(m.indptr, m.indices, m.data, m.r, m.nonterminal, g, acts, v, forward)
    np.testing.assert_allclose(v, ref_p, rtol=1e-13, atol=1e-13)
    # Q: row s from max_a' Q of the rows already updated
    q0 = rng.normal(size=(S, A))
    ref_q = q0.copy()
    for s in order:
        ref_q[s] = bellman.q_backup(mdp.r, g, mdp.P, ref_q.max(axis=1), mdp.terminal)[s]
    q, vq = q0.copy(), q0.max(axis=1)
    kernels.optimality_q_gs_sweep(
        m.indptr, m.indices, m.data, m.r, m.nonterminal, g, vq, q, forward
    )
    np.testing.assert_allclose(q, ref_q, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(vq, ref_q.max(axis=1), rtol=1e-13, atol=1e-13)


def deterministic_grid(n: int, gamma: float) -> TabularMDP:
    """An n x n grid, 8 moves, -1 a move, bumping the border stays, goal (terminal) at the end."""
    S, A = n * n, 8
    rows, cols = np.divmod(np.arange(S), n)
    nxt = np.empty((S, A), dtype=np.int64)
    moves = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, 1), (1, 1), (1, -1), (-1, -1)]
    for a, (dr, dc) in enumerate(moves):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < n) & (c2 >= 0) & (c2 < n)
        nxt[:, a] = np.where(ok, r2 * n + c2, np.arange(S))
    nxt[S - 1] = S - 1
    P = sp.csr_matrix((np.ones(S * A), nxt.ravel(), np.arange(S * A + 1)), shape=(S * A, S))
    R = np.full((S, A), -1.0)
    return TabularMDP(P, R, gamma, terminal=[S - 1])


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_deterministic_fast_paths_match_the_general_ones(gamma: float) -> None:
    n = 12
    mdp = deterministic_grid(n, gamma)
    assert Model(mdp).deterministic
    vi = planning.value_iteration(mdp, tol=1e-9)
    ref = planning.value_iteration(mdp, tol=1e-9, backend="numpy")
    np.testing.assert_allclose(vi.V, ref.V, atol=1e-12)
    # costs from V0 = 0 (above V*): stale optimistic values shrink one ring a sweep either
    # way, so Gauss-Seidel needs no more sweeps than Jacobi here (plus its certificate)
    assert vi.iterations <= ref.iterations + 1
    pi_cold = planning.policy_iteration(mdp, warm_start=0)
    pi_warm = planning.policy_iteration(mdp)
    assert pi_warm.iterations < pi_cold.iterations  # same optimal values, fewer steps
    np.testing.assert_allclose(pi_warm.V, pi_cold.V, atol=1e-12)
    # closed form: d king moves to the goal cost sum_{k<d} gamma^k
    rows, cols = np.divmod(np.arange(n * n), n)
    d = np.maximum(n - 1 - rows, n - 1 - cols)
    np.testing.assert_allclose(vi.V, -(1 - gamma**d) / (1 - gamma), atol=1e-9)
    pi = planning.policy_iteration(mdp)  # functional-graph evaluation
    pi_ref = planning.policy_iteration(mdp, backend="numpy")
    np.testing.assert_allclose(pi.V, vi.V, atol=1e-9)
    np.testing.assert_allclose(pi_ref.V, vi.V, atol=1e-9)
    # the functional-graph evaluation of a policy with cycles equals the linear solve
    acts = np.random.default_rng(0).integers(0, 8, size=n * n)
    m = Model(mdp)
    v = kernels.evaluate_functional(
        m.indices[np.arange(n * n) * 8 + acts], mdp.r[np.arange(n * n), acts], m.nonterminal, gamma
    )
    np.testing.assert_allclose(v, planning.evaluate_policy(mdp, np.eye(8)[acts]), atol=1e-9)
    # the compact copy (int16 moves, float32 rewards) sweeps to the same bits as the CSR one
    assert m.compact is not None
    w = np.where(mdp.terminal, 0.0, np.random.default_rng(1).normal(size=n * n))
    out_a, out_b, ba, bb = np.empty(n * n), np.empty(n * n), np.zeros(2), np.zeros(2)
    blocks = kernels.n_blocks(n * n)
    da = kernels.optimality_sweep(
        m.indptr, m.indices, m.data, m.r, m.nonterminal, gamma, w, out_a, blocks, True, ba
    )
    db = kernels.optimality_sweep_offsets(
        m.compact[0], m.compact[1], m.nonterminal, gamma, w, out_b, blocks, bb
    )
    np.testing.assert_array_equal(out_a, out_b)
    assert da == db and np.array_equal(ba, bb)
    ref_v = np.where(mdp.terminal, 0.0, bellman.bellman_optimality_v(mdp.r, gamma, mdp.P, w))
    np.testing.assert_allclose(out_a, ref_v, rtol=1e-14, atol=1e-14)
    wa, wb = w.copy(), w.copy()
    for forward in (True, False):
        ga = kernels.optimality_gs_sweep(
            m.indptr, m.indices, m.data, m.r, m.nonterminal, gamma, wa, forward, True
        )
        gb = kernels.optimality_gs_sweep_offsets(
            m.compact[0], m.compact[1], m.nonterminal, gamma, wb, forward
        )
        assert ga == gb
    np.testing.assert_array_equal(wa, wb)
    # rewards that float32 cannot hold exactly keep the CSR path
    assert Model(TabularMDP(mdp.P, mdp.r + 1e-9, gamma, terminal=mdp.terminal)).compact is None


def test_gauss_seidel_crosses_a_row_major_grid_in_a_few_sweeps() -> None:
    """markovrl/Grid-v0 (+1 a step, +1000 the goal; V rises from 0): alternating forward and
    backward sweeps carry the goal's value across the grid, where Jacobi needs about one sweep
    per cell of the longest path; same V within tol, every greedy policy tol-optimal."""
    from markovrl.envs.make import make_env

    env = make_env("markovrl/Grid-v0", size=30, moves=8)
    mdp = TabularMDP.from_gymnasium(env, 0.99)
    tol = 1e-6
    gs = planning.value_iteration(mdp, tol=tol)
    jac = planning.value_iteration(mdp, tol=tol, sweep="jacobi")
    assert gs.sweeps[-1] == "jacobi" and gs.converged and jac.converged
    assert gs.iterations <= 10 and jac.iterations >= 29  # the grid is 30 cells across
    np.testing.assert_allclose(gs.V, jac.V, atol=tol)
    pi = planning.policy_iteration(mdp)
    assert pi.iterations <= 3  # warm-started from Gauss-Seidel sweeps
    np.testing.assert_allclose(gs.V, pi.V, atol=tol / 2)
    for res in (gs, jac):
        assert np.all(planning.evaluate_policy(mdp, res.policy) >= pi.V - tol)


# --------------------------------------------------------------------------- stopping, bad input
def test_max_iter_stops_and_says_not_converged() -> None:
    mdp = random_mdp(0, 10, 2, 0.99)
    res = planning.value_iteration(mdp, tol=1e-9, max_iter=3)
    assert not res.converged and res.iterations == 3 and res.residuals.shape == (3,)
    assert planning.value_iteration(mdp, tol=1e-9).converged


def test_residuals_contract_by_gamma() -> None:
    # (a terminal state: the sup-norm rule, not the span rule, stops it)
    mdp = random_mdp(1, 20, 3, 0.8, n_terminal=1)
    res = planning.value_iteration(mdp, tol=1e-8, sweep="jacobi")
    r = res.residuals
    assert np.all(r[1:] <= 0.8 * r[:-1] + 1e-12)
    assert r[-1] < 1e-8 * (1 - 0.8) / (2 * 0.8) <= r[-2]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_non_positive_tol_is_refused(bad: float) -> None:
    with pytest.raises(ValidationError, match="tol"):
        planning.value_iteration(random_mdp(0, 3, 2, 0.9), tol=bad)


def test_bad_arguments_are_refused() -> None:
    mdp = random_mdp(0, 3, 2, 0.9)
    with pytest.raises(ValidationError, match="max_iter"):
        planning.policy_iteration(mdp, max_iter=0)
    with pytest.raises(ValidationError, match="value-iteration"):
        planning.solve(mdp, "dynamic-magic")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="numba"):
        planning.value_iteration(mdp, backend="cuda")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="gauss-seidel, jacobi"):
        planning.value_iteration(mdp, sweep="sor")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="backend='numba'"):
        planning.q_value_iteration(mdp, sweep="gauss-seidel", backend="numpy")
    with pytest.raises(ValidationError, match="warm_start"):
        planning.policy_iteration(mdp, warm_start=-1)
    with pytest.raises(ValidationError, match="exact"):
        planning.evaluate_policy(mdp, np.full((3, 2), 0.5), method="guess")  # type: ignore[arg-type]
    with pytest.raises(InvalidPolicy, match="shape"):
        planning.evaluate_policy(mdp, np.full((3, 3), 1 / 3))
    with pytest.raises(InvalidPolicy, match="sum to 1"):
        planning.evaluate_policy(mdp, np.full((3, 2), 0.4))
    with pytest.raises(InvalidMDP, match="TabularMDP"):
        planning.value_iteration(np.zeros((3, 2, 3)))  # type: ignore[arg-type]


def test_gamma_one_corridor_policy_values() -> None:
    # a policy that loops forever at reward 0 is worth 0, one that walks to the end -1
    corridor = TabularMDP(
        np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]]),
        np.array([[0.0, -1.0], [0.0, 0.0]]),
        1.0,
        terminal=[1],
    )
    np.testing.assert_allclose(
        planning.evaluate_policy(corridor, np.array([[1.0, 0.0], [1.0, 0.0]])), [0.0, 0.0]
    )
    np.testing.assert_allclose(
        planning.evaluate_policy(corridor, np.array([[0.0, 1.0], [1.0, 0.0]])), [-1.0, 0.0]
    )
    # and V* = 0: staying forever beats paying 1 to leave
    for fn in (planning.value_iteration, planning.policy_iteration, planning.q_value_iteration):
        res = fn(corridor)
        np.testing.assert_allclose(res.V, [0.0, 0.0])
        assert res.actions[0] == 0


def test_env_without_a_model_is_a_named_error() -> None:
    with pytest.raises(NoModelError, match="no exact model"):
        TabularMDP.from_gymnasium(gym.make("CartPole-v1"), 0.9)


def test_result_is_frozen_and_summarises() -> None:
    res = planning.value_iteration(puterman_two_state(0.9))
    with pytest.raises(AttributeError):
        res.V = np.zeros(2)  # type: ignore[misc]
    s = res.summary()
    assert s["method"] == "value-iteration" and s["converged"] is True
    assert s["residual"] == res.residuals[-1] and res.seconds >= 0
    assert res.policy.shape == (2, 2) and np.all(res.policy.sum(axis=1) == 1)


def test_a_deterministic_policy_may_be_given_as_its_actions() -> None:
    # pi[s] = a, as a planner's own result holds it, is the (S, A) policy with a 1 at (s, a)
    from markovrl.errors import InvalidPolicy
    from markovrl.mdp import TabularMDP

    mdp = TabularMDP.from_gymnasium("FrozenLake-v1", gamma=0.9)
    best = planning.policy_iteration(mdp)
    by_actions = planning.policy_evaluation(mdp, best.actions)
    np.testing.assert_allclose(
        by_actions.V, planning.policy_evaluation(mdp, best.policy).V, rtol=1e-12
    )
    np.testing.assert_allclose(by_actions.V, best.V, rtol=1e-8)  # V^pi* = V*
    with pytest.raises(InvalidPolicy, match=r"action in state 3 is 4, not one of 0\.\.3"):
        planning.policy_evaluation(mdp, np.array([0, 0, 0, 4] + [0] * 12))
