"""markovrl.deep.fast against the plain path on fixed inputs: the same numbers, faster.

Each trick is compared with what the agent computes with ``fast=False``: the host's
greedy action with ``argmax_a`` of the network's own ``apply``, a phase's targets had at
once with ``Q(s', . ; theta^-)`` minibatch by minibatch, and a whole training phase with
the plain one (flax's ``apply`` in place of :func:`markovrl.deep.networks.q_forward`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

pytest.importorskip("jax")

import jax
import jax.numpy as jnp

from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.deep.fast.dqn import host_greedy, targets_at_once
from markovrl.deep.networks import QNetwork
from markovrl.deep.replay import ReplaySample
from markovrl.envs.make import make_env


def _net(dueling: bool) -> tuple[QNetwork, Any]:
    net = QNetwork(n_actions=3, features=(16, 8), dueling=dueling)
    params = net.init(jax.random.PRNGKey(4), jnp.zeros((1, 5)))
    # spread the weights so that the three actions all win somewhere
    params = jax.tree.map(lambda p: p * 3.0, params)
    return net, params


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("rows", [1, 3, 40])  # the compiled kernel's rows and numpy's
def test_host_greedy_is_the_argmax_of_flax_apply(dueling: bool, rows: int) -> None:
    net, params = _net(dueling)
    obs = np.random.default_rng(rows).normal(size=(rows, 5)).astype(np.float32)
    want = np.asarray(net.apply(params, obs)).argmax(axis=1)
    greedy = host_greedy(net, params)
    assert greedy is not None
    np.testing.assert_array_equal(greedy(obs), want)
    if rows == 40:
        assert set(want.tolist()) == {0, 1, 2}  # the check can tell the actions apart


def test_host_greedy_leaves_other_networks_to_the_device() -> None:
    net = QNetwork(n_actions=3, torso="minatar_cnn")
    assert host_greedy(net, {}) is None


@pytest.mark.parametrize("g", [2, 24, 64])  # one slice, several, slices of several batches
def test_targets_at_once_equal_the_minibatch_by_minibatch_values(g: int) -> None:
    net, params = _net(False)
    next_obs = np.random.default_rng(g).normal(size=(g, 48, 5)).astype(np.float32)
    got = np.asarray(jax.jit(lambda p, x: targets_at_once(net.apply, p, x))(params, next_obs))
    want = np.stack([np.asarray(net.apply(params, x)) for x in next_obs])
    assert got.shape == (g, 48, 3)
    # a product over more rows is blocked differently by XLA: float32 sums reassociate
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-5)


def _phase(fast: bool, double_q: bool, unit: str) -> Any:
    cfg = DQNConfig(
        seed=2, learning_starts=10, buffer_size=1000, batch_size=16, gradient_steps=12,
        double_q=double_q, target_update_unit=unit, target_update_interval=5, fast=fast,
    )  # fmt: skip
    agent = DQN(make_env("CartPole-v1"), cfg)
    rng = np.random.default_rng(0)
    f32 = np.float32
    batch = ReplaySample(
        obs=rng.normal(size=(12, 16, 4)).astype(f32),
        actions=rng.integers(0, 2, size=(12, 16)),
        rewards=rng.normal(size=(12, 16)).astype(f32),
        discounts=(0.99 * (rng.random((12, 16)) > 0.2)).astype(f32),  # some terminated
        next_obs=rng.normal(size=(12, 16, 4)).astype(f32),
        weights=np.ones((12, 16), f32),
        indices=np.zeros((12, 16), np.int64),
    )
    agent.target_params = jax.tree.map(lambda x: x * 0.9, agent.params)  # theta- != theta
    return agent._fns["train_phase"](agent._device_state(), batch)


@pytest.mark.parametrize("double_q", [False, True])
@pytest.mark.parametrize("unit", ["updates", "env_steps"])
def test_a_fast_training_phase_makes_the_plain_phases_updates(double_q: bool, unit: str) -> None:
    (p1, t1, _, n1), (l1, d1) = _phase(True, double_q, unit)
    (p2, t2, _, n2), (l2, d2) = _phase(False, double_q, unit)
    assert int(n1) == int(n2) == 12
    np.testing.assert_allclose(np.asarray(l1), np.asarray(l2), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(d1), np.asarray(d2), rtol=1e-5, atol=1e-5)
    for a, b in zip(jax.tree.leaves((p1, t1)), jax.tree.leaves((p2, t2)), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_a_plain_run_acts_and_learns_like_the_fast_one() -> None:
    """The same seed with fast off: the same actions while theta agrees (learning starts late)."""
    runs = []
    for fast in (True, False):
        agent = DQN(make_env("CartPole-v1"), DQNConfig(seed=5, learning_starts=300, fast=fast))
        agent.learn(400)
        runs.append(agent)
    np.testing.assert_array_equal(runs[0].buffer.actions[:400], runs[1].buffer.actions[:400])
    assert runs[0].n_updates == runs[1].n_updates == 25


# --------------------------------------------------------------------------- actor-critic
@pytest.mark.parametrize("activation", ["tanh", "relu"])
@pytest.mark.parametrize("discrete", [True, False])
def test_joint_torsos_equal_the_two_torsos_and_flax(activation: str, discrete: bool) -> None:
    from markovrl.deep.fast.actor_critic import joint_torsos, use_joint
    from markovrl.deep.networks import ActorCritic, forward

    net = ActorCritic(action_dim=3, discrete=discrete, features=(16, 8), activation=activation)
    x = np.random.default_rng(7).normal(size=(40, 5)).astype(np.float32)
    params = net.init(jax.random.PRNGKey(1), jnp.asarray(x))["params"]
    assert use_joint(40, net.features) and not use_joint(4096, net.features)
    act = jax.nn.relu if activation == "relu" else jnp.tanh
    joint = joint_torsos(params, jnp.asarray(x), 2, act)
    plain = forward(net, params, jnp.asarray(x), fast=False)
    flax = net.apply({"params": params}, jnp.asarray(x))
    for got, want in ((joint, plain), (plain, flax)):
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-6, atol=1e-6)
    assert np.asarray(joint[0]).shape == (40, 3) and np.asarray(joint[1]).shape == (40,)


def _a2c(fast: bool) -> Any:
    from markovrl.deep.a2c import A2C, A2CConfig

    cfg = A2CConfig(seed=3, n_envs=4, n_steps=5, net_arch=(16, 16), ent_coef=0.01, fast=fast)
    return A2C(make_env("CartPole-v1"), cfg)


def test_a_fast_a2c_update_is_the_plain_update_and_acts_alike() -> None:
    fast, plain = _a2c(True), _a2c(False)
    rng = np.random.default_rng(0)
    n = 20
    batch = {
        "obs": rng.normal(size=(n, 4)).astype(np.float32),
        "actions": rng.integers(0, 2, size=n).astype(np.float32),
        "log_probs": (rng.normal(size=n) * 0.3 - 0.7).astype(np.float32),
        "values": rng.normal(size=n).astype(np.float32),
        "advantages": rng.normal(size=n).astype(np.float32),
        "returns": rng.normal(size=n).astype(np.float32),
    }
    lr = np.float32(7e-4)
    outs = [a._train_step(a._theta, a.opt_state, a._key, batch, lr, {}) for a in (fast, plain)]
    np.testing.assert_array_equal(np.asarray(fast._theta), np.asarray(plain._theta))  # same init
    np.testing.assert_allclose(np.asarray(outs[0][0]), np.asarray(outs[1][0]), rtol=1e-5, atol=1e-7)
    assert not np.array_equal(np.asarray(outs[0][0]), np.asarray(fast._theta))  # it did step
    for k in ("policy_loss", "value_loss", "entropy", "loss"):
        np.testing.assert_allclose(outs[0][3][k], outs[1][3][k], rtol=1e-5, err_msg=k)
    # the greedy action: numpy on the host (fast) and the jitted mode (plain)
    assert fast._acts_on_host() and not plain._acts_on_host()
    obs = rng.normal(size=(64, 4)).astype(np.float32) * 3
    acts = [[a.act(o) for o in obs] for a in (fast, plain)]
    assert acts[0] == acts[1] and set(acts[0]) == {0, 1}
