"""PPO solves CartPole-v1 with the RL Zoo preset (slow: about 100k environment steps at most)."""

from __future__ import annotations

import pytest

pytest.importorskip("jax")

from markovrl.envs.make import make_env
from markovrl.training import resolve


@pytest.mark.slow
def test_ppo_preset_solves_cartpole() -> None:
    spec = resolve("ppo", preset="cartpole", seed=0)
    assert spec.steps == 100_000 and spec.env_id == "CartPole-v1"
    agent = spec.agent_cls(make_env(spec.env_id), spec.config)
    solved: list[int] = []

    def cb(step: int, _m: object) -> bool:
        if step >= 20_000 * (len(solved) + 1) or step >= 99_000:
            if agent.evaluate(episodes=10, seed=10_000).mean_return >= 475:
                solved.append(step)
                return False
            solved.append(-1)
        return True

    agent.learn(spec.steps, callbacks=[cb])
    assert solved and solved[-1] > 0, "PPO did not reach a greedy mean return of 475"
