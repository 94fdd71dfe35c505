"""A greedy evaluation's episodes played side by side (the yardstick of text section 5's agents).

:func:`markovrl.agent.evaluate_policy_in_env` plays episode ``i`` from ``reset(seed=seed + i)``
to its end, then the next. The episodes do not depend on one another, so on CartPole
(:class:`markovrl.envs.cartpole_copies.CartPoleCopies`) :func:`lockstep_evaluation` plays
them all at once: each step takes every playing episode's greedy action in one call of
``rows`` and steps every playing copy in one compiled call. ``rows`` must give each row the
action ``act`` gives it alone (:func:`markovrl.deep.fast.host.argmax_rows`); then the
returns, lengths, truncations and cap are exactly those of the plain evaluation, which
``tests/test_deep_fast_evaluation.py`` checks. Any other env gets ``None`` (play it the
plain way).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from markovrl.agent import EvalResult, evaluation_cap, evaluation_counts
from markovrl.envs.cartpole_copies import CartPoleCopies

__all__ = ["lockstep_evaluation"]


def lockstep_evaluation(
    env: Any,
    rows: Callable[[np.ndarray], np.ndarray],
    episodes: int = 10,
    seed: int = 0,
    max_episode_steps: int | None = None,
) -> EvalResult | None:
    """The greedy evaluation of ``rows`` in ``env`` with its episodes in lockstep; None
    when ``env`` is not a CartPole that :class:`CartPoleCopies` can copy exactly.

    ``env`` itself is not stepped. The arguments mean what they mean for
    :func:`markovrl.agent.evaluate_policy_in_env` (greedy only: no epsilon).
    """
    episodes, seed = evaluation_counts(episodes, seed)
    copies = CartPoleCopies.twin_of(env, episodes)
    if copies is None:
        return None
    cap = evaluation_cap(env, max_episode_steps)
    last = min(cap, copies.time_limit or cap)  # the step an episode is cut at, if it lasts
    obs = copies.reset([seed + i for i in range(episodes)])
    returns = np.zeros(episodes, np.float64)
    lengths = np.zeros(episodes, np.int64)
    playing = np.ones(episodes, np.bool_)
    cut = 0
    while playing.any():
        copies.step(rows(obs), playing)
        returns += playing  # CartPole's reward: 1.0 for every step, the last included
        lengths += playing
        ended = playing & (copies.terminated | (lengths >= last))
        cut += int(np.count_nonzero(ended & ~copies.terminated))
        playing &= ~ended
    return EvalResult.from_episodes(returns.tolist(), lengths.tolist(), cut, cap)
