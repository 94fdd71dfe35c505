"""Dynamic programming (text section 2.3 and the model-based row of 3.4): planning with a model.

With the model ``(P, R, gamma)`` of a :class:`~markovrl.mdp.TabularMDP` the Bellman
equations of :mod:`markovrl.bellman` are solved directly:

- :func:`evaluate_policy` / :func:`policy_evaluation`: ``V^pi``, exactly (a sparse linear
  solve, Krylov for large models) or iteratively;
- :func:`value_iteration` and :func:`q_value_iteration`: the optimality backup to a
  fixed point, with the stopping rule that makes the greedy policy tol-optimal;
- :func:`policy_iteration` and :func:`modified_policy_iteration`;
- :func:`linear_programming`: ``V*`` from a linear program (scipy's HiGHS), an exact
  cross-check with no stopping rule;
- :func:`backward_induction`: a finite horizon of ``T`` steps, a policy per stage;
- :func:`relative_value_iteration`: the average-reward criterion, gain and bias.

At ``gamma = 1`` an episodic MDP is solved in the stochastic-shortest-path sense
(:mod:`markovrl.planning.total_reward`).

Each planner returns a frozen :class:`PlanningResult`. The sweeps run in compiled numba
kernels (``backend="numba"``, the default: in-place Gauss-Seidel sweeps in alternating order,
each stop certified by a parallel Jacobi sweep, ``sweep="gauss-seidel"``; or Jacobi sweeps
only, ``sweep="jacobi"``) or through the pure functions of
:mod:`markovrl.bellman` (``backend="numpy"``, the reference), over the sparse ``P`` that
:class:`~markovrl.mdp.TabularMDP` always stores, whether it was given dense or sparse.
These values are the ground truth the model-free learners are tested against.
"""

from __future__ import annotations

from typing import Any, Literal

from markovrl.mdp import TabularMDP
from markovrl.planning.average_reward import relative_value_iteration
from markovrl.planning.common import BACKENDS, SWEEPS, Backend, Sweep, check_choice
from markovrl.planning.evaluation import (
    EVALUATION_METHODS,
    evaluate_policy,
    policy_evaluation,
)
from markovrl.planning.finite_horizon import backward_induction
from markovrl.planning.linear_programming import linear_programming
from markovrl.planning.policy_iteration import modified_policy_iteration, policy_iteration
from markovrl.planning.results import AverageRewardResult, FiniteHorizonResult, PlanningResult
from markovrl.planning.value_iteration import greedy_from_v, q_value_iteration, value_iteration

__all__ = [
    "BACKENDS",
    "EVALUATION_METHODS",
    "METHODS",
    "SWEEPS",
    "AverageRewardResult",
    "FiniteHorizonResult",
    "Method",
    "PlanningResult",
    "Sweep",
    "backward_induction",
    "evaluate_policy",
    "greedy_from_v",
    "linear_programming",
    "modified_policy_iteration",
    "policy_evaluation",
    "policy_iteration",
    "q_value_iteration",
    "relative_value_iteration",
    "solve",
    "value_iteration",
]

Method = Literal[
    "value-iteration",
    "q-value-iteration",
    "policy-iteration",
    "modified-policy-iteration",
    "linear-programming",
]
METHODS: tuple[str, ...] = (
    "value-iteration",
    "q-value-iteration",
    "policy-iteration",
    "modified-policy-iteration",
    "linear-programming",
)


def solve(
    mdp: TabularMDP,
    method: Method = "value-iteration",
    tol: float = 1e-6,
    max_iter: int | None = None,
    backend: Backend = "auto",
    **kwargs: Any,
) -> PlanningResult:
    """Solve ``mdp`` with the named planner (one of :data:`METHODS`)."""
    check_choice("planning method", method, METHODS)
    if method == "linear-programming":
        return linear_programming(mdp, **{k: v for k, v in kwargs.items() if k == "weights"})
    fn = {
        "value-iteration": value_iteration,
        "q-value-iteration": q_value_iteration,
        "policy-iteration": policy_iteration,
        "modified-policy-iteration": modified_policy_iteration,
    }[method]
    return fn(mdp, tol=tol, max_iter=max_iter, backend=backend, **kwargs)  # type: ignore[operator]
