"""The networks of text sections 3.2 and 5: ``Q(s, a; theta)``, and ``pi`` with ``V``, in flax.

"In DQN, the network takes only the state s as input" and outputs one value per action
(the text's figure): :class:`QNetwork` is a torso (:class:`MLP` for vectors,
:class:`NatureCNN` for stacked 84x84 frames, Mnih et al. 2015, :class:`MinAtarCNN` for
MinAtar's 10x10 object channels, Young & Tian 2019) followed by a linear head
with ``n_actions`` outputs, or the dueling head ``V(s) + A(s, a) - mean_a A(s, a)``
(Wang et al. 2016). Text 3.2's actor-critic, :class:`ActorCritic`, puts a policy head
``pi(a | s; theta)`` (the logits of a categorical distribution, or the mean of a diagonal
Gaussian with a learned, state-independent log standard deviation) and a value head
``V(s; w)`` on one shared torso or two separate ones (an MLP, or the Nature CNN);
:func:`forward` evaluates it from its parameter tree.
Pixel inputs arrive as uint8 and are scaled to [0, 1] inside the network, so replay
buffers can keep bytes. :func:`q_forward` evaluates a :class:`QNetwork` straight from
its parameter tree with :func:`dense`, an affine layer whose kernel gradient is written in
the form XLA:CPU runs fastest, and :func:`patch_conv`, a convolution as one product of its
patches; the flax modules stay the definitions the tests hold them to.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from markovrl.deep.fast.actor_critic import joint_torsos, use_joint

__all__ = [
    "MLP",
    "TORSOS",
    "ActorCritic",
    "MinAtarCNN",
    "NatureCNN",
    "QNetwork",
    "dense",
    "forward",
    "kernel_grad",
    "make_torso",
    "mlp_layers",
    "mlp_param_shapes",
    "q_forward",
]

#: a layer with at most this many outputs (or inputs) gets its kernel gradient as one
#: vector-matrix product per output (input), which XLA:CPU computes faster than one
#: thin ``x.T @ g``.
FEW_COLUMNS = 8


def _dense_stack(x: Any, features: Sequence[int], activation: str, kernel_init: Any = None) -> Any:
    """``x`` flattened through flax ``Dense`` layers ``dense_0, dense_1, ...`` of widths
    ``features``, ReLU (or tanh) after each, inside the calling module's scope.

    ``kernel_init`` (None: flax's default, LeCun normal) initialises the kernels."""
    act = nn.relu if activation == "relu" else nn.tanh
    x = x.reshape((x.shape[0], -1)).astype(jnp.float32)
    for i, f in enumerate(features):
        if kernel_init is None:
            layer = nn.Dense(f, name=f"dense_{i}")
        else:
            layer = nn.Dense(f, kernel_init=kernel_init, name=f"dense_{i}")
        x = act(layer(x))
    return x


class MLP(nn.Module):
    """Fully connected layers with ReLU (or tanh) after each."""

    features: Sequence[int] = (64, 64)
    activation: str = "relu"

    @nn.compact
    def __call__(self, x: Any) -> Any:
        return _dense_stack(x, self.features, self.activation)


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


class MinAtarCNN(nn.Module):
    """The torso of Young & Tian (2019) (MinAtar's ``examples/dqn.py``): 16x3x3/1, 128.

    One convolution of 16 3x3 filters, stride 1, no padding (10x10 -> 8x8), ReLU, then a
    fully connected layer of 128 ReLU units: a quarter of the Nature CNN's filters and
    units. Input: ``(batch, 10, 10, channels)`` (channels last) of 0/1 values, uint8, bool
    or float; they are used as they are (no scaling).
    """

    hidden: int = 128

    @nn.compact
    def __call__(self, x: Any) -> Any:
        x = x.astype(jnp.float32)
        x = nn.relu(nn.Conv(16, (3, 3), strides=(1, 1), padding="VALID", name="conv")(x))
        x = x.reshape((x.shape[0], -1))
        return nn.relu(nn.Dense(self.hidden, name="dense")(x))


#: The torsos :func:`make_torso` builds, by name.
TORSOS: tuple[str, ...] = ("mlp", "nature_cnn", "minatar_cnn")


def make_torso(
    kind: str, features: Sequence[int] = (64, 64), activation: str = "relu"
) -> nn.Module:
    """``"mlp"``, ``"nature_cnn"`` or ``"minatar_cnn"``."""
    if kind == "mlp":
        return MLP(tuple(features), activation)
    if kind == "nature_cnn":
        return NatureCNN()
    if kind == "minatar_cnn":
        return MinAtarCNN()
    from markovrl.errors import ConfigError

    raise ConfigError(f"network must be one of {', '.join(TORSOS)}; got {kind!r}")


def kernel_grad(x: Any, g: Any) -> Any:
    """``x.T @ g``: the gradient of ``x @ kernel`` with respect to ``kernel`` for the cotangent ``g``.

    A head with a few outputs (DQN's ``n_actions``, a value head) or a first layer with a
    few inputs (CartPole's 4) has a thin kernel, and XLA:CPU's general matrix product
    runs such a product an order of magnitude below its speed; one vector-matrix
    product per thin column is the same sum, computed quickly.
    """
    if g.shape[1] <= FEW_COLUMNS:
        return jnp.stack([g[:, j] @ x for j in range(g.shape[1])], axis=1)
    if x.shape[1] <= FEW_COLUMNS:
        return jnp.stack([x[:, i] @ g for i in range(x.shape[1])], axis=0)
    return x.T @ g


@jax.custom_vjp
def dense(x: Any, kernel: Any, bias: Any) -> Any:
    """``x @ kernel + bias`` for ``x`` of shape ``(batch, in)`` (flax's ``Dense``).

    Its gradient with respect to the kernel is taken through :func:`kernel_grad`.
    """
    return x @ kernel + bias


def _dense_fwd(x: Any, kernel: Any, bias: Any) -> tuple[Any, tuple[Any, Any]]:
    return dense(x, kernel, bias), (x, kernel)


def _dense_bwd(res: tuple[Any, Any], g: Any) -> tuple[Any, Any, Any]:
    x, kernel = res
    return g @ kernel.T, kernel_grad(x, g), jnp.sum(g, axis=0)


dense.defvjp(_dense_fwd, _dense_bwd)


def mlp_layers(tree: Any, x: Any, n: int, act: Any = jax.nn.relu) -> Any:
    """``x`` through the flax ``Dense`` layers ``dense_0 .. dense_{n-1}`` of ``tree``, ``act`` after each."""
    for i in range(n):
        layer = tree[f"dense_{i}"]
        x = act(dense(x, layer["kernel"], layer["bias"]))
    return x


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


def patch_conv(x: Any, kernel: Any, bias: Any) -> Any:
    """``nn.Conv``'s stride-1 ``VALID`` convolution of ``x`` (batch, H, W, C) with ``kernel``
    (kh, kw, C, F), as one product of its kh x kw patches with the kernel (im2col).

    The same sums as the convolution, through :func:`dense`: XLA:CPU runs a small
    convolution's gradient in a loop far slower than this product's
    (``benchmarks/patch_conv.py``: the MinAtar CNN's update; the Nature CNN's larger,
    strided convolutions gain nothing and stay ``nn.Conv``).
    """
    kh, kw = kernel.shape[0], kernel.shape[1]
    h, w = x.shape[1] - kh + 1, x.shape[2] - kw + 1
    patches = jnp.concatenate(
        [x[:, i : i + h, j : j + w, :] for i in range(kh) for j in range(kw)], axis=-1
    )
    rows = dense(
        patches.reshape((-1, patches.shape[-1])), kernel.reshape((-1, kernel.shape[-1])), bias
    )
    return rows.reshape((x.shape[0], h, w, -1))


def q_forward(net: QNetwork, params: Any, x: Any) -> Any:
    """``Q(s, . ; theta)`` of a batch: what ``net.apply(params, x)`` computes.

    An MLP torso and the MinAtar CNN are evaluated here from the parameter tree, every
    product through :func:`dense` (the MinAtar convolution through :func:`patch_conv`), so
    that their gradients avoid XLA:CPU's slow thin products and convolution loops. The
    Nature CNN goes through ``net.apply``.
    """
    if net.torso not in ("mlp", "minatar_cnn"):
        return net.apply(params, x)
    p = params["params"]
    if net.torso == "mlp":
        flat = x.reshape((x.shape[0], -1)).astype(jnp.float32)
        h = mlp_layers(p["MLP_0"], flat, len(net.features))
    else:
        t = p["MinAtarCNN_0"]
        conv = patch_conv(x.astype(jnp.float32), t["conv"]["kernel"], t["conv"]["bias"])
        z = jax.nn.relu(conv).reshape((x.shape[0], -1))
        h = jax.nn.relu(dense(z, t["dense"]["kernel"], t["dense"]["bias"]))
    if not net.dueling:
        return dense(h, p["q"]["kernel"], p["q"]["bias"])
    v = dense(h, p["value"]["kernel"], p["value"]["bias"])
    a = dense(h, p["advantage"]["kernel"], p["advantage"]["bias"])
    return v + a - a.mean(axis=-1, keepdims=True)


# --------------------------------------------------------------------------- actor-critic
class _Torso(nn.Module):
    """An MLP with orthogonal initialisation (gain sqrt 2), or the Nature CNN."""

    kind: str = "mlp"
    features: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x: Any) -> Any:
        if self.kind == "nature_cnn":
            return NatureCNN()(x)
        init = nn.initializers.orthogonal(math.sqrt(2.0))
        return _dense_stack(x, self.features, self.activation, kernel_init=init)


class ActorCritic(nn.Module):
    """``pi(. | s; theta)`` and ``V(s; w)``: returns ``(logits or mean, value)``.

    ``shared=True`` puts both heads on one torso; otherwise the actor and the critic
    have their own (the Stable-Baselines3 default for MLPs). A Gaussian policy's
    ``log_std`` is a free parameter (state-independent), initialised to ``log_std_init``.
    """

    action_dim: int
    discrete: bool
    torso: str = "mlp"
    features: Sequence[int] = (64, 64)
    activation: str = "tanh"
    shared: bool = False
    log_std_init: float = 0.0

    def setup(self) -> None:
        self.actor_torso = _Torso(self.torso, tuple(self.features), self.activation)
        if not self.shared:
            self.critic_torso = _Torso(self.torso, tuple(self.features), self.activation)
        self.pi_head = nn.Dense(self.action_dim, kernel_init=nn.initializers.orthogonal(0.01))
        self.v_head = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))
        if not self.discrete:
            self.log_std = self.param(
                "log_std", nn.initializers.constant(self.log_std_init), (self.action_dim,)
            )

    def __call__(self, x: Any) -> tuple[Any, Any]:
        h = self.actor_torso(x)
        hv = h if self.shared else self.critic_torso(x)
        return self.pi_head(h), self.v_head(hv)[..., 0]


def mlp_param_shapes(net: ActorCritic, obs_shape: Sequence[int]) -> dict[str, Any]:
    """The parameter tree flax builds for an MLP ``net``, as shapes, without tracing ``init``.

    ``{"actor_torso": {"dense_i": {"bias", "kernel"}}, "critic_torso": ...,
    "pi_head": ..., "v_head": ..., "log_std"}`` (no critic torso when shared, no
    ``log_std`` for a categorical policy); tested against ``jax.eval_shape(net.init)``.
    """
    f32 = np.dtype(np.float32)

    def layer(n_in: int, n_out: int) -> dict[str, Any]:
        return {
            "bias": jax.ShapeDtypeStruct((n_out,), f32),
            "kernel": jax.ShapeDtypeStruct((n_in, n_out), f32),
        }

    widths = [math.prod(obs_shape), *net.features]
    torso = {f"dense_{i}": layer(widths[i], widths[i + 1]) for i in range(len(net.features))}
    tree: dict[str, Any] = {
        "actor_torso": torso,
        "pi_head": layer(widths[-1], net.action_dim),
        "v_head": layer(widths[-1], 1),
    }
    if not net.shared:
        tree["critic_torso"] = torso  # the same shapes (the structs are immutable)
    if not net.discrete:
        tree["log_std"] = jax.ShapeDtypeStruct((net.action_dim,), f32)
    return tree


def forward(net: ActorCritic, params: Any, obs: Any, fast: bool = True) -> tuple[Any, Any]:
    """``(logits or Gaussian mean, V(s))`` of a batch: what ``net.apply`` computes.

    MLP torsos are evaluated here directly from the parameter tree, with the operations
    of the flax module (:class:`ActorCritic`, the reference the tests hold this to) but
    without flax's module machinery, which costs tens of milliseconds each time an
    update is traced for compilation. With ``fast``, separate torsos on a small batch
    run as one block-diagonal MLP (:func:`markovrl.deep.fast.actor_critic.joint_torsos`).
    The Nature CNN goes through ``net.apply``.
    """
    if net.torso != "mlp":
        return net.apply({"params": params}, obs)
    act = jax.nn.relu if net.activation == "relu" else jnp.tanh
    x = obs.reshape((obs.shape[0], -1)).astype(jnp.float32)
    n = len(net.features)
    if fast and not net.shared and use_joint(x.shape[0], net.features):
        return joint_torsos(params, x, n, act)
    pi, v = params["pi_head"], params["v_head"]
    h = mlp_layers(params["actor_torso"], x, n, act)
    hv = h if net.shared else mlp_layers(params["critic_torso"], x, n, act)
    return dense(h, pi["kernel"], pi["bias"]), dense(hv, v["kernel"], v["bias"])[:, 0]
