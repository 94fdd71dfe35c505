"""Ground truth for learners: ``Q*`` from the Bellman optimality equation (text 2.3, 4, 5).

Where an environment's exact model is known, a learner's action values (a Q-table, or a
Q-network evaluated at every state) can be measured against ``Q*`` from value iteration,
and its greedy policy's value against the optimum by exact policy evaluation.
:class:`GroundTruth` holds ``Q*`` and ``V*`` and computes both measures; the tabular
learners and DQN log them as ``q_error_inf``, ``v_greedy_s0``, ``v_star_s0`` and
``greedy_gap``.
"""

from __future__ import annotations

import math

import numpy as np

from markovrl.errors import ConvergenceError
from markovrl.mdp import TabularMDP
from markovrl.policies import deterministic, greedy_actions

__all__ = ["GroundTruth", "greedy_policy_value", "optimal_q"]


def optimal_q(mdp: TabularMDP, tol: float = 1e-9) -> np.ndarray:
    """``Q*`` of ``mdp`` by value iteration (:func:`markovrl.planning.value_iteration`)."""
    from markovrl.planning import value_iteration

    return np.asarray(value_iteration(mdp, tol=tol).Q, dtype=np.float64)


def greedy_policy_value(mdp: TabularMDP, actions: np.ndarray) -> np.ndarray:
    """``V^pi`` of the deterministic policy ``actions[s]``, by exact policy evaluation.

    Raises:
        ConvergenceError: ``gamma = 1`` and the policy never reaches a terminal state from
            some state (its value is undefined).
    """
    from markovrl.planning import evaluate_policy

    return np.asarray(
        evaluate_policy(mdp, deterministic(actions, mdp.n_actions), method="exact"),
        dtype=np.float64,
    )


class GroundTruth:
    """``Q*``, ``V*`` and the start distribution of an exact model, for measuring a learner."""

    def __init__(self, mdp: TabularMDP, tol: float = 1e-9) -> None:
        self.mdp = mdp
        self.q_star = optimal_q(mdp, tol)
        self.v_star = self.q_star.max(axis=1)
        self.v_star[mdp.terminal] = 0.0
        self.initial = mdp.initial

    def measure(self, q: np.ndarray) -> dict[str, float]:
        """``||Q - Q*||_inf`` over non-terminal states and ``V^greedy(s0)`` against ``V*(s0)``."""
        nonterm = ~self.mdp.terminal
        err = float(np.max(np.abs(q[nonterm] - self.q_star[nonterm]))) if nonterm.any() else 0.0
        v_star0 = float(self.initial @ self.v_star)
        try:
            # undiscounted, a greedy policy that never ends has no finite value: nan, quietly
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                v_g0 = float(self.initial @ greedy_policy_value(self.mdp, greedy_actions(q)))
        except ConvergenceError:
            v_g0 = float("nan")
        if not math.isfinite(v_g0):
            v_g0 = float("nan")
        return {
            "q_error_inf": err,
            "v_greedy_s0": v_g0,
            "v_star_s0": v_star0,
            "greedy_gap": v_star0 - v_g0,
        }
