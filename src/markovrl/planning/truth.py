"""Ground truth for tabular learners: ``Q*`` from the Bellman optimality equation (text 2.3, 4).

Where an environment's exact model is known, a learner's Q-table can be measured against
``Q*`` (value iteration, :mod:`markovrl.planning`) and its greedy policy's value against
the optimum (exact policy evaluation). :class:`GroundTruth` holds ``Q*`` and ``V*`` and
computes both measures.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from markovrl.errors import ConvergenceError
from markovrl.mdp import TabularMDP
from markovrl.policies import deterministic, greedy_actions

__all__ = ["GroundTruth", "greedy_policy_value", "optimal_q"]


def optimal_q(mdp: TabularMDP, tol: float = 1e-9) -> np.ndarray:
    """``Q*`` of ``mdp`` by value iteration (:func:`markovrl.planning.value_iteration`)."""
    from markovrl.planning import value_iteration

    return np.asarray(value_iteration(mdp, tol=tol).Q, dtype=np.float64)


def greedy_policy_value(mdp: TabularMDP, actions: np.ndarray) -> np.ndarray:
    """``V^pi`` of the deterministic policy ``actions[s]`` by one sparse linear solve.

    Raises:
        ConvergenceError: ``gamma = 1`` and the policy never reaches a terminal state from
            some state (the linear system is singular).
    """
    pi = deterministic(actions, mdp.n_actions)
    S = mdp.n_states
    P_pi = mdp.P_pi(pi).tocsr()
    r_pi = mdp.r_pi(pi)
    keep = ~mdp.terminal
    idx = np.flatnonzero(keep)
    M = sp.identity(idx.size, format="csc") - mdp.gamma * P_pi[idx][:, idx].tocsc()
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            v_sub = spla.spsolve(M, r_pi[idx])
    v_sub = np.atleast_1d(np.asarray(v_sub, dtype=np.float64))
    if not np.all(np.isfinite(v_sub)):
        raise ConvergenceError(
            "the greedy policy never terminates from some state at gamma = 1; its value is undefined"
        )
    v = np.zeros(S)
    v[idx] = v_sub
    return v


class GroundTruth:
    """``Q*``, ``V*`` and the start distribution of an exact model, for measuring a learner."""

    def __init__(self, mdp: TabularMDP, tol: float = 1e-9) -> None:
        self.mdp = mdp
        self.q_star = optimal_q(mdp, tol)
        self.v_star = self.q_star.max(axis=1)
        self.v_star[mdp.terminal] = 0.0
        self.initial = mdp.initial

    def measure(self, q: np.ndarray) -> dict[str, float]:
        """``||Q - Q*||_inf`` and ``V^greedy(s0)`` against ``V*(s0)`` (expected over the start)."""
        nonterm = ~self.mdp.terminal
        err = float(np.max(np.abs(q[nonterm] - self.q_star[nonterm]))) if nonterm.any() else 0.0
        v_star0 = float(self.initial @ self.v_star)
        try:
            v_g = greedy_policy_value(self.mdp, greedy_actions(q))
            v_g0 = float(self.initial @ v_g)
        except ConvergenceError:
            v_g0 = float("nan")
        return {
            "q_error_inf": err,
            "v_greedy_s0": v_g0,
            "v_star_s0": v_star0,
            "greedy_gap": v_star0 - v_g0,
        }
