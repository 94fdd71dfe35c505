"""The networks of text section 5: ``Q(s, a; theta)`` as an MLP or the Nature CNN, in flax.

"In DQN, the network takes only the state s as input" and outputs one value per action
(the text's figure): :class:`QNetwork` is a torso (:class:`MLP` for vectors,
:class:`NatureCNN` for stacked 84x84 frames, Mnih et al. 2015) followed by a linear head
with ``n_actions`` outputs, or the dueling head ``V(s) + A(s, a) - mean_a A(s, a)``
(Wang et al. 2016). Actor-critic agents reuse the torsos with policy and value heads.
Pixel inputs arrive as uint8 and are scaled to [0, 1] inside the network, so replay
buffers can keep bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax.numpy as jnp

__all__ = ["MLP", "NatureCNN", "QNetwork", "make_torso"]


class MLP(nn.Module):
    """Fully connected layers with ReLU (or tanh) after each."""

    features: Sequence[int] = (64, 64)
    activation: str = "relu"

    @nn.compact
    def __call__(self, x: Any) -> Any:
        act = nn.relu if self.activation == "relu" else nn.tanh
        x = x.reshape((x.shape[0], -1)).astype(jnp.float32)
        for i, f in enumerate(self.features):
            x = act(nn.Dense(f, name=f"dense_{i}")(x))
        return x


class NatureCNN(nn.Module):
    """The convolutional torso of Mnih et al. (2015): 32x8x8/4, 64x4x4/2, 64x3x3/1, 512.

    Input: ``(batch, 84, 84, frames)`` (channels last), uint8 or float in [0, 255].
    """

    hidden: int = 512

    @nn.compact
    def __call__(self, x: Any) -> Any:
        x = x.astype(jnp.float32) / 255.0
        x = nn.relu(nn.Conv(32, (8, 8), strides=(4, 4), padding="VALID", name="conv_0")(x))
        x = nn.relu(nn.Conv(64, (4, 4), strides=(2, 2), padding="VALID", name="conv_1")(x))
        x = nn.relu(nn.Conv(64, (3, 3), strides=(1, 1), padding="VALID", name="conv_2")(x))
        x = x.reshape((x.shape[0], -1))
        return nn.relu(nn.Dense(self.hidden, name="dense")(x))


def make_torso(
    kind: str, features: Sequence[int] = (64, 64), activation: str = "relu"
) -> nn.Module:
    """``"mlp"`` or ``"nature_cnn"``."""
    if kind == "mlp":
        return MLP(tuple(features), activation)
    if kind == "nature_cnn":
        return NatureCNN()
    from markovrl.errors import ConfigError

    raise ConfigError(f"network must be 'mlp' or 'nature_cnn'; got {kind!r}")


class QNetwork(nn.Module):
    """``Q(s, . ; theta)``: a torso, then one output per action (optionally dueling)."""

    n_actions: int
    torso: str = "mlp"
    features: Sequence[int] = (64, 64)
    dueling: bool = False

    @nn.compact
    def __call__(self, x: Any) -> Any:
        h = make_torso(self.torso, self.features)(x)
        if not self.dueling:
            return nn.Dense(self.n_actions, name="q")(h)
        v = nn.Dense(1, name="value")(h)
        a = nn.Dense(self.n_actions, name="advantage")(h)
        return v + a - a.mean(axis=-1, keepdims=True)
