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


@pytest.mark.slow
def test_nature_cnn_torso_on_pixel_observations(tmp_path: object) -> None:
    from pathlib import Path

    import numpy as np

    from markovrl.deep.ppo import PPO, PPOConfig

    env = make_env("markovrl/Grid-v0", size=5, obs="image", image_scale=8, image_channels=1)
    cfg = PPOConfig(n_envs=2, n_steps=16, batch_size=16, n_epochs=1, torso="nature_cnn")
    agent = PPO(env, cfg)
    assert agent.learn(32)["steps"] == 32
    agent.save(Path(str(tmp_path)) / "ckpt")
    loaded = PPO.load(Path(str(tmp_path)) / "ckpt", env=env)
    frames = [env.unwrapped.observation(s) for s in range(25)]  # type: ignore[attr-defined]
    assert [agent.act(f) for f in frames] == [loaded.act(f) for f in frames]
    assert all(0 <= a < 4 for a in (agent.act(f) for f in frames))
    assert np.asarray(frames[0]).dtype == np.uint8  # bytes in, scaled inside the network
