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
