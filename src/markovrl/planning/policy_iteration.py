"""Policy iteration and modified policy iteration (text section 2.3; Howard 1960; Puterman 6.4-6.5).

Policy iteration alternates an exact evaluation of the current policy (the linear system of
:mod:`markovrl.planning.evaluation`) with greedy improvement ``pi'(s) = argmax_a Q^pi(s, a)``,
keeping the current action unless another is strictly better, and stops when the policy is
stable: it is then optimal, in finitely many steps. Modified policy iteration replaces the
exact evaluation by ``m`` sweeps of the policy's backup ``T_pi``; it stops with value
iteration's guarantee, when ``||T V_k - V_k||_inf < tol (1 - gamma) / (2 gamma)``, the greedy
policy then being tol-optimal (Puterman 1994, Theorem 6.5.9). It starts from
``min(0, min r) / (1 - gamma)``, below ``V*``, so that its iterates rise monotonically; its
partial evaluation sweeps are Gauss-Seidel sweeps (in place, alternating order) on the compiled
backend, which keeps that monotonicity (the Gauss-Seidel operator of ``T_pi`` is monotone with
the same fixed point) and changes nothing in the stopping rule, which always uses the Jacobi
``T V_k``.

Policy iteration's first policy is, by default, greedy with respect to a few Gauss-Seidel
value-iteration sweeps (``warm_start``): every step after it is still an exact evaluation and
a greedy improvement, so the result is the same optimal policy, reached in far fewer
improvement steps (on a 1000x1000 grid a handful instead of hundreds, each of which costs a
full evaluation and a greedy sweep).

At ``gamma = 1`` (:mod:`markovrl.planning.total_reward`) policy iteration evaluates each policy's
total reward exactly (``-inf`` where it loops at a loss) and modified policy iteration sweeps as
value iteration does; both end on the same certificate, Bellman's equation for the returned
policy's exact values.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from markovrl import bellman
from markovrl.errors import ConvergenceError, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning import kernels, total_reward
from markovrl.planning.common import (
    Backend,
    Model,
    Sweep,
    check_max_iter,
    check_mdp,
    check_tol,
    resolve_backend,
    resolve_sweep,
    sized_threads,
    stop_threshold,
)
from markovrl.planning.evaluation import solve_linear, total_reward_solver
from markovrl.planning.results import PlanningResult
from markovrl.planning.value_iteration import (
    Callback,
    Project,
    Round,
    greedy_from_v,
    greedy_result,
    solve_total_reward,
    value_iteration,
    value_iteration_sweeps,
)

__all__ = ["modified_policy_iteration", "policy_iteration"]

#: An action replaces the current one only when better by more than this (relative):
#: rounding in the evaluation must not make policy iteration cycle between equal actions.
_NOISE = 1e-12


def _policy_matrix(mdp: TabularMDP, actions: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """``P^pi`` and ``r^pi`` of a deterministic policy: the rows ``s*A + pi(s)`` of ``P``."""
    S, A = mdp.n_states, mdp.n_actions
    rows = np.arange(S) * A + actions
    return sp.csr_matrix(mdp.P[rows]), mdp.r[np.arange(S), actions]


def _improve(q: np.ndarray, actions: np.ndarray, nonterminal: np.ndarray) -> np.ndarray:
    """Greedy actions, keeping the current one unless another is better by more than noise."""
    best = np.argmax(q, axis=1)
    S = q.shape[0]
    current = q[np.arange(S), actions]
    top = q[np.arange(S), best]
    noise = _NOISE * np.maximum(1.0, np.abs(top))
    keep = (top - current <= noise) | ~nonterminal
    return np.where(keep, actions, best).astype(np.int64)


def _result(
    v: np.ndarray,
    q: np.ndarray,
    actions: np.ndarray,
    residuals: list[float],
    converged: bool,
    t0: float,
    gamma: float,
    tol: float,
    warm_sweeps: int,
) -> PlanningResult:
    """Policy iteration's :class:`PlanningResult`: the values of its last policy ``actions``."""
    return PlanningResult.of_solve(
        v, q, actions, residuals, converged, t0, method="policy-iteration", gamma=gamma,
        tol=tol, extra={"warm_start_sweeps": float(warm_sweeps)},
    )  # fmt: skip


@sized_threads
def policy_iteration(
    mdp: TabularMDP,
    tol: float = 1e-10,
    max_iter: int | None = None,
    backend: Backend = "auto",
    actions0: np.ndarray | None = None,
    callback: Callback | None = None,
    warm_start: int = 20,
) -> PlanningResult:
    """Solve ``mdp`` by (Howard's) policy iteration; the policy returned is optimal.

    Args:
        mdp: the model.
        tol: accuracy of each policy evaluation (see :func:`~markovrl.planning.evaluate_policy`).
        max_iter: cap on improvement steps (default: the number of deterministic
            policies can never be reached; 10,000 is the practical cap, then raise).
        backend: for the greedy step, ``"numba"``, ``"numpy"`` or ``"auto"``.
        actions0: the first policy, one action per state (default: see ``warm_start``).
        callback: called as ``callback(k, ||V_k - V_{k-1}||_inf)`` after each step.
        warm_start: without ``actions0``, the first policy is greedy with respect to at most
            this many value-iteration sweeps from 0 (Gauss-Seidel on the compiled backend);
            ``0`` starts from the policy greedy on ``r``. Only the starting point changes:
            each step is still an exact evaluation, and the result is an optimal policy.

    The ``residuals`` are the sup-norm changes of ``V^pi`` between steps (the first one from
    the warm-start values); ``extra["warm_start_sweeps"]`` says how many sweeps ran.
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    be = resolve_backend(backend)
    S, A = mdp.n_states, mdp.n_actions
    nonterminal = ~mdp.terminal
    if isinstance(warm_start, bool) or int(warm_start) != warm_start or warm_start < 0:
        raise ValidationError(f"warm_start={warm_start} must be a non-negative integer (sweeps)")
    if actions0 is not None:
        actions0 = _check_actions(mdp, actions0)
    if mdp.gamma >= 1.0:
        return _policy_iteration_total(mdp, tol, max_iter, be, actions0, callback, warm_start, t0)
    v = np.zeros(S)
    warm_sweeps = 0
    if actions0 is None and warm_start > 0:
        warm = value_iteration(mdp, tol=tol, max_iter=int(warm_start), backend=be)
        actions, v, warm_sweeps = warm.actions.copy(), warm.V, warm.iterations
    elif actions0 is None:
        actions = np.argmax(mdp.r, axis=1).astype(np.int64)  # -inf (infeasible) never wins
    else:
        actions = np.asarray(actions0, dtype=np.int64)
    cap = max_iter if max_iter is not None else 10_000
    mo = Model.of(mdp)
    res: list[float] = []
    converged = False
    new_actions = np.empty_like(actions)
    while len(res) < cap:
        if mo.deterministic and mdp.gamma < 1.0:
            rows = np.arange(S) * A + actions
            v_new = kernels.evaluate_functional(
                mo.indices[rows], mdp.r[np.arange(S), actions], mo.nonterminal, mdp.gamma
            )
        else:
            P_pi, r_pi = _policy_matrix(mdp, actions)
            v_new = np.where(mdp.terminal, 0.0, solve_linear(mdp, P_pi, r_pi, tol, x0=v))
        d = float(np.max(np.abs(v_new - v)))
        v = v_new
        res.append(d)
        if callback is not None:
            callback(len(res), d)
        if be == "numba":
            changed = int(
                kernels.improve(
                    mo.indptr,
                    mo.indices,
                    mo.data,
                    mo.r,
                    mo.nonterminal,
                    mdp.gamma,
                    v,
                    actions,
                    new_actions,
                    _NOISE,
                )
            )
        else:
            q, _, _ = greedy_from_v(mdp, v, be)
            new_actions = _improve(q, actions, nonterminal)
            changed = int(np.count_nonzero(new_actions != actions))
        if changed == 0:
            converged = True
            break
        actions, new_actions = new_actions, actions
    if not converged and max_iter is None:
        raise ConvergenceError(f"policy iteration did not settle in {cap} improvement steps")
    q, _, _ = greedy_from_v(mdp, v, be)
    return _result(v, q, actions, res, converged, t0, mdp.gamma, tol, warm_sweeps)


def _check_actions(mdp: TabularMDP, actions0: np.ndarray) -> np.ndarray:
    S, A = mdp.n_states, mdp.n_actions
    actions = np.asarray(actions0, dtype=np.int64)
    if actions.shape != (S,) or actions.min() < 0 or actions.max() >= A:
        raise ValidationError(f"actions0 must hold one action in 0..{A - 1} per state ({S})")
    bad = ~mdp.feasible[np.arange(S), actions] & ~mdp.terminal
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise ValidationError(f"actions0[{s}] = {actions[s]} is infeasible in state {s}")
    return actions


def _policy_iteration_total(
    mdp: TabularMDP,
    tol: float,
    max_iter: int | None,
    be: Backend,
    actions0: np.ndarray | None,
    callback: Callback | None,
    warm_start: int,
    t0: float,
) -> PlanningResult:
    """Policy iteration at ``gamma = 1`` (:mod:`markovrl.planning.total_reward`).

    Each policy is evaluated exactly by :func:`~markovrl.planning.total_reward.total_reward_values`
    (``-inf`` where it loops with negative reward); improvement keeps the current action unless
    another is strictly better, and a zero-reward component whose value is below 0 is switched
    to staying in it. The first policy is the greedy one of the warm-start sweeps with ties
    broken towards termination (a proper policy wherever the sweeps' values allow); the stable
    policy is certified by Bellman's equation, as for value iteration.
    """
    st = total_reward.episodic_structure(mdp)
    m = st.model
    S, A = m.n_states, m.n_actions
    solve = total_reward_solver(m, tol)
    warm_sweeps = 0
    if actions0 is None:
        v = np.zeros(S)
        if warm_start > 0:
            v, r_w, _, _ = value_iteration_sweeps(
                m, tol, int(warm_start), be, resolve_sweep("auto", be), v, None, st.project
            )
            warm_sweeps = len(r_w)
        q, _, _ = greedy_from_v(m, v, be)
        actions = total_reward.proper_greedy_actions(m, st, q, tol)
    else:
        actions = np.where(m.feasible[np.arange(S), actions0], actions0, np.argmax(m.r, axis=1))
    cap = max_iter if max_iter is not None else 10_000
    res: list[float] = []
    v = np.zeros(S)
    converged = False
    in_zero = st.zero_component >= 0
    while len(res) < cap:
        rows = np.arange(S) * A + actions
        r_pi = np.where(m.terminal, 0.0, m.r[np.arange(S), actions])
        v_new = total_reward.total_reward_values(m, sp.csr_matrix(m.P[rows]), r_pi, solve)
        with np.errstate(invalid="ignore"):
            d = float(np.max(np.abs(v_new - v), where=np.isfinite(v_new - v), initial=0.0))
        v = v_new
        res.append(d)
        if callback is not None:
            callback(len(res), d)
        with np.errstate(invalid="ignore"):
            q = np.asarray(bellman.q_backup(m.r, 1.0, m.P, v, m.terminal))
            best = np.argmax(q, axis=1)
            top = q[np.arange(S), best]
            cur = q[np.arange(S), actions]
            better = (top > cur + _NOISE * np.maximum(1.0, np.abs(top))) & ~m.terminal
        new = np.where(better, best, actions)
        below = in_zero & (v < 0)
        if below.any():  # staying in a zero-reward component is worth 0
            low = np.unique(st.zero_component[below])
            members = np.isin(st.zero_component, low)
            new = np.where(members, st.stay, new)
        if np.array_equal(new, actions):
            converged = True
            break
        actions = new.astype(np.int64)
    if not converged and max_iter is None:
        raise ConvergenceError(f"policy iteration did not settle in {cap} improvement steps")
    cert = total_reward.certified_values(st, actions, solve) if converged else None
    if converged and cert is None:
        raise ConvergenceError(
            "policy iteration at gamma=1 settled on a policy that fails Bellman's equation; "
            "the model is not numerically sound"
        )
    v_out, q_out = cert if cert is not None else (np.where(st.minus_inf, -np.inf, v), q)
    return _result(v_out, q_out, actions, res, converged, t0, 1.0, tol, warm_sweeps)


@sized_threads
def modified_policy_iteration(
    mdp: TabularMDP,
    tol: float = 1e-6,
    m: int = 20,
    max_iter: int | None = None,
    backend: Backend = "auto",
    callback: Callback | None = None,
    sweep: Sweep = "auto",
) -> PlanningResult:
    """Modified policy iteration: greedy step, then ``m`` sweeps of ``T_pi`` (Puterman 6.5).

    ``m = 0`` is value iteration; large ``m`` approaches policy iteration. The stopping rule
    and its guarantee are value iteration's (see the module docstring); the ``residuals``
    are ``||T V_k - V_k||_inf``. ``sweep`` picks the partial evaluation sweeps:
    ``"gauss-seidel"`` (in place, alternating order; ``"auto"`` with numba) or ``"jacobi"``.
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    if isinstance(m, bool) or int(m) != m or m < 0:
        raise ValidationError(f"m={m} must be a non-negative integer (partial evaluation sweeps)")
    be = resolve_backend(backend)
    kind = resolve_sweep(sweep, be)
    g = mdp.gamma
    finite_r = mdp.r[mdp.feasible]
    low = min(0.0, float(finite_r.min())) if finite_r.size else 0.0
    v0 = np.where(mdp.terminal, 0.0, low / (1.0 - g) if g < 1.0 else 0.0)

    def run(model: TabularMDP, t: float, v: np.ndarray, project: Project | None) -> Round:
        return _mpi_sweeps(model, t, int(m), max_iter, be, kind, v, callback, project)

    if g >= 1.0:
        res_t = solve_total_reward(mdp, run, v0, tol, be, t0, "modified-policy-iteration")
        return replace(res_t, extra={"m": float(m)})
    v, res, _, converged = run(mdp, tol, v0, None)
    return greedy_result(
        mdp, v, be, res, converged, t0, "modified-policy-iteration", g, tol, extra={"m": float(m)}
    )


def _mpi_sweeps(
    mdp: TabularMDP,
    tol: float,
    m: int,
    max_iter: int | None,
    be: Backend,
    kind: str,
    v: np.ndarray,
    callback: Callback | None,
    project: Project | None,
) -> Round:
    """Modified policy iteration's steps from ``v`` until ``||T V - V||_inf`` meets the rule;
    ``project`` (at ``gamma = 1``) is applied to ``V`` after each step."""
    g = mdp.gamma
    thr = stop_threshold(tol, g)
    S = mdp.n_states
    mo = Model.of(mdp)
    v = v.copy()
    cap = max_iter if max_iter is not None else 1_000_000
    res: list[float] = []
    converged = False
    blocks = kernels.n_blocks(S)
    tmp = np.empty(S)
    while len(res) < cap:
        q, _, actions = greedy_from_v(mdp, v, be)
        tv = np.where(mdp.terminal, 0.0, q[np.arange(S), actions])  # T V_k
        if project is not None:
            project(tv)
        d = float(np.max(np.abs(tv - v)))
        res.append(d)
        if callback is not None:
            callback(len(res), d)
        if not np.isfinite(d):
            raise ConvergenceError("modified policy iteration diverged (non-finite values)")
        v = tv
        if d < thr:
            converged = True
            break
        for j in range(m):
            if kind == "gauss-seidel":
                kernels.policy_gs_sweep(
                    mo.indptr, mo.indices, mo.data, mo.r, mo.nonterminal, g, actions, v, j % 2 == 0
                )
            elif be == "numba":
                kernels.policy_sweep(
                    mo.indptr, mo.indices, mo.data, mo.r, mo.nonterminal, g, actions, v, tmp, blocks
                )
                v, tmp = tmp, v
            else:
                P_pi, r_pi = _policy_matrix(mdp, actions)
                v = np.where(mdp.terminal, 0.0, bellman.bellman_target(r_pi, g, P_pi @ v))
        if project is not None:
            project(v)
    if not converged and max_iter is None:
        raise ConvergenceError(f"modified policy iteration did not converge in {cap} steps")
    return v, res, ["jacobi"] * len(res), converged
