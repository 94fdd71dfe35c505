"""The result of a dynamic-programming solve (text section 2.3): values, greedy policy, history.

Every planner of :mod:`markovrl.planning` returns a :class:`PlanningResult`: ``V`` and ``Q``,
the greedy policy both as an ``(S, A)`` array ``pi[s, a]`` and as one action per state,
how many sweeps (or improvement steps) it took, the history of sup-norm changes and
whether the stopping rule was met.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from markovrl.policies import deterministic

__all__ = ["AverageRewardResult", "FiniteHorizonResult", "PlanningResult"]


@dataclass(frozen=True)
class PlanningResult:
    """What a planner found.

    Attributes:
        V: state values ``(S,)``; terminal states hold 0 (at ``gamma = 1``, ``-inf`` where
            every policy is worth minus infinity).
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
            (``"gauss-seidel"`` or ``"jacobi"``; ``"jacobi-span"`` for a last sweep that met
            the span rule); empty for policy iteration.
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

    @classmethod
    def of_solve(
        cls,
        V: np.ndarray,
        Q: np.ndarray,
        actions: np.ndarray,
        residuals: list[float],
        converged: bool,
        t0: float,
        **fields: Any,
    ) -> PlanningResult:
        """The result of a solve that began at ``time.perf_counter() == t0`` and ended on
        ``V``, ``Q`` and the deterministic policy ``actions``, one entry of ``residuals``
        per iteration; ``fields`` are the rest (``method``, ``gamma``, ``tol``, ...)."""
        return cls(
            V=V,
            Q=Q,
            policy=deterministic(actions, Q.shape[1]),
            actions=actions,
            iterations=len(residuals),
            residuals=np.asarray(residuals),
            converged=converged,
            seconds=time.perf_counter() - t0,
            **fields,
        )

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


@dataclass(frozen=True)
class FiniteHorizonResult:
    """What backward induction found over a horizon of ``T`` steps.

    Attributes:
        V: ``(T + 1, S)``: ``V[t]`` is the optimal value with ``T - t`` steps to go;
            ``V[T]`` holds the terminal values.
        Q: ``(T, S, A)``: the action values of each stage.
        actions: ``(T, S)``: the optimal action at stage ``t`` (a non-stationary policy).
        horizon: ``T``.
        gamma: the discount used.
        seconds: wall-clock time of the solve.
    """

    V: np.ndarray
    Q: np.ndarray
    actions: np.ndarray
    horizon: int
    gamma: float
    seconds: float

    def summary(self) -> dict[str, object]:
        return {
            "method": "backward-induction",
            "horizon": self.horizon,
            "gamma": self.gamma,
            "seconds": self.seconds,
        }


@dataclass(frozen=True)
class AverageRewardResult:
    """What average-reward planning found: the gain, a bias and a gain-optimal policy.

    Attributes:
        gain: ``g* = lim (1/n) E[sum_t R_t]``, the same from every state (unichain).
        gain_bounds: ``(lower, upper)``: the last sweep's ``min`` and ``max`` of
            ``T h - h``, which bracket ``g*`` (Puterman 1994, Theorem 8.5.5).
        bias: ``h`` with ``h[reference_state] = 0``, solving ``g + h = max_a [r + P h]``.
        Q: ``r + P h - g``, per state and action.
        policy: the greedy policy as ``(S, A)`` probabilities; ``actions`` one per state.
        iterations: sweeps; ``residuals``: the span ``max (T h - h) - min (T h - h)`` of each.
        converged: whether the span fell below ``tol`` (False only when ``max_iter`` ran out).
    """

    gain: float
    gain_bounds: tuple[float, float]
    bias: np.ndarray
    Q: np.ndarray
    policy: np.ndarray
    actions: np.ndarray
    iterations: int
    residuals: np.ndarray
    converged: bool
    seconds: float
    tol: float
    reference_state: int

    def summary(self) -> dict[str, object]:
        return {
            "method": "relative-value-iteration",
            "criterion": "average",
            "gain": self.gain,
            "gain_lower": self.gain_bounds[0],
            "gain_upper": self.gain_bounds[1],
            "iterations": self.iterations,
            "converged": self.converged,
            "seconds": self.seconds,
            "tol": self.tol,
        }
