"""Average-reward planning (the undiscounted criterion of Puterman 1994, chapter 8).

The gain ``g = lim_n (1/n) E[sum_{t<n} R_{t+1}]`` and a bias ``h`` solve the average-reward
optimality equation ``g + h(s) = max_a [r(s, a) + sum_s' P(s'|s, a) h(s')]``, ``h`` being
unique up to a constant (fixed here by ``h(reference_state) = 0``) when the MDP is unichain.
:func:`relative_value_iteration` iterates ``h <- h + tau (T h - h)`` and subtracts the value at
the reference state after each sweep (White 1963); ``T h`` is :func:`markovrl.bellman.q_backup`
at discount 1 maximised over actions, and ``tau < 1`` is the aperiodicity transformation
(Puterman section 8.5.4: the same gain and optimal policies, but no periodic oscillation). For
any ``h``, ``min_s (T h - h)(s) <= g* <= max_s (T h - h)(s)`` (Puterman Theorem 8.5.5), so the
iteration stops when that span is below ``tol``: the returned gain (the midpoint) is within
``tol / 2`` of ``g*`` and the greedy policy's gain within ``tol`` of it. A terminal state is
taken as absorbing with reward 0.
"""

from __future__ import annotations

import time

import numpy as np

from markovrl import bellman
from markovrl.errors import ConvergenceError, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning.common import check_max_iter, check_mdp, check_tol
from markovrl.planning.results import AverageRewardResult
from markovrl.policies import deterministic

__all__ = ["relative_value_iteration"]


def _undiscounted_q(mdp: TabularMDP, h: np.ndarray) -> np.ndarray:
    """``r + P h`` with terminal states absorbing at reward 0."""
    q = np.asarray(bellman.q_backup(mdp.r, 1.0, mdp.P, h))
    q[mdp.terminal] = h[mdp.terminal, None]
    return q


def relative_value_iteration(
    mdp: TabularMDP,
    tol: float = 1e-6,
    max_iter: int | None = None,
    reference_state: int = 0,
    tau: float = 0.5,
) -> AverageRewardResult:
    """The optimal gain, a bias and a gain-optimal policy of a unichain ``mdp``.

    Args:
        mdp: the model (its ``gamma`` is ignored: the criterion is the long-run average).
        tol: stop when ``span(T h - h) < tol``; the gain is then within ``tol / 2``.
        max_iter: cap on sweeps (default 100,000, then raise).
        reference_state: the state whose bias is 0.
        tau: the aperiodicity transformation's weight in ``(0, 1]``.

    Raises:
        ConvergenceError: the span does not fall below ``tol`` within the default cap: the
            gain may differ between states (a multichain MDP), which this method does not
            handle.

    Example:
        >>> import numpy as np
        >>> P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [1.0, 0.0]]])
        >>> R = np.array([[1.0, 4.0], [0.0, 0.0]])  # stay for 1, or 4 then 0 (2 a step)
        >>> round(relative_value_iteration(TabularMDP(P, R, gamma=1.0)).gain, 6)
        2.0
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    if not 0.0 < float(tau) <= 1.0:
        raise ValidationError(f"tau={tau} must be in (0, 1]")
    ref = int(reference_state)
    if not 0 <= ref < mdp.n_states:
        raise ValidationError(f"reference_state={reference_state} is not in 0..{mdp.n_states - 1}")
    cap = max_iter if max_iter is not None else 100_000
    h = np.zeros(mdp.n_states)
    spans: list[float] = []
    converged = False
    lo = hi = 0.0
    while len(spans) < cap:
        d = np.asarray(bellman.greedy_value(_undiscounted_q(mdp, h))) - h
        lo, hi = float(d.min()), float(d.max())
        spans.append(hi - lo)
        if not np.isfinite(hi - lo):
            raise ConvergenceError("relative value iteration diverged (non-finite values)")
        if hi - lo < tol:
            converged = True
            break
        h = h + tau * d
        h -= h[ref]
    if not converged and max_iter is None:
        raise ConvergenceError(
            f"relative value iteration: span(T h - h) = {spans[-1]:.3g} did not fall below "
            f"{tol:g} in {cap} sweeps; the gain may differ between states (a multichain MDP)"
        )
    g = 0.5 * (lo + hi)
    q = _undiscounted_q(mdp, h) - g
    actions = np.argmax(q, axis=1).astype(np.int64)
    pi = deterministic(actions, q.shape[1])
    return AverageRewardResult(
        gain=g,
        gain_bounds=(lo, hi),
        bias=h - h[ref],
        Q=q,
        policy=pi,
        actions=actions,
        iterations=len(spans),
        residuals=np.asarray(spans),
        converged=converged,
        seconds=time.perf_counter() - t0,
        tol=tol,
        reference_state=ref,
    )
