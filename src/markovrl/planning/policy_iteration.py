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
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from markovrl import bellman
from markovrl.errors import ConvergenceError, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning import _kernels
from markovrl.planning._common import (
    Backend,
    Model,
    Sweep,
    check_max_iter,
    check_mdp,
    check_terminates,
    check_tol,
    resolve_backend,
    resolve_sweep,
    sized_threads,
    stop_threshold,
)
from markovrl.planning.evaluation import solve_linear
from markovrl.planning.results import PlanningResult
from markovrl.planning.value_iteration import (
    Callback,
    greedy_from_v,
    greedy_result,
    value_iteration,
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
    check_terminates(mdp)
    S, A = mdp.n_states, mdp.n_actions
    nonterminal = ~mdp.terminal
    if isinstance(warm_start, bool) or int(warm_start) != warm_start or warm_start < 0:
        raise ValidationError(f"warm_start={warm_start} must be a non-negative integer (sweeps)")
    v = np.zeros(S)
    warm_sweeps = 0
    if actions0 is None and warm_start > 0:
        warm = value_iteration(mdp, tol=tol, max_iter=int(warm_start), backend=be)
        actions, v, warm_sweeps = warm.actions.copy(), warm.V, warm.iterations
    elif actions0 is None:
        actions = np.argmax(mdp.r, axis=1).astype(np.int64)
    else:
        actions = np.asarray(actions0, dtype=np.int64)
        if actions.shape != (S,) or actions.min() < 0 or actions.max() >= A:
            raise ValidationError(f"actions0 must hold one action in 0..{A - 1} per state ({S})")
    cap = max_iter if max_iter is not None else 10_000
    mo = Model(mdp)
    res: list[float] = []
    converged = False
    new_actions = np.empty_like(actions)
    while len(res) < cap:
        if mo.deterministic and mdp.gamma < 1.0:
            rows = np.arange(S) * A + actions
            v_new = _kernels.evaluate_functional(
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
                _kernels.improve(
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
    pi = np.zeros((S, A))
    pi[np.arange(S), actions] = 1.0
    return PlanningResult(
        V=v,
        Q=q,
        policy=pi,
        actions=actions,
        iterations=len(res),
        residuals=np.asarray(res),
        converged=converged,
        seconds=time.perf_counter() - t0,
        method="policy-iteration",
        gamma=mdp.gamma,
        tol=tol,
        extra={"warm_start_sweeps": float(warm_sweeps)},
    )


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
    check_terminates(mdp)
    g = mdp.gamma
    thr = stop_threshold(tol, g)
    S = mdp.n_states
    mo = Model(mdp)
    low = min(0.0, float(mdp.r.min()))
    v = np.where(mdp.terminal, 0.0, low / (1.0 - g) if g < 1.0 else 0.0)
    cap = max_iter if max_iter is not None else 1_000_000
    res: list[float] = []
    converged = False
    blocks = _kernels.n_blocks(S)
    tmp = np.empty(S)
    while len(res) < cap:
        q, _, actions = greedy_from_v(mdp, v, be)
        tv = np.where(mdp.terminal, 0.0, q[np.arange(S), actions])  # T V_k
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
        for j in range(int(m)):
            if kind == "gauss-seidel":
                _kernels.policy_gs_sweep(
                    mo.indptr, mo.indices, mo.data, mo.r, mo.nonterminal, g, actions, v, j % 2 == 0
                )
            elif be == "numba":
                _kernels.policy_sweep(
                    mo.indptr, mo.indices, mo.data, mo.r, mo.nonterminal, g, actions, v, tmp, blocks
                )
                v, tmp = tmp, v
            else:
                P_pi, r_pi = _policy_matrix(mdp, actions)
                v = np.where(mdp.terminal, 0.0, bellman.bellman_target(r_pi, g, P_pi @ v))
    if not converged and max_iter is None:
        raise ConvergenceError(f"modified policy iteration did not converge in {cap} steps")
    return greedy_result(
        mdp, v, be, res, converged, t0, "modified-policy-iteration", g, tol, extra={"m": float(m)}
    )
