"""The Bellman equations of text sections 2-5, each written once as a pure function.

Everything in markovrl that learns or plans calls these. They hold no environment,
buffer, network or optimiser, only arithmetic over arrays, and they are written against
the array API that numpy and ``jax.numpy`` share, so the same function serves a Q-table
(numpy) and a batch of network outputs inside a jitted DQN update (JAX).

Naming follows the time index of the text: ``r_t`` is the reward ``R_{t+1}`` received
on the move into ``s_t``'s successor, ``q_t`` the action values of the next state
``s_{t+1}``, and ``discount_t = gamma * (1 - terminated)``: termination is folded into
the discount, so no caller writes ``(1 - done)`` and a time-limit truncation (which is
not a termination) still bootstraps.

The one target, :func:`bellman_target`, is ``y = r + discount * v_next``. The rest choose
``v_next``:

=============================  ===========================================  ==========
function                       ``v_next``                                   text
=============================  ===========================================  ==========
:func:`q_learning_target`      ``max_a' Q(s', a')``                         4, 5
:func:`sarsa_target`           ``Q(s', a')`` for the action taken           3.4
:func:`expected_sarsa_target`  ``sum_a' pi(a'|s') Q(s', a')``               2.2
:func:`double_q_learning_target`  ``Q_value(s', argmax_a' Q_select(s', a'))``  (van Hasselt)
:func:`q_backup`               ``E_{s'~P}[V(s')]`` with the model           2.2
=============================  ===========================================  ==========
"""

from __future__ import annotations

from typing import Any

import numpy as np

Array = Any  # a numpy or jax.numpy array

__all__ = [
    "bellman_error",
    "bellman_expectation_q",
    "bellman_expectation_v",
    "bellman_optimality_q",
    "bellman_optimality_v",
    "bellman_target",
    "double_q_learning_target",
    "expected_sarsa_target",
    "greedy_value",
    "q_backup",
    "q_learning_target",
    "sarsa_target",
    "v_from_q",
]


def _xp(x: Any) -> Any:
    """The array namespace of ``x`` (numpy for scalars and lists, jax.numpy for JAX arrays)."""
    ns = getattr(x, "__array_namespace__", None)
    return ns() if ns is not None else np


def bellman_target(r_t: Array, discount_t: Array, v_next: Array) -> Array:
    """The Bellman target ``y = r + discount * v(s')`` (text 2.1: ``R_{t+1} + gamma V(S_{t+1})``).

    >>> float(bellman_target(1.0, 0.9, 0.0))
    1.0
    """
    return r_t + discount_t * v_next


def bellman_error(target: Array, value: Array) -> Array:
    """The Bellman (TD) error ``delta = y - Q(s, a)`` (text 4 and 5)."""
    return target - value


def greedy_value(q: Array) -> Array:
    """``max_a Q(s, a)`` over the last axis: the value of acting greedily."""
    return _xp(q).max(q, axis=-1)


def v_from_q(q: Array, pi: Array) -> Array:
    """``V^pi(s) = sum_a pi(a|s) Q^pi(s, a)`` (text 2.2), over the last axis."""
    return _xp(q).sum(pi * q, axis=-1)


def _take(q: Array, a: Array) -> Array:
    xp = _xp(q)
    idx = xp.expand_dims(xp.asarray(a), axis=-1)
    return xp.squeeze(xp.take_along_axis(q, idx, axis=-1), axis=-1)


def q_learning_target(r_t: Array, discount_t: Array, q_t: Array) -> Array:
    """The Q-learning (and DQN) TD target ``y_t = r_{t+1} + gamma max_a' Q(s_{t+1}, a')``.

    ``q_t`` holds the next state's action values (for DQN, from the target network
    theta-minus); its last axis is the action.

    >>> import numpy as np
    >>> float(q_learning_target(1.0, 0.9, np.array([0.0, 0.0, 0.0, 0.0])))
    1.0
    """
    return bellman_target(r_t, discount_t, greedy_value(q_t))


def sarsa_target(r_t: Array, discount_t: Array, q_t: Array, a_t: Array) -> Array:
    """The SARSA target ``r + gamma Q(s', a')`` with ``a'`` the action actually taken next."""
    return bellman_target(r_t, discount_t, _take(q_t, a_t))


def expected_sarsa_target(r_t: Array, discount_t: Array, q_t: Array, pi_t: Array) -> Array:
    """The expected SARSA target ``r + gamma sum_a' pi(a'|s') Q(s', a')``."""
    return bellman_target(r_t, discount_t, v_from_q(q_t, pi_t))


def double_q_learning_target(
    r_t: Array, discount_t: Array, q_t_value: Array, q_t_selector: Array
) -> Array:
    """The double Q-learning target: select ``a*`` with one estimate, value it with the other.

    ``y = r + gamma Q_value(s', argmax_a' Q_select(s', a'))`` (van Hasselt 2010; in Double
    DQN the online network selects and the target network values).
    """
    a_star = _xp(q_t_selector).argmax(q_t_selector, axis=-1)
    return bellman_target(r_t, discount_t, _take(q_t_value, a_star))


# --------------------------------------------------------------------------- model backups
def q_backup(r: Array, gamma: float, P: Any, v: Array, terminal: Array | None = None) -> Array:
    """``Q(s, a) = r(s, a) + gamma sum_s' P(s'|s, a) V(s')``, terminal successors counting 0.

    The expectation of :func:`bellman_target` under the model (text 2.2). ``r`` has shape
    ``(S, A)``; ``P`` is either a dense ``(S, A, S)`` array or a (scipy) sparse ``(S*A, S)``
    matrix; ``v`` has shape ``(S,)``; ``terminal`` is a boolean mask ``(S,)``.
    """
    xp = _xp(v)
    v_eff = v if terminal is None else xp.where(terminal, 0.0, v)
    if getattr(P, "ndim", 2) == 3:
        expected = P @ v_eff
    else:
        expected = xp.reshape(P @ v_eff, r.shape)
    return bellman_target(r, gamma, expected)


def bellman_expectation_v(
    r: Array, gamma: float, P: Any, v: Array, pi: Array, terminal: Array | None = None
) -> Array:
    """``V(s) <- sum_a pi(a|s) [r(s, a) + gamma sum_s' P(s'|s,a) V(s')]`` (text 2.1-2.2)."""
    return v_from_q(q_backup(r, gamma, P, v, terminal), pi)


def bellman_expectation_q(
    r: Array, gamma: float, P: Any, q: Array, pi: Array, terminal: Array | None = None
) -> Array:
    """``Q(s,a) <- r(s,a) + gamma sum_s' P(s'|s,a) sum_a' pi(a'|s') Q(s',a')`` (text 2.2)."""
    return q_backup(r, gamma, P, v_from_q(q, pi), terminal)


def bellman_optimality_v(
    r: Array, gamma: float, P: Any, v: Array, terminal: Array | None = None
) -> Array:
    """``V(s) <- max_a [r(s, a) + gamma sum_s' P(s'|s,a) V(s')]`` (text 2.3)."""
    return greedy_value(q_backup(r, gamma, P, v, terminal))


def bellman_optimality_q(
    r: Array, gamma: float, P: Any, q: Array, terminal: Array | None = None
) -> Array:
    """``Q(s,a) <- r(s,a) + gamma sum_s' P(s'|s,a) max_a' Q(s',a')`` (text 2.3)."""
    return q_backup(r, gamma, P, greedy_value(q), terminal)
