"""DQN's update compiled (text section 5), and one seed's training phase as a value.

:func:`functions` builds, once per network and update rule (cached, so agents share the
compiles), the jitted functions a :class:`~markovrl.deep.dqn.DQN` agent calls: ``Q(s, . ;
theta)``, the greedy action, the target copy and the training phase, which runs
:func:`markovrl.deep.dqn.update_fn` (the optimiser step on
:func:`markovrl.deep.dqn.td_loss_fn`) once per minibatch in one compiled call
(:func:`compiled_phase`). An agent takes each training phase's ``gradient_steps``
optimiser steps on ``L(theta)`` with one function ``train_phase(state, batches) ->
(state, (losses, deltas))`` over the device tuple ``(theta, theta-, optimiser state,
updates)``. :func:`train_phase` hands that function out, and :func:`use_train_phase`
makes the agent call another one in its place (one that computes the same numbers, such
as :mod:`markovrl.deep.seeds`' batched call), so that everything else the agent does
(acting, replay, its RNG streams, checkpoints) stays the agent's own.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, Literal

from markovrl.deep.replay import ReplaySample

__all__ = ["TrainPhase", "compiled_phase", "functions", "train_phase", "use_train_phase"]

TrainPhase = Callable[[Any, Any], Any]
"""``(state, batches) -> (state, (losses, deltas))`` for one seed's training phase."""


def train_phase(agent: Any) -> TrainPhase:
    """The jitted training phase ``agent`` calls (shared by agents of one network and rule)."""
    fn: TrainPhase = agent._fns["train_phase"]
    return fn


def use_train_phase(agent: Any, fn: TrainPhase) -> None:
    """Make ``agent`` call ``fn`` for its training phases (the shared table is left alone)."""
    agent._fns = {**agent._fns, "train_phase": fn}


def compiled_phase(
    one_update: Callable[..., Any], q_values: Callable[[Any, Any], Any], at_once: bool
) -> Callable[..., Any]:
    """A training phase, ``train_phase(state, batches, lr_scale=None)``, jitted.

    ``at_once``: theta- is fixed within the phase, so its ``Q(s', .)`` for every
    minibatch is computed in one go (:func:`markovrl.deep.fast.dqn.targets_at_once`).
    """
    import jax

    from markovrl.deep.fast.dqn import targets_at_once

    @jax.jit
    def train_phase(state: Any, batches: ReplaySample, lr_scale: Any = None) -> Any:
        """The phase's ``gradient_steps`` updates, one per minibatch, as one compiled call.

        ``lr_scale`` (None: 1) multiplies the step size for the whole phase."""
        # XLA:CPU runs a convolution's gradient inside a loop ~10x slower: one update of
        # a phase (Atari's train every 4 steps) is called directly, short phases unrolled
        g = batches.rewards.shape[0]
        if g == 1:
            b = jax.tree.map(lambda x: x[0], batches)
            state, out = one_update(state, (b, None), lr_scale)
            return state, jax.tree.map(lambda x: x[None], out)
        q_next = targets_at_once(q_values, state[1], batches.next_obs) if at_once else None
        return jax.lax.scan(
            functools.partial(one_update, lr_scale=lr_scale),
            state,
            (batches, q_next),
            unroll=True if g <= 8 else 1,
        )

    return train_phase


@functools.lru_cache(maxsize=64)
def functions(
    net: Any,
    one_hot: int,
    loss_kind: Literal["huber", "squared"],
    double_q: bool,
    target_network: bool,
    per_update_target: bool,
    interval: int,
    tau: float,
    optimizer: str,
    lr: float,
    max_grad_norm: float,
    fast: bool = True,
) -> dict[str, Any]:
    """The jitted functions of one network and update rule (cached, so agents share compiles)."""
    import jax
    import jax.numpy as jnp

    from markovrl.deep import losses
    from markovrl.deep.dqn import td_loss_fn, update_fn
    from markovrl.deep.dqn_config import make_optimizer
    from markovrl.deep.networks import QNetwork, q_forward

    own = fast and type(net) is QNetwork  # markovrl's own network: its MLP by q_forward
    opt = make_optimizer(optimizer, lr, max_grad_norm)

    def q_values(params: Any, obs: Any) -> Any:
        x = jax.nn.one_hot(obs, one_hot) if one_hot else obs
        return q_forward(net, params, x) if own else net.apply(params, x)

    def polyak(target: Any, params: Any) -> Any:
        return losses.polyak_update(target, params, tau)

    loss_fn = td_loss_fn(q_values, loss_kind, double_q)
    one_update = update_fn(loss_fn, opt, polyak, target_network, per_update_target, interval)
    # theta- copied at env steps is fixed within a phase: its Q(s', .) can be had at once
    at_once = own and net.torso == "mlp" and target_network and not per_update_target

    @jax.jit
    def greedy(params: Any, obs: Any) -> Any:
        return jnp.argmax(q_values(params, obs), axis=-1)

    return {
        "q_values": jax.jit(q_values),
        "train_phase": compiled_phase(one_update, q_values, at_once),
        "greedy": greedy,
        "polyak": jax.jit(polyak),
        "opt": opt,
    }
