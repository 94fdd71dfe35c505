"""Host-side acting (markovrl.deep.fast.host) computes the same pi(.|s), V(s) and log pi(a|s) as the device."""

from __future__ import annotations

import itertools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from markovrl.deep.fast.host import HostActorCritic, dense_layers, mlp_forward
from markovrl.deep.losses import categorical_log_prob, gaussian_log_prob
from markovrl.deep.networks import ActorCritic


def _net(discrete: bool, shared: bool, activation: str, action_dim: int = 3) -> tuple[Any, Any]:
    net = ActorCritic(
        action_dim=action_dim,
        discrete=discrete,
        features=(16, 8),
        activation=activation,
        shared=shared,
        log_std_init=-0.3,
    )
    params = net.init(jax.random.PRNGKey(1), jnp.zeros((1, 5)))["params"]
    # non-trivial heads (the orthogonal 0.01 init makes logits nearly uniform)
    params = jax.tree.map(lambda x: x * 7.0 if x.ndim == 2 else x + 0.1, params)
    return net, params


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_forward_matches_flax(discrete: bool, shared: bool, activation: str) -> None:
    net, params = _net(discrete, shared, activation)
    obs = np.random.default_rng(0).normal(size=(11, 5)).astype(np.float32)
    out, value = net.apply({"params": params}, obs)
    host = HostActorCritic(net, params)
    h_out, h_value = host.forward(obs)
    np.testing.assert_allclose(h_out, np.asarray(out), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(h_value, np.asarray(value), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(host.value(obs), np.asarray(value), rtol=1e-5, atol=1e-5)


def test_categorical_samples_follow_pi_and_log_probs_match() -> None:
    net, params = _net(True, False, "tanh")
    obs = np.random.default_rng(1).normal(size=(1, 5)).astype(np.float32)
    host = HostActorCritic(net, params)
    logits = np.asarray(net.apply({"params": params}, obs)[0])[0]
    pi = np.exp(logits - logits.max())
    pi /= pi.sum()
    rng = np.random.default_rng(2)
    n = 40_000
    packed = host.step(np.repeat(obs, n, axis=0), rng)
    a = packed[:, 0].astype(np.int64)
    counts = np.bincount(a, minlength=3)
    # chi-square goodness of fit, 2 degrees of freedom: 13.8 is the 0.999 quantile
    chi2 = float((((counts - n * pi) ** 2) / (n * pi)).sum())
    assert chi2 < 13.8, (counts / n, pi)
    want = np.asarray(categorical_log_prob(jnp.asarray(logits)[None].repeat(8, 0), a[:8]))
    np.testing.assert_allclose(packed[:8, 1], want, rtol=1e-5, atol=1e-6)
    assert host.mode(obs)[0] == int(np.argmax(logits))


def test_gaussian_samples_have_the_policy_moments_and_log_probs() -> None:
    net, params = _net(False, True, "tanh", action_dim=2)
    obs = np.random.default_rng(3).normal(size=(1, 5)).astype(np.float32)
    host = HostActorCritic(net, params)
    mean = np.asarray(net.apply({"params": params}, obs)[0])[0]
    std = np.exp(np.asarray(params["log_std"]))
    packed = host.step(np.repeat(obs, 20_000, axis=0), np.random.default_rng(4))
    acts = packed[:, :2]
    np.testing.assert_allclose(acts.mean(axis=0), mean, atol=4 * std.max() / np.sqrt(20_000))
    np.testing.assert_allclose(acts.std(axis=0), std, rtol=0.03)
    want = np.asarray(gaussian_log_prob(jnp.asarray(mean)[None], params["log_std"], acts[:8]))
    np.testing.assert_allclose(packed[:8, 2], want, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(host.mode(obs)[0], mean, rtol=1e-5, atol=1e-6)


def test_integer_observations_are_one_hot_rows() -> None:
    rng = np.random.default_rng(5)
    layers = [(rng.normal(size=(6, 4)).astype(np.float32), rng.normal(size=4).astype(np.float32))]
    idx = np.array([0, 3, 5])
    np.testing.assert_allclose(
        mlp_forward(layers, idx), mlp_forward(layers, np.eye(6, dtype=np.float32)[idx]), atol=1e-6
    )


def test_dense_layers_reads_a_flax_tree_in_order() -> None:
    tree = {f"dense_{i}": {"kernel": np.full((2, 2), i), "bias": np.zeros(2)} for i in range(3)}
    assert [int(k[0, 0]) for k, _ in dense_layers(tree, 3)] == [0, 1, 2]


def test_agent_host_copy_after_updates_equals_the_device_parameters() -> None:
    # after each update the host network is rebuilt from the flat theta the update returns;
    # it must act with exactly the weights the device holds
    from markovrl.deep.a2c import A2C, A2CConfig
    from markovrl.envs.make import make_env

    agent = A2C(make_env("CartPole-v1"), A2CConfig(seed=3, n_envs=4))
    agent.learn(200)
    assert agent.updates > 0
    obs = np.random.default_rng(6).normal(size=(9, 4)).astype(np.float32)
    out, value = agent._host_net().forward(obs)
    ref_out, ref_value = HostActorCritic(agent.net, jax.device_get(agent.params)).forward(obs)
    np.testing.assert_array_equal(out, ref_out)
    np.testing.assert_array_equal(value, ref_value)
    dev_out, dev_value = agent.net.apply({"params": agent.params}, obs)
    np.testing.assert_allclose(out, np.asarray(dev_out), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(value, np.asarray(dev_value), rtol=1e-5, atol=1e-5)


def _mlp(rng: np.random.Generator, widths: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [
        (
            rng.normal(size=(a, b)).astype(np.float32) / np.sqrt(a),
            rng.normal(size=b).astype(np.float32) * 0.3,
        )
        for a, b in itertools.pairwise(widths)
    ]


@pytest.mark.parametrize("widths", [[4, 2], [4, 32, 3], [5, 64, 64, 2], [3, 16, 8, 16, 5]])
@pytest.mark.parametrize("activation", ["relu", "tanh"])
@pytest.mark.parametrize("rows", [1, 3, 4, 5, 40])
def test_greedy_action_is_the_argmax_of_the_mlp(widths, activation, rows) -> None:
    """argmax_a Q(s, a): the compiled path (up to COMPILED_ROWS rows) and numpy's agree."""
    from markovrl.deep.fast.host import mlp_argmax, pack_layers

    rng = np.random.default_rng(len(widths) * 100 + rows)
    layers = _mlp(rng, widths)
    x = rng.normal(size=(rows, widths[0])).astype(np.float32)
    h = mlp_forward(layers[:-1], x, activation) if len(layers) > 1 else x
    want = (h @ layers[-1][0] + layers[-1][1]).argmax(axis=1)
    got = mlp_argmax(layers, x, pack_layers(layers), activation)
    assert got.tolist() == want.tolist()
    assert mlp_argmax(layers, x, None, activation).tolist() == want.tolist()


def test_greedy_action_takes_float64_and_image_shaped_rows() -> None:
    from markovrl.deep.fast.host import mlp_argmax, pack_layers

    rng = np.random.default_rng(3)
    layers = _mlp(rng, [6, 16, 4])
    x = rng.normal(size=(2, 2, 3))  # float64, (batch, 2, 3)
    want = mlp_argmax(layers, x.reshape(2, 6).astype(np.float32))
    assert mlp_argmax(layers, x, pack_layers(layers)).tolist() == want.tolist()


def test_greedy_ties_go_to_the_first_action_as_in_numpy() -> None:
    from markovrl.deep.fast.host import mlp_argmax, pack_layers

    layers = [
        (np.ones((3, 8), np.float32), np.zeros(8, np.float32)),
        (np.zeros((8, 4), np.float32), np.full(4, 0.5, np.float32)),
    ]
    x = np.ones((2, 3), np.float32)
    assert mlp_argmax(layers, x, pack_layers(layers)).tolist() == [0, 0]


def test_greedy_action_of_one_hot_indices_without_hidden_layers() -> None:
    from markovrl.deep.fast.host import mlp_argmax, pack_layers

    rng = np.random.default_rng(4)
    layers = _mlp(rng, [6, 3])
    idx = np.array([0, 5, 2])
    want = (layers[0][0][idx] + layers[0][1]).argmax(axis=1)
    assert mlp_argmax(layers, idx, pack_layers(layers)).tolist() == want.tolist()


def test_pack_layers_keeps_each_kernel_row_major_then_its_bias() -> None:
    from markovrl.deep.fast.host import pack_layers

    layers = [(np.arange(6, dtype=np.float32).reshape(2, 3), np.array([7, 8, 9], np.float32))]
    flat, dims = pack_layers(layers)
    assert flat.tolist() == [0, 1, 2, 3, 4, 5, 7, 8, 9]
    assert dims.tolist() == [2, 3]


@pytest.mark.parametrize(("discrete", "shared"), [(True, False), (False, False), (True, True)])
def test_the_mode_runs_no_critic_layers_and_equals_the_forward_pass_bit_for_bit(
    discrete: bool, shared: bool
) -> None:
    # the greedy action reads the actor's outputs only: leaving the critic's own layers out
    # must not change one bit of them (the joint first layer is the same product)
    net, params = _net(discrete, shared, "tanh", action_dim=2)
    obs = np.random.default_rng(5).normal(size=(7, 5)).astype(np.float32)
    host = HostActorCritic(net, params)
    out, _ = host.forward(obs)
    want = np.argmax(out, axis=1) if discrete else out
    assert np.array_equal(host.mode(obs), want)


@pytest.mark.parametrize(("shared", "activation"), [(False, "tanh"), (True, "relu")])
def test_the_compiled_mode_of_a_few_rows_is_the_logits_argmax(
    shared: bool, activation: str
) -> None:
    # greedy evaluation asks for one row at a time: the compiled argmax must pick the
    # action the logits of the numpy forward pass pick, row by row and in a batch of 4
    net, params = _net(True, shared, activation, action_dim=3)
    obs = np.random.default_rng(6).normal(size=(200, 5)).astype(np.float32)
    host = HostActorCritic(net, params)
    want = np.argmax(host.forward(obs)[0], axis=1)
    assert len(set(want.tolist())) == 3  # every action is somebody's mode
    one_by_one = [int(host.mode(obs[i : i + 1])[0]) for i in range(len(obs))]
    assert one_by_one == want.tolist()
    fours = np.concatenate([host.mode(obs[i : i + 4]) for i in range(0, len(obs), 4)])
    assert fours.tolist() == want.tolist()
