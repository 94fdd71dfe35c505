"""Finite-horizon planning (text section 2.3 with a deadline): backward induction.

With ``T`` steps to go the optimal values are ``V_T = h`` (the terminal values, 0 by default)
and ``V_t = max_a [r + gamma P V_{t+1}]`` (:func:`markovrl.bellman.bellman_optimality_v`) for
``t = T - 1, ..., 0``: dynamic programming run backwards once, exact after ``T`` backups, with
an optimal policy that depends on the time left (Puterman 1994, section 4.5; pymdptoolbox's
``FiniteHorizon``, QuantEcon's ``backward_induction``). A terminal state is worth 0 at every
stage.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from markovrl import bellman
from markovrl.errors import ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning.common import check_mdp
from markovrl.planning.results import FiniteHorizonResult

__all__ = ["backward_induction"]


def backward_induction(
    mdp: TabularMDP, horizon: int, terminal_values: Any = None
) -> FiniteHorizonResult:
    """The optimal values and non-stationary policy of ``mdp`` over ``horizon`` steps.

    Args:
        mdp: the model (its ``gamma`` discounts each step; 1 is allowed).
        horizon: ``T >= 1``, the number of decisions.
        terminal_values: ``h = V_T`` (default 0), shape ``(S,)``.

    Example:
        >>> import numpy as np
        >>> P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
        >>> mdp = TabularMDP(P, np.array([[1.0, 3.0], [0.0, 0.0]]), gamma=1.0, terminal=[1])
        >>> backward_induction(mdp, 4).V[:, 0].tolist()  # collect 1 while > 3 steps remain
        [6.0, 5.0, 4.0, 3.0, 0.0]
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    if isinstance(horizon, bool) or int(horizon) != horizon or int(horizon) < 1:
        raise ValidationError(f"horizon={horizon} must be a positive integer (steps)")
    T = int(horizon)
    S, A = mdp.n_states, mdp.n_actions
    V = np.zeros((T + 1, S))
    if terminal_values is not None:
        h = np.asarray(terminal_values, dtype=np.float64)
        if h.shape != (S,) or not np.all(np.isfinite(h)):
            raise ValidationError(f"terminal_values must be finite of shape ({S},); got {h.shape}")
        V[T] = np.where(mdp.terminal, 0.0, h)
    Q = np.zeros((T, S, A))
    actions = np.zeros((T, S), dtype=np.int64)
    for t in range(T - 1, -1, -1):
        q = np.asarray(bellman.q_backup(mdp.r, mdp.gamma, mdp.P, V[t + 1], mdp.terminal))
        q[mdp.terminal] = 0.0
        Q[t] = q
        actions[t] = np.argmax(q, axis=1)
        V[t] = np.where(mdp.terminal, 0.0, bellman.greedy_value(q))
    return FiniteHorizonResult(V, Q, actions, T, mdp.gamma, time.perf_counter() - t0)
