"""Planning by linear programming (Puterman 1994, sections 6.9 and 7.2.7): an exact cross-check.

``V*`` is the smallest ``V`` with ``V(s) >= r(s, a) + gamma sum_s' P(s'|s, a) V(s')`` for every
feasible pair: the linear program ``min sum_s w(s) V(s)`` under those constraints (terminal
states fixed at 0, any weights ``w > 0``) has ``V*`` as its unique solution. markovrl hands it
to scipy's HiGHS solver (``scipy.optimize.linprog(method="highs")``); no sweep and no stopping
rule is involved, so its answer checks the iterative planners independently. At ``gamma = 1``
the program is posed on the stochastic shortest path of
:mod:`markovrl.planning.total_reward` (the states worth ``-inf`` and the actions leading to them
left out; a zero-reward end component may stop with 0, ``V >= 0`` there), where it again has
``V*`` as its solution, and the greedy policy is certified as the sweeping planners' is.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from markovrl.errors import ConvergenceError, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning import total_reward
from markovrl.planning.common import check_mdp
from markovrl.planning.results import PlanningResult
from markovrl.planning.value_iteration import greedy_from_v, greedy_result
from markovrl.policies import deterministic

__all__ = ["linear_programming"]


def _solve_lp(mdp: TabularMDP, weights: np.ndarray, lower: np.ndarray) -> np.ndarray:
    S, A = mdp.n_states, mdp.n_actions
    free = np.flatnonzero(~mdp.terminal)
    col = np.full(S, -1, dtype=np.int64)
    col[free] = np.arange(free.size)
    pairs = np.flatnonzero((mdp.feasible & ~mdp.terminal[:, None]).ravel())
    sub = sp.csr_matrix(mdp.P[pairs])
    coo = sub.tocoo()
    keep = col[coo.col] >= 0  # a terminal successor is worth 0
    # gamma P V - V(s) <= -r(s, a), one row per feasible pair
    rows = np.concatenate([coo.row[keep], np.arange(pairs.size)])
    cols = np.concatenate([col[coo.col[keep]], col[pairs // A]])
    vals = np.concatenate([mdp.gamma * coo.data[keep], -np.ones(pairs.size)])
    A_ub = sp.csr_matrix((vals, (rows, cols)), shape=(pairs.size, free.size))
    b_ub = -mdp.r.ravel()[pairs]
    bounds = [(None if not np.isfinite(lo) else lo, None) for lo in lower[free]]
    out = linprog(weights[free], A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if out.status != 0:
        raise ConvergenceError(f"the linear program of V* was not solved: {out.message}")
    v = np.zeros(S)
    v[free] = out.x
    return v


def linear_programming(mdp: TabularMDP, weights: Any = None) -> PlanningResult:
    """``V*`` and an optimal policy of ``mdp`` from the linear program (module docstring).

    Args:
        mdp: the model.
        weights: ``w(s) > 0`` of the objective (default 1 for every state); the solution
            does not depend on them.

    Example:
        >>> import numpy as np
        >>> P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
        >>> mdp = TabularMDP(P, np.array([[0.0, 1.0], [0.0, 0.0]]), gamma=0.9, terminal=[1])
        >>> linear_programming(mdp).V.round(9).tolist()
        [1.0, 0.0]
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    S = mdp.n_states
    w = np.ones(S) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (S,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ValidationError(f"weights must be positive and finite, of shape ({S},)")
    if mdp.gamma < 1.0:
        v = _solve_lp(mdp, w, np.full(S, -np.inf))
        return greedy_result(mdp, v, "auto", [], True, t0, "linear-programming", mdp.gamma, 0.0)
    st = total_reward.episodic_structure(mdp)
    m = st.model
    lower = np.where(st.zero_component >= 0, 0.0, -np.inf)
    v = _solve_lp(m, w, lower)
    q, _, _ = greedy_from_v(m, v, "auto")
    actions = total_reward.proper_greedy_actions(m, st, q, 1e-9)
    from markovrl.planning.evaluation import total_reward_solver

    cert = total_reward.certified_values(st, actions, total_reward_solver(m, 1e-12))
    if cert is None:
        raise ConvergenceError(
            "the linear program's greedy policy fails Bellman's equation at gamma=1; the "
            "model is not numerically sound"
        )
    pi = deterministic(actions, mdp.n_actions)
    return PlanningResult(
        V=cert[0],
        Q=cert[1],
        policy=pi,
        actions=actions,
        iterations=1,
        residuals=np.zeros(0),
        converged=True,
        seconds=time.perf_counter() - t0,
        method="linear-programming",
        gamma=1.0,
        tol=0.0,
    )
