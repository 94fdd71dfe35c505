"""The actor-critic's speed work (text section 3.3): separate torsos run as one MLP.

Switched on by ``OnPolicyConfig.fast``. For a small batch (A2C's 8 envs x 5 steps) the
actor's and the critic's torsos run as one MLP, :func:`joint_torsos`: the first layers
side by side, the later ones and the two heads block-diagonal. The extra terms are exact
zeros; what it saves is half the matrix products and their gradients, which at a few
dozen rows cost more to compile and dispatch than to compute. On larger batches (PPO's
minibatches) the zero blocks would cost more than they save: :func:`use_joint` says
when. Acting on the host is :mod:`markovrl.deep.fast.host`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["JOINT_MAX_ROWS_X_WIDTH", "joint_torsos", "use_joint"]

#: the largest batch rows x widest layer for which the two torsos run as one MLP
JOINT_MAX_ROWS_X_WIDTH = 4096


def use_joint(rows: int, features: Sequence[int]) -> bool:
    """Whether a batch of ``rows`` through torsos of widths ``features`` runs jointly."""
    return rows * max(features) <= JOINT_MAX_ROWS_X_WIDTH


def joint_torsos(params: Any, x: Any, n_layers: int, act: Callable[[Any], Any]) -> tuple[Any, Any]:
    """``(pi head, V(s))`` of separate actor and critic MLP torsos, as one block-diagonal MLP."""
    import jax.numpy as jnp
    from jax.scipy.linalg import block_diag

    actor, critic = params["actor_torso"], params["critic_torso"]
    pi, v = params["pi_head"], params["v_head"]
    h = x
    for i in range(n_layers):
        a, c = actor[f"dense_{i}"], critic[f"dense_{i}"]
        if i == 0:
            w = jnp.concatenate([a["kernel"], c["kernel"]], axis=1)
        else:
            w = block_diag(a["kernel"], c["kernel"])
        h = act(h @ w + jnp.concatenate([a["bias"], c["bias"]]))
    out = h @ block_diag(pi["kernel"], v["kernel"]) + jnp.concatenate([pi["bias"], v["bias"]])
    return out[:, :-1], out[:, -1]
