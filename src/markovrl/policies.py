"""Tabular policies ``pi(a | s)`` as ``(S, A)`` arrays, and exploration schedules (text 1.3, 4.1).

A policy is an array whose row ``s`` is the distribution ``pi(. | s)``. The greedy policy
``pi*(s) = argmax_a Q(s, a)`` (text section 4) breaks ties by the lowest action index, as
``numpy.argmax`` does, so results are reproducible; :func:`greedy` can instead spread the
probability evenly over tied actions. The epsilon-greedy policy (4.1) takes a random
action with probability ``epsilon`` and the greedy one otherwise, so the greedy action
has probability ``1 - epsilon + epsilon / |A|``.

Schedules map a step (or episode) counter to a value, for epsilon and learning rates:
constant, linear (SB3's ``exploration_fraction`` shape) and exponential decay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from markovrl.errors import InvalidPolicy, ValidationError

__all__ = [
    "Schedule",
    "deterministic",
    "epsilon_greedy",
    "greedy",
    "greedy_actions",
    "uniform",
]


def _check_q(q: np.ndarray) -> np.ndarray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim != 2:
        raise InvalidPolicy(f"Q must have shape (S, A); got {arr.shape}")
    return arr


def uniform(n_states: int, n_actions: int) -> np.ndarray:
    """The uniform random policy ``pi(a|s) = 1/|A|``.

    >>> uniform(2, 4)[0].tolist()
    [0.25, 0.25, 0.25, 0.25]
    """
    if n_states < 1 or n_actions < 1:
        raise InvalidPolicy(f"need n_states >= 1 and n_actions >= 1; got {n_states}, {n_actions}")
    return np.full((n_states, n_actions), 1.0 / n_actions)


def deterministic(actions: np.ndarray | list[int], n_actions: int) -> np.ndarray:
    """The policy that takes ``actions[s]`` in state ``s`` with probability 1."""
    a = np.asarray(actions, dtype=np.int64)
    if a.ndim != 1:
        raise InvalidPolicy(f"actions must be one per state (1-D); got shape {a.shape}")
    if a.size and (a.min() < 0 or a.max() >= n_actions):
        bad = int(np.flatnonzero((a < 0) | (a >= n_actions))[0])
        raise InvalidPolicy(f"action {a[bad]} in state {bad} is not in 0..{n_actions - 1}")
    pi = np.zeros((a.size, n_actions))
    pi[np.arange(a.size), a] = 1.0
    return pi


def greedy_actions(q: np.ndarray) -> np.ndarray:
    """``argmax_a Q(s, a)`` per state, ties to the lowest action index."""
    return np.asarray(np.argmax(_check_q(q), axis=1), dtype=np.int64)


def greedy(
    q: np.ndarray, ties: Literal["first", "uniform"] = "first", atol: float = 0.0
) -> np.ndarray:
    """The greedy policy ``pi*(s) = argmax_a Q(s, a)`` as an ``(S, A)`` array.

    ``ties="first"`` puts all probability on the lowest maximising action;
    ``ties="uniform"`` shares it among every action within ``atol`` of the maximum.

    >>> greedy(np.array([[0.0, 0.0, 0.0, 0.5]])).tolist()
    [[0.0, 0.0, 0.0, 1.0]]
    """
    arr = _check_q(q)
    if ties == "first":
        return deterministic(greedy_actions(arr), arr.shape[1])
    if ties != "uniform":
        raise InvalidPolicy(f"ties must be 'first' or 'uniform'; got {ties!r}")
    best = arr >= arr.max(axis=1, keepdims=True) - atol
    return best / best.sum(axis=1, keepdims=True)


def epsilon_greedy(q: np.ndarray, epsilon: float) -> np.ndarray:
    """The epsilon-greedy policy of text 4.1 as an ``(S, A)`` array.

    >>> epsilon_greedy(np.array([[0.0, 1.0]]), 0.5).tolist()
    [[0.25, 0.75]]
    """
    if not 0.0 <= float(epsilon) <= 1.0:
        raise InvalidPolicy(f"epsilon={epsilon} is outside [0, 1]")
    arr = _check_q(q)
    A = arr.shape[1]
    return (1.0 - epsilon) * greedy(arr) + epsilon / A


@dataclass(frozen=True)
class Schedule:
    """A value that changes with a counter: ``constant``, ``linear`` or ``exponential``.

    - ``constant``: always ``start``.
    - ``linear``: from ``start`` to ``end`` over the first ``duration`` counts, then ``end``.
    - ``exponential``: ``max(end, start * decay**t)``.

    >>> Schedule("linear", 1.0, 0.1, duration=10)(5)
    0.55
    """

    kind: Literal["constant", "linear", "exponential"] = "constant"
    start: float = 1.0
    end: float = 0.0
    duration: int = 1
    decay: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("constant", "linear", "exponential"):
            raise ValidationError(
                f"schedule kind {self.kind!r} is unknown; use constant, linear or exponential"
            )
        if self.kind == "linear" and self.duration < 1:
            raise ValidationError(f"a linear schedule needs duration >= 1; got {self.duration}")
        if self.kind == "exponential" and not 0.0 < self.decay <= 1.0:
            raise ValidationError(f"exponential decay must be in (0, 1]; got {self.decay}")

    def __call__(self, t: int) -> float:
        if self.kind == "constant":
            return self.start
        if self.kind == "linear":
            frac = min(1.0, max(0.0, t / self.duration))
            return round(self.start + frac * (self.end - self.start), 15)
        return max(self.end, self.start * math.pow(self.decay, t))

    def values(self, n: int) -> np.ndarray:
        """The first ``n`` values, as an array (what compiled loops consume)."""
        t = np.arange(n, dtype=np.float64)
        if self.kind == "constant":
            return np.full(n, self.start)
        if self.kind == "linear":
            return self.start + np.clip(t / self.duration, 0.0, 1.0) * (self.end - self.start)
        return np.maximum(self.end, self.start * np.power(self.decay, t))
