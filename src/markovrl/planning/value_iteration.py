"""Value iteration (text section 2.3): repeat the Bellman optimality backup until it settles.

``V_{k+1} = max_a [r(s, a) + gamma sum_s' P(s'|s, a) V_k(s')]`` (:func:`markovrl.bellman.
bellman_optimality_v`), and on action values ``Q_{k+1} = r + gamma P max_a' Q_k``
(:func:`markovrl.bellman.bellman_optimality_q`). Both are Jacobi iterations of a gamma
contraction. The stopping rule has a guarantee (Puterman 1994, Theorem 6.3.1; Williams &
Baird 1993): once ``||V_{k+1} - V_k||_inf < tol (1 - gamma) / (2 gamma)``,
``||V_{k+1} - V*||_inf < tol / 2`` and the greedy policy of ``V_{k+1}`` is tol-optimal,
``||V^pi - V*||_inf < tol``. (pymdptoolbox stops on the span of the change without this
correction and can return values far from ``V*``; markovrl does not.) At ``gamma = 1`` the
MDP must be episodic with every policy terminating (checked first, on the model's graph);
the sweeps then stop when the change is below ``tol``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from markovrl import bellman
from markovrl.errors import ConvergenceError, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning import _kernels
from markovrl.planning._common import (
    Backend,
    Model,
    check_max_iter,
    check_mdp,
    check_terminates,
    check_tol,
    resolve_backend,
    sized_threads,
    stop_threshold,
    sweep_budget,
)
from markovrl.planning.results import PlanningResult

__all__ = ["greedy_from_v", "q_value_iteration", "value_iteration"]

Callback = Callable[[int, float], None]


def _q_of(mdp: TabularMDP, v: np.ndarray, backend: str) -> np.ndarray:
    if backend == "numba":
        m = Model(mdp)
        q = np.empty((m.S, m.A))
        _kernels.q_from_v(m.indptr, m.indices, m.data, m.r, m.nonterminal, m.gamma, v, q)
        return q
    return np.asarray(bellman.q_backup(mdp.r, mdp.gamma, mdp.P, v, mdp.terminal))


@sized_threads
def greedy_from_v(
    mdp: TabularMDP, v: np.ndarray, backend: Backend = "auto"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Q, pi, actions)``: ``Q = r + gamma P V`` and its greedy policy (ties: lowest action).

    ``Q`` is 0 at terminal states, as ``V`` is.
    """
    q = _q_of(mdp, np.asarray(v, dtype=np.float64), resolve_backend(backend))
    q[mdp.terminal] = 0.0  # a terminal state has no future: Q(s, .) = 0 there
    actions = np.argmax(q, axis=1).astype(np.int64)
    pi = np.zeros_like(q)
    pi[np.arange(q.shape[0]), actions] = 1.0
    return q, pi, actions


def _initial_v(mdp: TabularMDP, v0: np.ndarray | None) -> np.ndarray:
    if v0 is None:
        return np.zeros(mdp.n_states)
    v = np.array(v0, dtype=np.float64)
    if v.shape != (mdp.n_states,) or not np.all(np.isfinite(v)):
        raise ValidationError(
            f"v0 must be a finite array of shape ({mdp.n_states},); got {v.shape}"
        )
    v[mdp.terminal] = 0.0
    return v


def _budget_exceeded(name: str, k: int, d: float, thr: float) -> ConvergenceError:
    return ConvergenceError(
        f"{name} did not converge in {k} sweeps, more than the contraction needs "
        f"(last change {d:.3g}, needed < {thr:.3g}): the model or values are not numerically sound"
    )


@sized_threads
def value_iteration(
    mdp: TabularMDP,
    tol: float = 1e-6,
    max_iter: int | None = None,
    backend: Backend = "auto",
    v0: np.ndarray | None = None,
    callback: Callback | None = None,
) -> PlanningResult:
    """Solve ``mdp`` by value iteration; the greedy policy returned is ``tol``-optimal.

    Args:
        mdp: the model (dense or sparse ``P``; :class:`TabularMDP` stores it sparse).
        tol: ``epsilon``: stop when ``||V_{k+1} - V_k||_inf < tol (1 - gamma) / (2 gamma)``.
        max_iter: cap on sweeps; when it runs out the result says ``converged=False``.
            By default the cap is what the contraction needs, and exceeding it raises.
        backend: ``"numba"`` (compiled parallel sweep), ``"numpy"`` (the pure
            :func:`markovrl.bellman.bellman_optimality_v`), or ``"auto"`` (numba).
        v0: starting values (default 0).
        callback: called as ``callback(k, change)`` after each sweep.

    Raises:
        ValidationError: a non-positive ``tol`` or ``max_iter``, an unknown backend.
        ConvergenceError: ``gamma = 1`` and some policy never terminates.

    Example:
        >>> import numpy as np
        >>> from markovrl.mdp import TabularMDP
        >>> P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
        >>> mdp = TabularMDP(P, np.array([[0.0, 1.0], [0.0, 0.0]]), gamma=0.9, terminal=[1])
        >>> res = value_iteration(mdp)
        >>> res.V.tolist(), res.actions.tolist()
        ([1.0, 0.0], [1, 0])
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    be = resolve_backend(backend)
    check_terminates(mdp)
    g = mdp.gamma
    thr = stop_threshold(tol, g)
    v = _initial_v(mdp, v0)
    res: list[float] = []
    budget = max_iter
    converged = False
    if be == "numba":
        m = Model(mdp)
        blocks = _kernels.n_blocks(m.S)
        v_new = np.empty_like(v)
    while True:
        if be == "numba":
            d = float(
                _kernels.optimality_sweep(
                    m.indptr,
                    m.indices,
                    m.data,
                    m.r,
                    m.nonterminal,
                    g,
                    v,
                    v_new,
                    blocks,
                    m.deterministic,
                )
            )
            v, v_new = v_new, v
        else:
            nxt = bellman.bellman_optimality_v(mdp.r, g, mdp.P, v, mdp.terminal)
            nxt = np.where(mdp.terminal, 0.0, nxt)
            d = float(np.max(np.abs(nxt - v)))
            v = nxt
        res.append(d)
        if callback is not None:
            callback(len(res), d)
        if not np.isfinite(d):
            raise ConvergenceError("value iteration diverged (non-finite values)")
        if d < thr:
            converged = True
            break
        if budget is None:
            budget = sweep_budget(d, thr, g)
        if len(res) >= budget:
            if max_iter is None:
                raise _budget_exceeded("value iteration", len(res), d, thr)
            break
    q, pi, actions = greedy_from_v(mdp, v, be)
    return PlanningResult(
        V=v,
        Q=q,
        policy=pi,
        actions=actions,
        iterations=len(res),
        residuals=np.asarray(res),
        converged=converged,
        seconds=time.perf_counter() - t0,
        method="value-iteration",
        gamma=g,
        tol=tol,
    )


@sized_threads
def q_value_iteration(
    mdp: TabularMDP,
    tol: float = 1e-6,
    max_iter: int | None = None,
    backend: Backend = "auto",
    q0: np.ndarray | None = None,
    callback: Callback | None = None,
) -> PlanningResult:
    """Value iteration on action values, ``Q_{k+1} = r + gamma P max_a' Q_k`` (text 2.3).

    It stops when ``||Q_{k+1} - Q_k||_inf < tol (1 - gamma) / (2 gamma)``. Since
    ``||max Q_{k+1} - max Q_k||_inf <= ||Q_{k+1} - Q_k||_inf``, ``V = max_a Q_{k+1}`` then
    meets value iteration's rule, and the returned ``Q`` is one more backup of that ``V``,
    whose greedy policy is ``tol``-optimal. Arguments as :func:`value_iteration`.
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    be = resolve_backend(backend)
    check_terminates(mdp)
    g = mdp.gamma
    thr = stop_threshold(tol, g)
    S, A = mdp.n_states, mdp.n_actions
    if q0 is None:
        q = np.zeros((S, A))
    else:
        q = np.array(q0, dtype=np.float64)
        if q.shape != (S, A) or not np.all(np.isfinite(q)):
            raise ValidationError(f"q0 must be a finite array of shape ({S}, {A}); got {q.shape}")
    res: list[float] = []
    budget = max_iter
    converged = False
    if be == "numba":
        m = Model(mdp)
        blocks = _kernels.n_blocks(S)
        q_new = np.empty_like(q)
    while True:
        if be == "numba":
            v = q.max(axis=1)
            d = float(
                _kernels.optimality_q_sweep(
                    m.indptr, m.indices, m.data, m.r, m.nonterminal, g, v, q, q_new, blocks
                )
            )
            q, q_new = q_new, q
        else:
            nxt = np.asarray(bellman.bellman_optimality_q(mdp.r, g, mdp.P, q, mdp.terminal))
            d = float(np.max(np.abs(nxt - q)))
            q = nxt
        res.append(d)
        if callback is not None:
            callback(len(res), d)
        if not np.isfinite(d):
            raise ConvergenceError("Q-value iteration diverged (non-finite values)")
        if d < thr:
            converged = True
            break
        if budget is None:
            budget = sweep_budget(d, thr, g)
        if len(res) >= budget:
            if max_iter is None:
                raise _budget_exceeded("Q-value iteration", len(res), d, thr)
            break
    v = np.where(mdp.terminal, 0.0, np.asarray(bellman.greedy_value(q)))
    q_final, pi, actions = greedy_from_v(mdp, v, be)
    return PlanningResult(
        V=v,
        Q=q_final,
        policy=pi,
        actions=actions,
        iterations=len(res),
        residuals=np.asarray(res),
        converged=converged,
        seconds=time.perf_counter() - t0,
        method="q-value-iteration",
        gamma=g,
        tol=tol,
    )
