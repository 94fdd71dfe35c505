"""The Nature preprocessing (Mnih et al. 2015) as markovrl builds it on ale-py's Breakout.

Observations are 84x84x4 uint8 stacks (channels last, what NatureCNN reads); training
clips rewards and ends episodes at a lost life without restarting the game; evaluation
plays whole games with raw scores; resets use 1 to 30 no-op frames and press FIRE.
"""

from __future__ import annotations

import numpy as np
import pytest

from markovrl.deep.atari import EVAL_EPSILON, is_atari, make_atari


def random_steps(env, n, seed=0):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = []
    for _ in range(n):
        obs, r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
        out.append((obs, float(r), term, trunc, info))
        if term or trunc:
            env.reset()
    return out


def test_observations_are_84x84x4_uint8_with_the_first_frame_repeated():
    env = make_atari("ALE/Breakout-v5")
    assert env.observation_space.shape == (84, 84, 4)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (84, 84, 4) and obs.dtype == np.uint8
    for k in range(3):  # FrameStackObservation's "reset" padding
        np.testing.assert_array_equal(obs[..., k], obs[..., 3])
    nxt = env.step(0)[0]
    np.testing.assert_array_equal(nxt[..., :3], obs[..., 1:])  # a rolling window
    assert not np.array_equal(nxt[..., 3], obs[..., 3])


def test_reset_uses_1_to_30_noop_frames_then_fire():
    starts = set()
    env = make_atari("ALE/Breakout-v5", training=False)
    for seed in range(8):
        _, info = env.reset(seed=seed)
        # noops are single frames (the base env has frameskip=1); FIRE is one 4-frame step
        noops = info["episode_frame_number"] - 4
        assert 1 <= noops <= 30
        starts.add(noops)
    assert len(starts) > 2


def test_training_rewards_are_clipped_evaluation_rewards_are_raw():
    # Space Invaders pays 5 to 30 points an invader: clipping is visible at once
    train = random_steps(make_atari("ALE/SpaceInvaders-v5", training=True), 300)
    raw = random_steps(make_atari("ALE/SpaceInvaders-v5", training=False), 300)
    assert {r for _, r, *_ in train} <= {0.0, 1.0} and max(r for _, r, *_ in train) == 1.0
    assert max(r for _, r, *_ in raw) >= 5.0


def test_a_lost_life_ends_a_training_episode_but_not_the_game():
    env = make_atari("ALE/Breakout-v5", training=True)
    steps = random_steps(env, 250)
    ends = [info for _, _, term, trunc, info in steps if term or trunc]
    assert len(ends) >= 4
    first = ends[0]
    assert first["lives"] == 4 and first["game_over"] is False
    lives = [info["lives"] for info in ends[:5]]
    assert lives == [4, 3, 2, 1, 0]  # one episode per life, the game runs on
    assert ends[4]["game_over"] is True


def test_evaluation_plays_the_whole_game():
    env = make_atari("ALE/Breakout-v5", training=False)
    steps = random_steps(env, 400)
    ends = [i for i, (_, _, term, trunc, _) in enumerate(steps) if term or trunc]
    assert ends, "a random Breakout game lasts well under 400 steps"
    assert steps[ends[0]][4]["lives"] == 0
    assert all(steps[i][4]["lives"] > 0 for i in range(ends[0]))


def test_protocol_constants_and_detection():
    assert EVAL_EPSILON == 0.05
    assert is_atari("ALE/Breakout-v5") and not is_atari("CartPole-v1")
    assert is_atari(make_atari("ALE/Pong-v5"))


def test_sticky_actions_are_on_by_default_and_can_be_turned_off():
    on = make_atari("ALE/Breakout-v5")
    off = make_atari("ALE/Breakout-v5", repeat_action_probability=0.0)
    assert on.unwrapped.spec.kwargs["repeat_action_probability"] == 0.25
    assert off.unwrapped.spec.kwargs["repeat_action_probability"] == 0.0


def test_bad_settings_are_refused():
    from markovrl.errors import ConfigError

    with pytest.raises(ConfigError, match="frame_skip"):
        make_atari("ALE/Breakout-v5", frame_skip=0)


def test_the_env_spec_rebuilds_the_whole_preprocessing_chain():
    # vector envs (A2C, PPO) build their copies from env.spec: every wrapper must come back
    import gymnasium

    env = make_atari("ALE/Breakout-v5", repeat_action_probability=0.0)
    again = gymnasium.make(env.spec)
    assert str(again) == str(env)
    assert again.observation_space == env.observation_space
    a, _ = env.reset(seed=3)
    b, _ = again.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    for _ in range(20):  # same game, same frames, same life-loss ends
        sa, sb = env.step(3), again.step(3)
        np.testing.assert_array_equal(sa[0], sb[0])
        assert sa[1:4] == sb[1:4]


def test_ppo_with_the_nature_cnn_trains_on_frames_and_records_the_policy_it_acts_with(tmp_path):
    import jax

    from markovrl.deep.actor_critic import dist_terms
    from markovrl.deep.ppo import PPO, PPOConfig

    env = make_atari("ALE/Breakout-v5", repeat_action_probability=0.0)
    cfg = PPOConfig(seed=0, torso="nature_cnn", n_envs=2, n_steps=8, batch_size=16, n_epochs=1)
    agent = PPO(env, cfg)
    before = [np.asarray(x).copy() for x in jax.tree_util.tree_leaves(agent.params)]
    agent.learn(16)
    after = jax.tree_util.tree_leaves(agent.params)
    assert agent.updates == 1
    assert any(not np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    # the device policy (CNNs act on the device) records log pi(a|s) and V(s) of the
    # very parameters the update then starts from
    ro, _ = agent._ensure_collector().collect(4, agent._key)
    obs, acts = ro.obs.reshape(-1, 84, 84, 4), ro.actions.reshape(-1)
    logp, _, v = dist_terms(agent.net, True, agent.params, obs, acts)
    np.testing.assert_allclose(np.asarray(logp), ro.log_probs.reshape(-1), atol=1e-5)
    np.testing.assert_allclose(np.asarray(v), ro.values.reshape(-1), atol=1e-5)
    agent.save(tmp_path / "ckpt")
    loaded = PPO.load(tmp_path / "ckpt", env=env)
    frames = [env.reset(seed=s)[0] for s in range(3)]
    assert [agent.act(f) for f in frames] == [loaded.act(f) for f in frames]


def test_a2c_and_ppo_given_a_raw_ale_id_train_on_the_nature_preprocessing():
    from markovrl.deep.a2c import A2C, A2CConfig
    from markovrl.deep.ppo import PPO, PPOConfig
    from markovrl.errors import ConfigError

    agent = A2C("ALE/Breakout-v5", A2CConfig(seed=0, torso="nature_cnn", n_envs=2))
    assert agent.env.observation_space.shape == (84, 84, 4)
    assert "EpisodicLife" in str(agent.env) and "ClipReward" in str(agent.env)
    agent.learn(10)  # the vector env's copies are the same chain
    assert "EpisodicLife" in str(agent._venv.envs[0])
    assert agent._atari is not None
    whole = agent._atari.make_eval()  # evaluation: whole games, raw scores
    assert "EpisodicLife" not in str(whole) and "ClipReward" not in str(whole)
    # whole games with the Nature protocol's epsilon: an untrained mode never presses FIRE
    # after a lost life, and a deterministic evaluation would run to the 27k-step limit
    res = agent.evaluate(episodes=1, seed=5)
    assert res.mean_length < 5_000 and np.isfinite(res.mean_return)
    with pytest.raises(ConfigError, match="nature_cnn"):
        PPO("ALE/Breakout-v5", PPOConfig(seed=0))
    off = PPO("ALE/Breakout-v5", PPOConfig(seed=0, torso="nature_cnn", atari="off"))
    assert off.env.observation_space.shape == (210, 160, 3)
