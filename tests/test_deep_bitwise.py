"""Fixed-seed runs whose parameters are pinned bit for bit.

The digests are the sha256 of every parameter array (float32 bytes, in sorted name
order) after a short CartPole run. They were computed on main at commit addf011 on this
project's x86-64 CPU test machine (jax on XLA:CPU), before the losses moved to
:mod:`markovrl.deep.losses`: a change that moves one bit of the learning arithmetic of
DQN, A2C or PPO changes a digest. A different CPU or XLA version may round differently;
then the digests are recomputed on main first, never from the changed code.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import pytest

pytest.importorskip("jax")

import jax

from markovrl.checkpoint import flatten_tree
from markovrl.deep.a2c import A2C, A2CConfig
from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.deep.ppo import PPO, PPOConfig
from markovrl.envs.make import make_env

#: where the digests were computed: XLA:CPU's rounding depends on the CPU and XLA's version
PINNED_ON = ("AMD EPYC", "0.10.2")


def _machine() -> tuple[str, str]:
    model = ""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next(
                (ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), ""
            )
    except OSError:
        pass
    return model, jax.__version__


if _machine() != PINNED_ON:
    pytest.skip(
        f"the digests were computed on {PINNED_ON[0]} with jax {PINNED_ON[1]}, this is "
        f"{_machine()[0] or 'an unknown CPU'} with jax {_machine()[1]}: recompute them on main",
        allow_module_level=True,
    )


def digest(params: Any) -> str:
    arrays = flatten_tree(jax.device_get(params), "params")
    h = hashlib.sha256()
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


DQN_RUNS = {
    "dqn": (
        {},
        "dff44cba07df45c5d1d4eda93ed3c02cc7e2bb65d51e551fff2698fa80d32284"
        " 8150278a606e1af870e7a2380928cc2310e24e4168d884c9e670ec4967c44c71",
    ),
    "double-squared-polyak": (
        {"double_q": True, "loss": "squared", "tau": 0.5, "target_update_interval": 50},
        "fa13b4bc8b25a6f25429ae3128ed8200221b7459b61abdefc83ed14d7cda9bde"
        " 23208eb8ed4b743f26f05a59dc4a2e5a95879bb3160709c2b79a8637a776ab84",
    ),
}


@pytest.mark.parametrize("name", sorted(DQN_RUNS))
def test_dqn_cartpole_2000_steps_is_bit_identical(name: str) -> None:
    kw, expected = DQN_RUNS[name]
    cfg = DQNConfig(seed=0, learning_starts=100, buffer_size=10_000, learning_rate=1e-3, **kw)
    agent = DQN(make_env("CartPole-v1"), cfg)
    agent.learn(2_000)
    assert digest(agent.params) + " " + digest(agent.target_params) == expected


def test_ppo_cartpole_1024_steps_is_bit_identical() -> None:
    cfg = PPOConfig(seed=0, n_envs=4, n_steps=64, batch_size=64, n_epochs=4, net_arch=(32, 32))
    agent = PPO(make_env("CartPole-v1"), cfg)
    agent.learn(1_024)
    assert (
        digest(agent.params) == "0306a67b3fbf532118f5974fad5d6b7687df74b60086458ce9b00684881cbfd7"
    )


def test_ppo_pendulum_gaussian_1024_steps_is_bit_identical() -> None:
    cfg = PPOConfig(
        seed=0, n_envs=2, n_steps=128, batch_size=64, n_epochs=2, net_arch=(32,), clip_range_vf=0.2
    )
    agent = PPO(make_env("Pendulum-v1"), cfg)
    agent.learn(1_024)
    assert (
        digest(agent.params) == "a3018f4993a500997cc9bb0b3b996507f125dc52e050c29a5ce2518a3cb7eabd"
    )


def test_a2c_cartpole_1024_steps_is_bit_identical() -> None:
    cfg = A2CConfig(seed=0, n_envs=4, n_steps=8, net_arch=(32, 32), ent_coef=0.01)
    agent = A2C(make_env("CartPole-v1"), cfg)
    agent.learn(1_024)
    assert (
        digest(agent.params) == "67285b97497f905cc0bb4e2686b6d3317dacb682a88db14f912a8b7aba9c58f5"
    )
