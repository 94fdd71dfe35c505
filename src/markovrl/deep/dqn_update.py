"""One seed's DQN update as a value: the training phase of text section 5's DQN, taken out
of an agent and put back.

A :class:`~markovrl.deep.dqn.DQN` agent takes each training phase's ``gradient_steps``
optimiser steps on ``L(theta)`` with one function ``train_phase(state, batches) ->
(state, (losses, deltas))`` over the device tuple ``(theta, theta-, optimiser state,
updates)``. :func:`train_phase` hands that function out, and :func:`use_train_phase`
makes the agent call another one in its place (one that computes the same numbers, such
as :mod:`markovrl.deep.seeds`' batched call), so that everything else the agent does
(acting, replay, its RNG streams, checkpoints) stays the agent's own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["TrainPhase", "train_phase", "use_train_phase"]

TrainPhase = Callable[[Any, Any], Any]
"""``(state, batches) -> (state, (losses, deltas))`` for one seed's training phase."""


def train_phase(agent: Any) -> TrainPhase:
    """The jitted training phase ``agent`` calls (shared by agents of one network and rule)."""
    fn: TrainPhase = agent._fns["train_phase"]
    return fn


def use_train_phase(agent: Any, fn: TrainPhase) -> None:
    """Make ``agent`` call ``fn`` for its training phases (the shared table is left alone)."""
    agent._fns = {**agent._fns, "train_phase": fn}
