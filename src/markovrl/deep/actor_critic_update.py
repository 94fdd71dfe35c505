"""One seed's actor-critic update as a value: the step of A2C and PPO (text section 5's
actor-critic methods) on one rollout, taken out of an agent and put back.

An :class:`~markovrl.deep.actor_critic.OnPolicyAgent` updates its flat parameter vector
theta on each rollout with one compiled function ``train_step(theta, opt_state, key,
batch, lr, extra) -> (theta, opt_state, key, metrics)``. :func:`train_step` hands that
function out and :func:`use_train_step` makes the agent call another one in its place
(one computing the same numbers, such as :mod:`markovrl.deep.seeds`' batched call), so
that collecting rollouts, GAE, the RNG streams and checkpoints stay the agent's own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["TrainStep", "train_step", "use_train_step"]

TrainStep = Callable[..., Any]
"""``(theta, opt_state, key, batch, lr, extra) -> (theta, opt_state, key, metrics)``."""


def train_step(agent: Any) -> TrainStep:
    """The compiled update ``agent`` calls (shared by agents of one setting, seed aside)."""
    fn: TrainStep = agent._train_step
    return fn


def use_train_step(agent: Any, fn: TrainStep) -> None:
    """Make ``agent`` call ``fn`` for its updates."""
    agent._train_step = fn
