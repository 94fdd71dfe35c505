"""The result of a dynamic-programming solve (text section 2.3): values, greedy policy, history.

Every planner of :mod:`markovrl.planning` returns a :class:`PlanningResult`: ``V`` and ``Q``,
the greedy policy both as an ``(S, A)`` array ``pi[s, a]`` and as one action per state,
how many sweeps (or improvement steps) it took, the history of sup-norm changes and
whether the stopping rule was met.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["PlanningResult"]


@dataclass(frozen=True)
class PlanningResult:
    """What a planner found.

    Attributes:
        V: state values ``(S,)``; terminal states hold 0.
        Q: action values ``(S, A)``, ``Q = r + gamma P V`` (:func:`markovrl.bellman.q_backup`).
        policy: the greedy (or evaluated) policy as ``(S, A)`` probabilities.
        actions: ``argmax_a policy[s, a]`` per state.
        iterations: sweeps of value iteration, or improvement steps of policy iteration.
        residuals: the sup-norm change ``||V_{k+1} - V_k||_inf`` after each iteration.
        converged: whether the stopping rule was met (False only when ``max_iter`` ran out).
        seconds: wall-clock time of the solve (not of building the model).
        method: the planner's name (``"value-iteration"``, ...).
        gamma: the discount used.
        tol: the requested accuracy ``epsilon``.
        sweeps: for the sweeping planners, the kind of each entry of ``residuals``
            (``"gauss-seidel"`` or ``"jacobi"``); empty for policy iteration.
    """

    V: np.ndarray
    Q: np.ndarray
    policy: np.ndarray
    actions: np.ndarray
    iterations: int
    residuals: np.ndarray
    converged: bool
    seconds: float
    method: str
    gamma: float
    tol: float
    extra: dict[str, float] = field(default_factory=dict)
    sweeps: tuple[str, ...] = ()

    @property
    def residual(self) -> float:
        """The last sup-norm change (``nan`` when no iteration ran)."""
        return float(self.residuals[-1]) if self.residuals.size else float("nan")

    def summary(self) -> dict[str, object]:
        """The scalars of this result, for JSON and run summaries."""
        return {
            "method": self.method,
            "gamma": self.gamma,
            "tol": self.tol,
            "iterations": self.iterations,
            "converged": self.converged,
            "residual": self.residual,
            "seconds": self.seconds,
            **({"gauss_seidel_sweeps": self.sweeps.count("gauss-seidel")} if self.sweeps else {}),
            **self.extra,
        }
