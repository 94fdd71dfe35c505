"""The actor-critic network evaluated without flax, and its parameter shapes (markovrl.deep.actor_critic)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from markovrl.deep.networks import ActorCritic, forward, mlp_param_shapes


def _net(discrete: bool, shared: bool, activation: str, features: tuple[int, ...]) -> ActorCritic:
    return ActorCritic(
        action_dim=3 if discrete else 2,
        discrete=discrete,
        features=features,
        activation=activation,
        shared=shared,
    )


def _shapes(tree: Any) -> Any:
    return jax.tree.map(lambda x: (tuple(x.shape), np.dtype(x.dtype)), tree)


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("features", [(16,), (16, 8), (4, 5, 6)])
@pytest.mark.parametrize("obs_shape", [(5,), (3, 2)])
def test_param_shapes_are_the_ones_flax_builds(
    discrete: bool, shared: bool, features: tuple[int, ...], obs_shape: tuple[int, ...]
) -> None:
    net = _net(discrete, shared, "tanh", features)
    dummy = jnp.zeros((1, *obs_shape))
    built = jax.eval_shape(lambda k, x: net.init(k, x)["params"], jax.random.PRNGKey(0), dummy)
    assert _shapes(mlp_param_shapes(net, obs_shape)) == _shapes(built)


def _params(net: ActorCritic, n_in: int) -> Any:
    params = net.init(jax.random.PRNGKey(3), jnp.zeros((1, n_in)))["params"]
    # non-trivial heads and biases (the orthogonal 0.01 init makes logits nearly uniform)
    return jax.tree.map(lambda x: x * 5.0 if x.ndim == 2 else x + 0.2, params)


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("activation", ["tanh", "relu"])
@pytest.mark.parametrize("features", [(16,), (7, 9, 5)])
@pytest.mark.parametrize("rows", [13, 600])  # one block-diagonal MLP; each torso alone
def test_forward_gives_the_actor_and_critic_of_net_apply(
    discrete: bool, shared: bool, activation: str, features: tuple[int, ...], rows: int
) -> None:
    net = _net(discrete, shared, activation, features)
    params = _params(net, 5)
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(rows, 5)), jnp.float32)
    out, value = forward(net, params, obs)
    ref_out, ref_value = net.apply({"params": params}, obs)
    assert out.shape == ref_out.shape and value.shape == ref_value.shape
    np.testing.assert_allclose(out, ref_out, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(value, ref_value, rtol=1e-5, atol=1e-5)

    # the same gradients: a loss mixing both heads, through either pass
    def loss(p: Any, f: Any) -> Any:
        o, v = f(p)
        return (jnp.tanh(o) ** 2).sum() + (v**2).mean()

    g = jax.grad(loss)(params, lambda p: forward(net, p, obs))
    g_ref = jax.grad(loss)(params, lambda p: net.apply({"params": p}, obs))
    for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(g_ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("rows", [6, 600])
def test_separate_torsos_keep_the_critic_off_the_actor(rows: int) -> None:
    """With separate torsos V(s; w) has no path to the actor's parameters, nor pi to w.

    Also in the block-diagonal form a small batch takes: its off-diagonal blocks are
    zeros, not parameters, so no gradient crosses between the two networks.
    """
    net = _net(True, False, "tanh", (16, 8))
    params = _params(net, 5)
    obs = jnp.asarray(np.random.default_rng(1).normal(size=(rows, 5)), jnp.float32)
    g_v = jax.grad(lambda p: forward(net, p, obs)[1].sum())(params)
    g_pi = jax.grad(lambda p: forward(net, p, obs)[0].sum())(params)
    for name in ("actor_torso", "pi_head"):
        assert all(not np.any(np.asarray(x)) for x in jax.tree.leaves(g_v[name]))
        assert any(np.any(np.asarray(x)) for x in jax.tree.leaves(g_pi[name]))
    for name in ("critic_torso", "v_head"):
        assert all(not np.any(np.asarray(x)) for x in jax.tree.leaves(g_pi[name]))
        assert any(np.any(np.asarray(x)) for x in jax.tree.leaves(g_v[name]))
