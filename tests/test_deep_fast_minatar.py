"""The compiled DQN loop on JAX MinAtar Breakout (deep/fast/minatar_scan.py).

Its replay memory is checked against the numpy env (markovrl/MinAtar-Breakout-v0): every
stored transition must be the one the env produces under the stored action; its network
against the flax MinAtar CNN; its target network and loss against their definitions.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from markovrl.config import config_from_mapping, load_preset
from markovrl.deep.dqn import DQNConfig
from markovrl.deep.fast.minatar_scan import Replay, ScanDQN, train
from markovrl.envs.minatar import MinAtarBreakoutEnv
from markovrl.errors import ConfigError


def minatar_config(**changes: object) -> DQNConfig:
    d = load_preset("dqn", "minatar")
    d.pop("__env__", None)
    d.pop("__run__", None)
    return dataclasses.replace(config_from_mapping(DQNConfig, d), **changes)  # type: ignore[arg-type]


def random_batch(seed: int, n: int = 32, terminated: bool = False) -> Replay:
    k1, k2, k3, k4 = jax.random.split(jax.random.key(seed), 4)
    return Replay(
        obs=jax.random.bernoulli(k1, 0.3, (n, 10, 10, 4)).astype(jnp.uint8),
        actions=jax.random.randint(k2, (n,), 0, 6),
        rewards=jax.random.bernoulli(k3, 0.5, (n,)).astype(jnp.float32),
        next_obs=jax.random.bernoulli(k4, 0.3, (n, 10, 10, 4)).astype(jnp.uint8),
        terminated=jnp.full((n,), terminated),
    )


def test_q_values_by_patches_equal_the_flax_minatar_cnn() -> None:
    algo = ScanDQN(minatar_config(buffer_size=64), 1000)
    params = algo.init().params
    obs = random_batch(0, 64).obs
    np.testing.assert_allclose(
        np.asarray(algo.q_values(params, obs)),
        np.asarray(algo.net.apply(params, obs)),
        rtol=1e-5,
        atol=1e-6,
    )


def test_a_terminal_transition_does_not_bootstrap() -> None:
    """With every transition terminal the target is r alone: the loss is the mean Huber
    loss of r - Q(s, a), whatever theta- says."""
    algo = ScanDQN(minatar_config(buffer_size=64), 1000)
    params = algo.init().params
    other = ScanDQN(minatar_config(buffer_size=64, seed=9), 1000).init().params
    b = random_batch(1, terminated=True)
    q = np.asarray(algo.net.apply(params, b.obs))
    q_sa = q[np.arange(32), np.asarray(b.actions)]
    expected = np.mean(np.asarray(optax.huber_loss(np.asarray(b.rewards) - q_sa, delta=1.0)))
    assert float(algo.loss(params, other, b)) == pytest.approx(expected, rel=1e-5)
    # not terminal: y = r + gamma max_a' Q(s', a'; theta-)
    b = b._replace(terminated=jnp.zeros(32, dtype=bool))
    y = np.asarray(b.rewards) + 0.99 * np.asarray(algo.net.apply(other, b.next_obs)).max(axis=1)
    d = y - q_sa
    expected = np.mean(np.where(np.abs(d) <= 1, 0.5 * d**2, np.abs(d) - 0.5))
    assert float(algo.loss(params, other, b)) == pytest.approx(expected, rel=1e-5)


def test_the_target_network_is_copied_every_c_updates() -> None:
    algo = ScanDQN(minatar_config(buffer_size=64, target_update_interval=3), 1000)
    c = algo.init()
    theta0 = c.params
    learner = (c.params, c.target, c.opt_state, c.updates)
    update = jax.jit(algo.update)
    b = random_batch(2)
    for n in range(1, 7):
        learner, loss = update(learner, b)
        params, target = learner[0], learner[1]
        same = jax.tree.leaves(
            jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b)), params, target)
        )
        assert all(same) == (n % 3 == 0), n
        if n < 3:  # theta- is still theta_0
            assert all(jax.tree.leaves(jax.tree.map(jnp.array_equal, target, theta0)))
        assert np.isfinite(float(loss))


def ball_start(obs: np.ndarray) -> int:
    assert obs[3, 0, 1] + obs[3, 9, 1] == 1
    return int(obs[3, 9, 1])


def test_a_short_run_learns_and_stores_exactly_what_the_env_produced() -> None:
    """3,000 steps, learning from step 500 (sticky actions off, so the only randomness of
    the env is each game's start): every loss is finite, and the numpy env, replaying the
    stored actions from the stored starts, produces every stored transition."""
    steps = 3_000
    cfg = minatar_config(
        buffer_size=4096, learning_starts=500, exploration_steps=1000, seed=3, log_interval=500
    )
    res = train(cfg, steps, chunk=500, sticky_action_prob=0.0)
    assert len(res.losses) == steps - 500 and np.isfinite(res.losses).all()
    assert int(res.carry.t) == steps and int(res.carry.updates) == steps - 500
    r = jax.device_get(res.carry.replay)
    obs, actions, rewards, next_obs, terms = (np.asarray(x)[:steps] for x in r)
    env = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    o, _ = env.reset(options={"ball_start": ball_start(obs[0])})
    episodes = []
    ret = 0.0
    for t in range(steps):
        assert np.array_equal(o, obs[t]), t
        o, rew, term, _, _ = env.step(int(actions[t]))
        assert np.array_equal(o, next_obs[t]), t
        assert (rew, term) == (float(rewards[t]), bool(terms[t])), t
        ret += rew
        if term:
            episodes.append(ret)
            ret = 0.0
            if t + 1 < steps:
                o, _ = env.reset(options={"ball_start": ball_start(obs[t + 1])})
    assert episodes == res.episode_returns.tolist()
    assert len(episodes) > 100
    # after the first 1,000 steps epsilon is 0.1: most actions are the network's greedy
    # ones; under a uniform policy no action's share of 1,500 would pass 1/6 by 6 sigma
    n = steps - 1500
    late = np.bincount(actions[1500:], minlength=6) / n
    assert late.max() > 1 / 6 + 6 * (5 / 36 / n) ** 0.5


def test_the_ring_buffer_keeps_the_last_capacity_steps() -> None:
    """Without learning the trajectory does not depend on the capacity: a ring of 1,000
    holds step t in row t mod 1000, equal to row t of a ring that never wrapped."""
    rows = {}
    for size in (1000, 4096):
        algo = ScanDQN(minatar_config(buffer_size=size, learning_starts=10**9), 10**5, chunk=800)
        c = algo.init()
        for _ in range(3):
            c, _ = algo.run_chunk(c)
        rows[size] = jax.device_get(c.replay)
    t = np.arange(1400, 2400)
    for small, big in zip(rows[1000], rows[4096], strict=True):
        assert np.array_equal(np.asarray(small)[t % 1000], np.asarray(big)[t])
    assert np.asarray(rows[4096].terminated)[:2400].sum() > 100


@pytest.mark.parametrize(
    ("change", "word"),
    [
        ({"double_q": True}, "double_q"),
        ({"torso": "nature_cnn"}, "torso"),
        ({"gradient_steps": 2}, "gradient_steps"),
        ({"target_update_unit": "env_steps"}, "target_update_unit"),
    ],
)
def test_unsupported_settings_are_refused_by_name(change: dict[str, object], word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        ScanDQN(minatar_config(**change), 1000)
    with pytest.raises(ConfigError, match="learning_starts"):
        train(minatar_config(), 1000)


@pytest.mark.parametrize("target_network", [True, False])
def test_the_compiled_update_is_the_python_loops_update(target_network: bool) -> None:
    """From the same theta, theta- and optimiser state, ten minibatches (terminal ones
    among them) move the compiled loop's network exactly as ``markovrl train dqn``'s
    training phase moves the agent's (float32 reassociation aside: the convolution is a
    product of patches here, flax's ``nn.Conv`` there); theta- is copied at update 5."""
    from markovrl.deep import dqn_update
    from markovrl.deep.dqn import DQN
    from markovrl.envs.make import make_env

    cfg = minatar_config(
        buffer_size=64, target_update_interval=5, target_network=target_network, seed=4
    )
    agent = DQN(make_env("markovrl/MinAtar-Breakout-v0"), cfg)
    algo = ScanDQN(cfg, 1000)
    batches = [random_batch(10 + i, terminated=i % 3 == 0) for i in range(10)]
    start = (agent.params, agent.target_params, agent.opt_state, jnp.int32(0))
    ours, theirs = start, start
    phase = dqn_update.train_phase(agent)
    for b in batches:
        ours, loss = jax.jit(algo.update)(ours, b)
        stacked = jax.tree.map(lambda x: x[None], algo.sample(b))
        theirs, (their_loss, _) = phase(theirs, stacked._replace(weights=jnp.ones((1, 32))))
        assert float(loss) == pytest.approx(float(their_loss[0]), rel=1e-4, abs=1e-6)
    assert int(ours[3]) == int(theirs[3]) == 10
    for mine, ref in zip(jax.tree.leaves(ours[:2]), jax.tree.leaves(theirs[:2]), strict=True):
        np.testing.assert_allclose(np.asarray(mine), np.asarray(ref), rtol=1e-4, atol=1e-6)
    moved = jax.tree.leaves(jax.tree.map(lambda a, b: bool(jnp.any(a != b)), ours[0], start[0]))
    assert all(moved)  # ten RMSProp steps move every weight
