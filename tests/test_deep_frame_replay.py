"""Frames stored once give back exactly the stacks the environment produced (text section 5's D).

A naive buffer that stores whole ``(s_t, a_t, r_t, s_{t+1})`` stacks is the ground truth:
for the same transitions the frame buffer must return identical arrays, across episode
starts (padding), terminations, truncations (which bootstrap from the true final
observation) and the ring's wrap-around.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import psutil
import pytest
from gymnasium.wrappers import FrameStackObservation

from markovrl.deep.atari import ChannelsLast, make_atari
from markovrl.deep.frame_replay import FrameReplayBuffer, frame_replay_bytes
from markovrl.deep.replay import ReplaySample
from markovrl.errors import ConfigError, ValidationError


class CounterFrames(gym.Env[np.ndarray, int]):
    """Each frame is unique: pixels hold (episode, step); episodes end by termination or time limit."""

    def __init__(self, seed: int = 0) -> None:
        self.observation_space = gym.spaces.Box(0, 255, (6, 5), np.uint8)
        self.action_space = gym.spaces.Discrete(3)
        self.rng = np.random.default_rng(seed)
        self.episode = 0
        self.t = 0

    def _frame(self) -> np.ndarray:
        f = np.zeros((6, 5), np.uint8)
        f[0] = self.episode % 251 + 1
        f[1] = self.t % 251 + 1
        f[2] = self.t // 251
        return f

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        self.length = int(self.rng.integers(1, 12))
        self.ends_by_truncation = bool(self.rng.random() < 0.5)
        return self._frame(), {}

    def step(self, action: int) -> Any:
        self.t += 1
        done = self.t >= self.length
        term = done and not self.ends_by_truncation
        trunc = done and self.ends_by_truncation
        return self._frame(), float(self.rng.normal()), term, trunc, {}


def fill(env: Any, buf: FrameReplayBuffer, steps: int, seed: int) -> list[tuple[Any, ...]]:
    """Play random actions; store in ``buf`` and return the naive (full-stack) record."""
    rng = np.random.default_rng(seed)
    naive: list[tuple[Any, ...]] = []
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        a = int(rng.integers(env.action_space.n))
        nxt, r, term, trunc, _ = env.step(a)
        flat = buf.add(obs[None], [a], [r], nxt[None], [term], [trunc])
        naive.append((int(flat[0]), obs.copy(), a, float(r), bool(term), bool(trunc), nxt.copy()))
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
    return naive


def check_against_naive(
    buf: FrameReplayBuffer, naive: list[tuple[Any, ...]], gamma: float, keep: bool
) -> dict[str, int]:
    # the transitions still stored: the latest one written at each flat position
    latest = {rec[0]: rec for rec in naive}
    flat = np.unique(buf.sample_indices(np.random.default_rng(1), 4000))
    batch = buf.gather(flat)
    assert isinstance(batch, ReplaySample)
    seen = {"terminated": 0, "truncated": 0, "episode_start": 0, "mid": 0}
    for i, f in enumerate(flat):
        _, obs, a, r, term, trunc, nxt = latest[int(f)]
        np.testing.assert_array_equal(batch.obs[i], obs)
        assert batch.actions[i] == a
        assert batch.rewards[i] == np.float32(r)
        assert batch.discounts[i] == np.float32(gamma * (not term))
        if term and not keep:
            # never enters the target (discount 0); the buffer repeats obs there
            np.testing.assert_array_equal(batch.next_obs[i], obs)
        else:
            np.testing.assert_array_equal(batch.next_obs[i], nxt)
        seen["terminated"] += term
        seen["truncated"] += trunc
        seen["episode_start"] += bool((obs == obs[..., -1:]).all())
        seen["mid"] += not (term or trunc)
    return seen


@pytest.mark.parametrize("keep", [False, True])
def test_stacks_match_a_naive_buffer_across_episode_ends_and_wraparound(keep: bool) -> None:
    env = ChannelsLast(FrameStackObservation(CounterFrames(), 4, padding_type="reset"))
    buf = FrameReplayBuffer(
        97, frame_shape=(6, 5), gamma=0.9, keep_terminal_frames=keep, check_memory=False
    )
    naive = fill(env, buf, 400, seed=3)
    assert buf.written[0] > buf.rows  # the ring wrapped around several times
    seen = check_against_naive(buf, naive, 0.9, keep)
    assert min(seen.values()) > 3, seen


def test_zero_padding_matches_frame_stack_observation_zero() -> None:
    env = ChannelsLast(FrameStackObservation(CounterFrames(1), 3, padding_type="zero"))
    buf = FrameReplayBuffer(50, (6, 5), stack=3, gamma=0.5, padding="zero", check_memory=False)
    naive = fill(env, buf, 200, seed=4)
    check_against_naive(buf, naive, 0.5, keep=False)


def test_breakout_frames_match_a_naive_buffer() -> None:
    env = gym.wrappers.TimeLimit(make_atari("ALE/Breakout-v5", training=True), 20)
    buf = FrameReplayBuffer(250, gamma=0.99, check_memory=False)
    naive = fill(env, buf, 400, seed=0)
    seen = check_against_naive(buf, naive, 0.99, keep=False)
    assert seen["terminated"] > 0 and seen["truncated"] > 0  # life losses and time limits


def test_n_step_returns_stop_at_episode_ends() -> None:
    env = ChannelsLast(FrameStackObservation(CounterFrames(2), 4, padding_type="reset"))
    g, n = 0.9, 3
    buf = FrameReplayBuffer(500, (6, 5), gamma=g, n_step=n, check_memory=False)
    naive = fill(env, buf, 300, seed=5)
    by_flat = {rec[0]: k for k, rec in enumerate(naive)}
    flat = np.unique(buf.sample_indices(np.random.default_rng(0), 2000))
    batch = buf.gather(flat)
    for i, f in enumerate(flat):
        k = by_flat[int(f)]
        ret, m, term, nxt = 0.0, 0, False, None
        for j in range(n):
            newest_pending = not (naive[-1][4] or naive[-1][5])
            if j > 0 and k + j == len(naive) - 1 and newest_pending:
                break  # its next frame is not stored yet
            _, _, _, r, te, tr, nx = naive[k + j]
            ret += g**j * r
            m, term, nxt = j + 1, te, nx
            if te or tr:
                break
        assert batch.rewards[i] == pytest.approx(ret, rel=1e-5, abs=1e-5)
        assert batch.discounts[i] == pytest.approx(g**m * (not term), rel=1e-6)
        if not term:
            np.testing.assert_array_equal(batch.next_obs[i], nxt)


def test_out_of_order_or_unpadded_observations_are_refused() -> None:
    env = ChannelsLast(FrameStackObservation(CounterFrames(), 4, padding_type="zero"))
    buf = FrameReplayBuffer(50, (6, 5), check_memory=False)
    obs, _ = env.reset(seed=0)
    nxt = env.step(0)[0]
    with pytest.raises(ValidationError, match="padding"):
        buf.add(obs[None], [0], [0.0], nxt[None], [False], [False])
    env = ChannelsLast(FrameStackObservation(CounterFrames(), 4))
    obs, _ = env.reset(seed=0)
    nxt = env.step(0)[0]
    after = env.step(0)[0]
    buf.add(obs[None], [0], [0.0], nxt[None], [False], [False])
    buf.add(nxt[None], [0], [0.0], after[None], [False], [False])
    with pytest.raises(ValidationError, match="continue"):  # a step replayed out of order
        buf.add(obs[None], [0], [0.0], nxt[None], [False], [False])


def test_memory_is_reported_up_front_and_fits_the_target() -> None:
    rss = psutil.Process().memory_info().rss
    buf = FrameReplayBuffer(1_000_000, check_memory=False)
    mem = buf.memory()
    # one 84x84 uint8 frame (7,056 bytes, the floor) plus 12 bytes: under 7.2 KB
    assert 84 * 84 <= mem["bytes_per_transition"] <= 7200
    assert mem["total_bytes"] == frame_replay_bytes(1_000_000) < 7.2e9
    assert "7.07 GB" in buf.describe()
    # np.zeros maps pages lazily: nothing is touched until the ring fills
    assert psutil.Process().memory_info().rss - rss < 100e6


def test_a_capacity_that_cannot_fit_is_refused_with_the_figures() -> None:
    too_big = int(2 * psutil.virtual_memory().total / (84 * 84)) + 1
    with pytest.raises(ConfigError, match=r"needs .* GB .* available; lower buffer_size"):
        FrameReplayBuffer(too_big)
