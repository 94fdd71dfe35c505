"""Q(s, . ; theta) evaluated without flax, and the affine layer's gradient (markovrl.deep.networks)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from markovrl.deep.networks import FEW_COLUMNS, QNetwork, dense, kernel_grad, q_forward


def _rand(key: int, *shape: int) -> Any:
    return jax.random.normal(jax.random.PRNGKey(key), shape, jnp.float32)


@pytest.mark.parametrize(
    ("inputs", "outputs"),
    [(4, 256), (256, 2), (256, 1), (64, 64), (3, 5), (FEW_COLUMNS + 1, FEW_COLUMNS + 1)],
)
def test_kernel_grad_is_x_transpose_g_in_every_form(inputs: int, outputs: int) -> None:
    x, g = _rand(0, 37, inputs), _rand(1, 37, outputs)
    want = np.asarray(x).T.astype(np.float64) @ np.asarray(g).astype(np.float64)
    np.testing.assert_allclose(np.asarray(kernel_grad(x, g)), want, rtol=1e-5, atol=1e-5)


def test_dense_has_the_gradient_of_an_affine_map() -> None:
    x, w, b = _rand(0, 13, 6), _rand(1, 6, 3), _rand(2, 3)

    def loss(layer: Any, *args: Any) -> Any:
        return jnp.sum(jnp.sin(layer(*args)))

    ours = jax.grad(lambda *a: loss(dense, *a), argnums=(0, 1, 2))(x, w, b)
    ref = jax.grad(lambda *a: loss(lambda x, w, b: x @ w + b, *a), argnums=(0, 1, 2))(x, w, b)
    for a, r in zip(ours, ref, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(r), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("features", [(256, 256), (16,), (32, 7, 12)])
@pytest.mark.parametrize("obs_shape", [(4,), (3, 5)])
def test_q_forward_is_net_apply_values_and_gradients(
    dueling: bool, features: tuple[int, ...], obs_shape: tuple[int, ...]
) -> None:
    net = QNetwork(n_actions=3, features=features, dueling=dueling)
    obs = _rand(3, 64, *obs_shape)
    params = net.init(jax.random.PRNGKey(4), obs[:1])
    np.testing.assert_allclose(
        np.asarray(q_forward(net, params, obs)),
        np.asarray(net.apply(params, obs)),
        rtol=1e-5,
        atol=1e-5,
    )
    w = _rand(5, 64, 3)

    def loss(fn: Any, p: Any) -> Any:
        return jnp.sum(w * jnp.tanh(fn(p, obs)))

    ours = jax.grad(lambda p: loss(lambda q, o: q_forward(net, q, o), p))(params)
    ref = jax.grad(lambda p: loss(net.apply, p))(params)
    assert jax.tree.structure(ours) == jax.tree.structure(ref)
    for a, r in zip(jax.tree.leaves(ours), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(r), rtol=1e-4, atol=1e-5)


def test_nature_cnn_goes_through_flax() -> None:
    net = QNetwork(n_actions=4, torso="nature_cnn")
    obs = jnp.zeros((2, 84, 84, 4), jnp.uint8)
    params = net.init(jax.random.PRNGKey(0), obs)
    np.testing.assert_array_equal(
        np.asarray(q_forward(net, params, obs)), np.asarray(net.apply(params, obs))
    )


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("channels", [4, 7])
def test_q_forward_is_net_apply_for_the_minatar_cnn(dueling: bool, channels: int) -> None:
    # the convolution as one product of 3x3 patches (im2col): nn.Conv's values and gradients
    net = QNetwork(n_actions=6, torso="minatar_cnn", dueling=dueling)
    obs = (jax.random.uniform(jax.random.PRNGKey(3), (32, 10, 10, channels)) < 0.2).astype(
        jnp.uint8
    )
    params = net.init(jax.random.PRNGKey(4), obs[:1])
    # non-trivial values: random weights and biases, so the ReLUs cut and actions differ
    leaves, tree = jax.tree.flatten(params)
    params = jax.tree.unflatten(tree, [0.5 * _rand(10 + i, *x.shape) for i, x in enumerate(leaves)])
    q = np.asarray(q_forward(net, params, obs))
    np.testing.assert_allclose(q, np.asarray(net.apply(params, obs)), rtol=1e-5, atol=1e-5)
    assert np.unique(q.argmax(axis=1)).size > 1
    w = _rand(5, 32, 6)

    def loss(fn: Any, p: Any) -> Any:
        return jnp.sum(w * jnp.tanh(fn(p, obs) / 10.0))

    ours = jax.grad(lambda p: loss(lambda q, o: q_forward(net, q, o), p))(params)
    ref = jax.grad(lambda p: loss(net.apply, p))(params)
    assert jax.tree.structure(ours) == jax.tree.structure(ref)
    for a, r in zip(jax.tree.leaves(ours), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(r), rtol=1e-4, atol=1e-4)
