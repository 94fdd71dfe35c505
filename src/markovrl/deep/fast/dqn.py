"""DQN's speed work (text section 5): acting on the host and a phase's targets at once.

Both are switched on by ``DQNConfig.fast`` and compute what the plain path computes:
:func:`host_greedy` is ``argmax_a Q(s, a; theta)`` of an MLP :class:`QNetwork` evaluated
in numpy on the host (acting is a few observations per env step, and a device round trip
costs more than the arithmetic), reading theta as numpy views of the device's CPU
buffers; :func:`targets_at_once` is ``Q(s', . ; theta^-)`` for every minibatch of a
training phase in slices of about :data:`TARGET_SLICE_ROWS` rows, which XLA:CPU
multiplies faster than one minibatch at a time (valid when theta-minus is fixed within
the phase, that is when it is copied at env steps).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["TARGET_SLICE_ROWS", "batches_per_slice", "host_greedy", "targets_at_once"]

#: rows of Q(s', . ; theta-) computed in one product when a phase's targets are had at once
TARGET_SLICE_ROWS = 1024


def batches_per_slice(g: int, rows: int) -> int:
    """The most minibatches (a divisor of ``g``) whose rows fit in one target slice."""
    return max(
        d for d in range(1, g + 1) if g % d == 0 and d * rows <= max(rows, TARGET_SLICE_ROWS)
    )


def targets_at_once(q_values: Callable[[Any, Any], Any], target_params: Any, next_obs: Any) -> Any:
    """``Q(s', . ; theta^-)`` of ``next_obs`` (g minibatches, rows, ...) as (g, rows, actions)."""
    import jax

    g, rows = next_obs.shape[:2]
    per = batches_per_slice(g, rows)
    slices = next_obs.reshape((g // per, per * rows, *next_obs.shape[2:]))
    return jax.lax.map(lambda x: q_values(target_params, x), slices).reshape(g, rows, -1)


def host_greedy(
    net: Any, params: Any, rows: bool = False
) -> Callable[[np.ndarray], np.ndarray] | None:
    """``argmax_a Q(s, a; theta)`` of an MLP :class:`QNetwork` on the host, else None.

    The hidden layers and the Q head go through one compiled call
    (:func:`markovrl.deep.fast.host.mlp_argmax`); the dueling head ``V + A - mean A`` is
    numpy. The parameters are numpy views of the device's CPU buffers, not copies. With
    ``rows=True`` every batch goes through the compiled kernel, so each row's action is
    the one it gets alone (:func:`markovrl.deep.fast.host.argmax_rows`); a dueling head
    then gives None.
    """
    import jax

    from markovrl.deep.fast.host import (
        argmax_rows,
        dense_layers,
        mlp_argmax,
        mlp_forward,
        pack_layers,
    )
    from markovrl.deep.networks import QNetwork

    if type(net) is not QNetwork or net.torso != "mlp" or (rows and net.dueling):
        return None
    p = jax.tree.map(np.asarray, params)["params"]
    hidden = dense_layers(p["MLP_0"], len(net.features))
    names = ("value", "advantage") if net.dueling else ("q",)
    head = [(np.asarray(p[k]["kernel"]), np.asarray(p[k]["bias"])) for k in names]
    if not net.dueling:
        layers = hidden + head
        packed = pack_layers(layers)

        def greedy(obs: np.ndarray) -> np.ndarray:
            return mlp_argmax(layers, obs, packed)

        def greedy_rows(obs: np.ndarray) -> np.ndarray:
            return argmax_rows(packed, obs)

        return greedy_rows if rows else greedy

    def dueling(obs: np.ndarray) -> np.ndarray:
        h = mlp_forward(hidden, obs, "relu") if hidden else obs
        v = h @ head[0][0] + head[0][1]
        a = h @ head[1][0] + head[1][1]
        return np.argmax(v + a - a.mean(axis=-1, keepdims=True), axis=-1)

    return dueling
