"""Advantages and returns for the actor-critic agents: GAE(lambda) over a rollout (text 3.2, 5).

An actor-critic method (text 3.2) weighs each action by how much better it did than the
critic expected. The one-step estimate is the Bellman (TD) error of text 2.1,
``delta_t = r_{t+1} + gamma V(s_{t+1}) - V(s_t)``, built here from
:func:`markovrl.bellman.bellman_target`; generalised advantage estimation (Schulman et
al. 2016) sums them, ``A_t = sum_k (gamma lambda)^k delta_{t+k}``, up to the end of the
episode, and the critic's regression target is ``A_t + V(s_t)``. The two ways an episode
ends are told apart, as in rlax: at a *termination* the next state is absorbing and its
value is 0 (``discount_t = gamma (1 - terminated_t)``); at a *time-limit truncation* the
episode is cut short, so the value of the final observation is bootstrapped, and only
the lambda-trace stops there. :func:`gae` is the single place this is computed. It runs
in numpy on the host, where the rollout already is: a few vector operations per time
step, microseconds for a rollout of CartPole's size, and the compiled update is left with
the loss, its gradient and the optimiser (less to compile before the first update).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from markovrl.bellman import bellman_error, bellman_target

__all__ = ["gae"]


def gae(
    rewards: Any,
    values: Any,
    next_values: Any,
    terminated: Any,
    truncated: Any,
    gamma: Any,
    gae_lambda: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """``(advantages, returns)`` of a rollout by GAE(lambda); arrays shaped ``(T, ...)``.

    Args:
        rewards: ``r_{t+1}``, the reward after the action at time ``t``.
        values: ``V(s_t)``.
        next_values: ``V(s_{t+1})`` of the observation the action led to: the final
            observation of a truncated episode (not the reset one), ``V`` of the last
            observation at the end of the rollout. Ignored where ``terminated``.
        terminated: the episode ended in an absorbing state at ``t + 1``.
        truncated: the episode was cut by a time limit at ``t + 1`` (not terminated).
        gamma, gae_lambda: discount and trace parameter, in [0, 1].

    Returns:
        ``A_t`` and the critic's targets ``A_t + V(s_t)``. With ``gae_lambda = 1`` the
        return is the discounted sum of rewards to the episode's end, plus the
        bootstrapped value where it was truncated or the rollout ended.
    """
    rewards = np.asarray(rewards, np.float32)
    values = np.asarray(values, np.float32)
    next_values = np.asarray(next_values, np.float32)
    term = np.asarray(terminated, np.float32)
    done = np.maximum(term, np.asarray(truncated, np.float32))
    g, lam = np.float32(gamma), np.float32(gae_lambda)
    discount = g * (np.float32(1.0) - term)
    deltas = bellman_error(bellman_target(rewards, discount, next_values), values)
    carry_on = g * lam * (np.float32(1.0) - done)
    adv = np.empty_like(deltas)
    a_next = np.zeros_like(values[0])
    for t in range(len(deltas) - 1, -1, -1):  # backwards: A_t = delta_t + c_t A_{t+1}
        a_next = deltas[t] + carry_on[t] * a_next
        adv[t] = a_next
    return adv, adv + values
