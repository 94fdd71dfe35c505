"""DQN's learning-rate schedule: SB3's linear ``lr x (1 - t/T)``, held for a training phase."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.envs.make import make_env
from markovrl.errors import ConfigError

SMALL = {
    "net_arch": (32,),
    "batch_size": 16,
    "buffer_size": 2000,
    "learning_starts": 50,
    "train_freq": 4,
    "gradient_steps": 3,
    "seed": 3,
}


def _agent(**over) -> DQN:
    return DQN(make_env("CartPole-v1"), DQNConfig(**{**SMALL, **over}))


def _phase(agent: DQN, scale):
    batch = agent.buffer.sample(np.random.default_rng(1), 16, n_batches=3)
    (params, _, _, _), _ = agent._fns["train_phase"](agent._device_state(), batch, scale)
    return jax.tree.leaves(params)


def test_a_scaled_phase_is_a_phase_at_the_scaled_step_size():
    # Adam's (and clipped Adam's) step is proportional to its step size, so lr 1e-3 at
    # scale 0.25 is lr 2.5e-4: the same parameters up to rounding
    scheduled = _agent(learning_rate=1e-3, lr_schedule="linear")
    scheduled.learn(200)
    plain = _agent(learning_rate=2.5e-4)
    plain.learn(200)
    plain.params = scheduled.params
    plain.target_params = scheduled.target_params
    plain.opt_state = scheduled.opt_state
    plain.buffer = scheduled.buffer
    a = _phase(scheduled, np.float32(0.25))
    b = _phase(plain, None)
    before = jax.tree.leaves(scheduled.params)
    assert any(not np.allclose(x, y) for x, y in zip(a, before, strict=True))  # it moved
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-7)


def test_scale_zero_leaves_theta_where_it_is():
    agent = _agent(lr_schedule="linear")
    agent.learn(200)
    before = [np.asarray(x) for x in jax.tree.leaves(agent.params)]
    after = _phase(agent, np.float32(0.0))
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))


def test_constant_is_the_unscheduled_path_bit_for_bit():
    # lr_schedule="constant" passes no scale: the same compiled phase as before the option
    a, b = _agent(), _agent(lr_schedule="constant")
    a.learn(300)
    b.learn(300)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        assert np.array_equal(np.asarray(x), np.asarray(y))


def test_linear_changes_what_is_learned():
    const, lin = _agent(), _agent(lr_schedule="linear")
    const.learn(400)
    lin.learn(400)
    diff = [
        not np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree.leaves(const.params), jax.tree.leaves(lin.params), strict=True)
    ]
    assert any(diff)


def test_unknown_schedule_is_refused_by_name():
    with pytest.raises(ConfigError, match="lr_schedule"):
        DQNConfig(lr_schedule="cosine")  # type: ignore[arg-type]
