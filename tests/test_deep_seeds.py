"""Batched seeds (markovrl.deep.seeds): a seed inside a batch is the seed trained alone.

The batch changes only how the update is computed (``jax.vmap`` over a seed axis); every
random number a seed draws comes from its own streams. So after 1,000 updates each batched
seed holds the lone run's parameters up to float32 reassociation, and everything that
comes from the RNG streams (environment episodes, replay contents, the streams' states) is
exactly the lone run's.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

jax = pytest.importorskip("jax")

from markovrl.deep.dqn import DQN, DQNConfig  # noqa: E402
from markovrl.deep.seeds import UpdateBatch, learn_together, seed_agents, update_mode  # noqa: E402
from markovrl.envs.make import make_env  # noqa: E402
from markovrl.errors import ConfigError  # noqa: E402

# 1,000 updates: phases of 4 every 4 env steps from step 104 to 1,100; theta- every 50 updates
TINY = DQNConfig(
    net_arch=(32,),
    learning_starts=100,
    batch_size=16,
    buffer_size=2000,
    train_freq=4,
    gradient_steps=4,
    target_update_interval=50,
    learning_rate=1e-3,
    exploration_fraction=0.5,
    double_q=True,
    lr_schedule="linear",  # a per-phase step size, batched with the rest
)
STEPS = 1100
# float32 reassociation: the batched matmuls may sum in another order (~1e-7 relative per
# operation); after 1,000 Adam steps the parameters (|theta| up to ~2) differ by < 1e-6
RTOL, ATOL = 1e-4, 1e-5


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.fixture(scope="module")
def batched_and_alone():
    agents = seed_agents(DQN, "CartPole-v1", TINY, [0, 1, 2])
    learn_together(agents, STEPS, update="vmap")
    alone = []
    for s in (0, 1, 2):
        a = DQN(make_env("CartPole-v1"), dataclasses.replace(TINY, seed=s))
        a.learn(STEPS)
        alone.append(a)
    return agents, alone


def test_each_batched_seed_ends_with_its_lone_runs_parameters(batched_and_alone):
    batched, alone = batched_and_alone
    for b, a in zip(batched, alone, strict=True):
        assert b.n_updates == a.n_updates == 1000
        for tree in ("params", "target_params", "opt_state"):
            for x, y in zip(_leaves(getattr(b, tree)), _leaves(getattr(a, tree)), strict=True):
                np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=tree)
    # the seeds are not one another: seed 0's and seed 1's networks differ by O(1)
    pairs = zip(_leaves(alone[0].params), _leaves(alone[1].params), strict=True)
    d = max(np.abs(x - y).max() for x, y in pairs)
    assert d > 0.1


def test_each_batched_seed_draws_its_lone_runs_random_numbers(batched_and_alone):
    batched, alone = batched_and_alone
    for b, a in zip(batched, alone, strict=True):
        assert b.rng.bit_generator.state == a.rng.bit_generator.state  # exploration, minibatches
        assert b._act_rng.bit_generator.state == a._act_rng.bit_generator.state
        assert np.array_equal(np.asarray(b._key), np.asarray(a._key))  # the JAX key
        assert b.episodes == a.episodes and list(b.recent_returns) == list(a.recent_returns)
        for name, arr in a.buffer.state_arrays().items():  # the same transitions stored
            assert np.array_equal(b.buffer.state_arrays()[name], arr), name


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_each_batched_actor_critic_seed_ends_with_its_lone_runs_parameters(algo):
    from markovrl.deep.a2c import A2C, A2CConfig
    from markovrl.deep.ppo import PPO, PPOConfig

    cls, cfg = {
        "ppo": (PPO, PPOConfig(net_arch=(16,), n_envs=2, n_steps=32, batch_size=32, n_epochs=2)),
        "a2c": (A2C, A2CConfig(net_arch=(16,), n_envs=2, n_steps=8)),
    }[algo]
    batched = seed_agents(cls, "CartPole-v1", cfg, [0, 1, 2])
    # PPO: 32 updates of 4 minibatch steps; A2C: 128 updates
    learn_together(batched, 2048, update="vmap")
    for b in batched:
        a = cls(make_env("CartPole-v1"), b.config)
        a.learn(2048)
        assert b.updates == a.updates and b._episodes_done == a._episodes_done
        np.testing.assert_allclose(np.asarray(b._theta), np.asarray(a._theta), rtol=RTOL, atol=ATOL)
        assert np.array_equal(np.asarray(b._key), np.asarray(a._key))  # actions, minibatches
    thetas = [np.asarray(b._theta) for b in batched]
    assert np.abs(thetas[0] - thetas[1]).max() > 0.1  # and the seeds are not one another


def test_separate_updates_are_the_lone_runs_bit_for_bit(batched_and_alone):
    _, alone = batched_and_alone
    batched = seed_agents(DQN, "CartPole-v1", TINY, [0, 1, 2])
    assert update_mode("auto") == ("separate" if jax.default_backend() == "cpu" else "vmap")
    learn_together(batched, STEPS, update="separate")
    for b, a in zip(batched, alone, strict=True):
        for tree in ("params", "target_params", "opt_state"):
            for x, y in zip(_leaves(getattr(b, tree)), _leaves(getattr(a, tree)), strict=True):
                assert np.array_equal(x, y), tree


def test_a_batch_refuses_agents_with_different_updates():
    a = seed_agents(DQN, "CartPole-v1", TINY, [0])[0]
    b = DQN(make_env("CartPole-v1"), dataclasses.replace(TINY, learning_rate=5e-4))
    with pytest.raises(ConfigError, match="share one network"):
        UpdateBatch([a, b])
    with pytest.raises(ConfigError, match="at least one"):
        UpdateBatch([])
    with pytest.raises(ConfigError, match="seed updates must be one of auto, vmap, separate"):
        UpdateBatch([a], "fused")
