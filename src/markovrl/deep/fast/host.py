"""Acting on the host: the networks' forward pass in numpy, for one step of a rollout.

Section 5's agents act one step at a time, a few observations at once, and learn in
batches. Learning runs in XLA (:mod:`markovrl.deep.dqn`, :mod:`markovrl.deep.ppo`);
acting through a jitted call costs a dispatch and a device round trip per step, tens of
microseconds, while a small MLP's forward pass on a handful of observations costs a few
in numpy. This module holds that forward pass once: :func:`dense_layers` reads a flax
``Dense`` stack out of a parameter tree, :func:`mlp_forward` runs it, :func:`mlp_argmax`
gives DQN's greedy action ``argmax_a Q(s, a)`` (for a few rows through one compiled call,
:mod:`markovrl.deep.fast.host_kernels`, as numpy's per-call cost exceeds the arithmetic), and
:class:`HostActorCritic` gives an actor-critic's ``pi(. | s)`` and ``V(s)``, samples
actions with a numpy generator and returns their log-probabilities. Networks that are
not MLPs (the Nature CNN) stay on the device.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "COMPILED_ROWS",
    "HostActorCritic",
    "argmax_rows",
    "dense_layers",
    "mlp_argmax",
    "mlp_forward",
    "pack_layers",
]

#: batches of at most this many rows take their greedy action from the compiled kernel
#: (:mod:`markovrl.deep.fast.host_kernels`); on more rows numpy's matrix products win.
COMPILED_ROWS = 4
_argmax_kernel: Any = None

Layers = list[tuple[np.ndarray, np.ndarray]]
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def dense_layers(tree: Any, n: int, prefix: str = "dense_") -> Layers:
    """``[(kernel, bias), ...]`` of the flax Dense layers ``prefix0 .. prefix{n-1}`` in ``tree``."""
    return [
        (np.asarray(tree[f"{prefix}{i}"]["kernel"]), np.asarray(tree[f"{prefix}{i}"]["bias"]))
        for i in range(n)
    ]


def _relu(h: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.maximum(h, np.float32(0.0), out=out)


def mlp_forward(
    layers: Layers, x: np.ndarray, activation: str = "relu", last_activation: bool = True
) -> np.ndarray:
    """``x`` through ``layers``, the activation after each (float32, batch first).

    With ``last_activation=False`` the last layer's outputs are left affine (a head).
    An integer ``x`` of shape ``(batch,)`` is a batch of one-hot indices: the first
    layer's rows are gathered instead of multiplying by a one-hot matrix.
    """
    (w0, b0), rest = layers[0], layers[1:]
    if x.ndim == 1 and np.issubdtype(x.dtype, np.integer):
        h = w0[x.astype(np.int64)] + b0
    else:
        if x.ndim != 2:
            x = x.reshape(x.shape[0], -1)
        if x.dtype != np.float32:
            x = x.astype(np.float32)
        h = x @ w0
        h += b0
    act = np.tanh if activation == "tanh" else _relu
    if rest or last_activation:
        act(h, out=h)
    for k, (w, b) in enumerate(rest, start=1):  # in place: one array per layer
        h = h @ w
        h += b
        if k < len(rest) or last_activation:
            act(h, out=h)
    return h


def pack_layers(layers: Layers) -> tuple[np.ndarray, np.ndarray]:
    """``layers`` as one float32 vector (each kernel row-major, then its bias) and the widths."""
    flat = np.concatenate([part for w, b in layers for part in (np.ravel(w), np.ravel(b))]).astype(
        np.float32, copy=False
    )
    dims = np.array([layers[0][0].shape[0], *(w.shape[1] for w, _ in layers)], dtype=np.int64)
    return flat, dims


def mlp_argmax(
    layers: Layers,
    x: np.ndarray,
    packed: tuple[np.ndarray, np.ndarray] | None = None,
    activation: str = "relu",
) -> np.ndarray:
    """``argmax`` of the last layer's outputs (DQN's greedy action, one per row of ``x``).

    The activation follows every layer but the last. ``packed`` is :func:`pack_layers`'s
    result for ``layers``, made once per set of weights; with it, a batch of at most
    :data:`COMPILED_ROWS` float rows goes through the compiled kernel, anything else
    (integer one-hot indices, larger batches) through :func:`mlp_forward`.
    """
    if packed is not None and x.shape[0] <= COMPILED_ROWS and x.dtype.kind == "f":
        return argmax_rows(packed, x, activation)
    return mlp_forward(layers, x, activation, last_activation=False).argmax(axis=-1)  # type: ignore[no-any-return]


def argmax_rows(
    packed: tuple[np.ndarray, np.ndarray], x: np.ndarray, activation: str = "relu"
) -> np.ndarray:
    """:func:`mlp_argmax` through the compiled kernel for any number of float rows.

    Each row is summed on its own, so a row's action is the one it gets alone, whatever
    rows stand beside it (numpy's matrix products give no such promise): what playing
    many episodes in lockstep needs (:mod:`markovrl.deep.fast.evaluation`).
    """
    global _argmax_kernel
    if _argmax_kernel is None:  # numba's, loaded at the first greedy action
        from markovrl.deep.fast.host_kernels import mlp_argmax as kernel

        _argmax_kernel = kernel
    x2 = x if x.ndim == 2 else x.reshape(x.shape[0], -1)
    if x2.dtype != np.float32:
        x2 = x2.astype(np.float32)
    return _argmax_kernel(x2, packed[0], packed[1], activation == "relu")  # type: ignore[no-any-return]


def _affine(layer: tuple[np.ndarray, np.ndarray], h: np.ndarray) -> np.ndarray:
    return h @ layer[0] + layer[1]


class HostActorCritic:
    """An MLP :class:`~markovrl.deep.actor_critic.ActorCritic` evaluated in numpy.

    Built from the network and its parameters (``{"actor_torso": ..., "pi_head": ...}``,
    device or numpy arrays); rebuild it after each update. :meth:`step` samples
    ``a ~ pi(. | s)`` with a numpy generator, so acting never touches the device. With
    separate torsos, the actor's and the critic's first layers run as one matrix product
    (their kernels side by side): the same numbers, one call fewer per step.
    """

    def __init__(self, net: Any, params: Any) -> None:
        import jax

        p = jax.device_get(params)
        n = len(net.features)
        self.discrete = bool(net.discrete)
        self.activation = str(net.activation)
        self.actor = dense_layers(p["actor_torso"], n)
        self.critic = None if net.shared else dense_layers(p["critic_torso"], n)
        self.pi_head = (np.asarray(p["pi_head"]["kernel"]), np.asarray(p["pi_head"]["bias"]))
        self.v_head = (np.asarray(p["v_head"]["kernel"]), np.asarray(p["v_head"]["bias"]))
        self.log_std = None if self.discrete else np.asarray(p["log_std"], np.float32)
        self._joint: Layers | None = None  # [(actor | critic) first layer]
        # the actor's layers and pi head, and their packed copy: made at the first mode()
        self._mode_layers: tuple[Layers, tuple[np.ndarray, np.ndarray]] | None = None
        self._split = 0
        if self.critic is not None:
            (wa, ba), (wc, bc) = self.actor[0], self.critic[0]
            self._joint = [(np.concatenate([wa, wc], axis=1), np.concatenate([ba, bc]))]
            self._split = wa.shape[1]

    @staticmethod
    def supports(net: Any) -> bool:
        """Whether ``net`` is an MLP actor-critic this class can evaluate."""
        return getattr(net, "torso", None) == "mlp" and hasattr(net, "shared")

    def _torsos(self, obs: np.ndarray, critic: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """The actor's and the critic's last hidden layers (the same array when shared;
        the critic's ``None`` when ``critic`` is false and it is a torso of its own)."""
        if self._joint is None or self.critic is None:
            h = mlp_forward(self.actor, obs, self.activation)
            return h, h
        both = mlp_forward(self._joint, obs, self.activation)
        h, hv = both[:, : self._split], both[:, self._split :]
        if len(self.actor) == 1:
            return h, hv
        # the remaining layers, each torso on its own
        h = mlp_forward(self.actor[1:], h, self.activation)
        return h, (mlp_forward(self.critic[1:], hv, self.activation) if critic else None)

    def forward(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(logits or Gaussian mean, V(s))`` for a batch of observations."""
        h, hv = self._torsos(obs)
        assert hv is not None
        return _affine(self.pi_head, h), _affine(self.v_head, hv)[:, 0]

    def step(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Sample actions: ``[action..., log pi(a | s), V(s)]`` per row, float32.

        Discrete actions are drawn by inverting the softmax's CDF with one uniform per
        row; Gaussian ones as ``mean + std * z``.
        """
        out, value = self.forward(obs)
        n = out.shape[0]
        if self.discrete:
            z = out - out.max(axis=1, keepdims=True)
            cdf = np.cumsum(np.exp(z), axis=1)  # unnormalised: its last column is the sum
            total = cdf[:, -1]
            u = rng.random(n) * total
            a = np.minimum((u[:, None] >= cdf).sum(axis=1), out.shape[1] - 1)
            packed = np.empty((n, 3), np.float32)
            packed[:, 0] = a
            packed[:, 1] = z[np.arange(n), a] - np.log(total)
        else:
            assert self.log_std is not None
            d = out.shape[1]
            eps = rng.standard_normal(out.shape).astype(np.float32)
            packed = np.empty((n, d + 2), np.float32)
            packed[:, :d] = out + np.exp(self.log_std) * eps
            packed[:, d] = (-0.5 * eps * eps - self.log_std - _HALF_LOG_2PI).sum(axis=1)
        packed[:, -1] = value
        return packed

    def value(self, obs: np.ndarray) -> np.ndarray:
        """``V(s)`` for a batch."""
        hv = mlp_forward(self.actor if self.critic is None else self.critic, obs, self.activation)
        return _affine(self.v_head, hv)[:, 0]

    def mode(self, obs: np.ndarray) -> np.ndarray:
        """The greedy action: argmax of the logits, or the Gaussian's mean (the critic's
        own layers are not run). A few rows of discrete logits go through DQN's compiled
        argmax (:func:`mlp_argmax`): one call where numpy takes eight, each row summed in
        the order a row-by-row product takes, whatever the batch."""
        if not self.discrete:
            return _affine(self.pi_head, self._torsos(obs, critic=False)[0])
        layers, packed = self._mode_packed()
        return mlp_argmax(layers, obs, packed, self.activation)

    def mode_rows(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`mode` of a discrete policy, each row's action the one it gets alone
        (:func:`argmax_rows`), for any number of rows."""
        return argmax_rows(self._mode_packed()[1], obs, self.activation)

    def _mode_packed(self) -> tuple[Layers, tuple[np.ndarray, np.ndarray]]:
        if self._mode_layers is None:
            layers = [*self.actor, self.pi_head]
            self._mode_layers = (layers, pack_layers(layers))
        return self._mode_layers
