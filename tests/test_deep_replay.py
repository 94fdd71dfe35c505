"""The replay buffer D of text section 5: counts, discounts, n-step returns, priorities."""

from __future__ import annotations

import numpy as np
import pytest

from markovrl.deep.replay import ReplayBuffer, SumTree, ring_rows
from markovrl.errors import CheckpointError, ConfigError


def fill(buf: ReplayBuffer, rewards, terminated, truncated) -> None:
    for t, (r, te, tr) in enumerate(zip(rewards, terminated, truncated, strict=True)):
        buf.add(
            np.array([[t]], np.float32),
            np.array([t % 2]),
            np.array([r], np.float32),
            np.array([[t + 1]], np.float32),
            np.array([te]),
            np.array([tr]),
        )


def test_counts_and_wraparound() -> None:
    buf = ReplayBuffer(5, (1,), gamma=0.9)
    fill(buf, [1.0] * 7, [False] * 7, [False] * 7)
    assert len(buf) == 5 and buf.pos == 2 and buf.full and buf.added == 7
    # the two oldest (obs 0 and 1) were overwritten by obs 5 and 6
    assert sorted(buf.obs[:, 0, 0].tolist()) == [2, 3, 4, 5, 6]


def test_discount_folds_termination_not_truncation() -> None:
    """discount = gamma * (1 - terminated): a time-limit cut still bootstraps."""
    buf = ReplayBuffer(10, (1,), gamma=0.9)
    fill(buf, [1.0, 2.0, 3.0], [False, True, False], [False, False, True])
    s = buf.gather(np.arange(3))
    np.testing.assert_allclose(s.discounts, [0.9, 0.0, 0.9], rtol=1e-6)
    np.testing.assert_array_equal(s.next_obs[:, 0], [1, 2, 3])
    np.testing.assert_array_equal(s.weights, 1.0)


def reference_n_step(rewards, terminated, truncated, i, n, gamma, newest):
    g, disc, last = 0.0, 1.0, i
    for k in range(n):
        j = i + k
        if j > newest:
            break
        g += gamma**k * rewards[j]
        disc = gamma ** (k + 1)
        last = j
        if terminated[j] or truncated[j]:
            break
    if terminated[last]:
        disc = 0.0
    return g, disc, last


def test_n_step_returns_match_a_reference_loop() -> None:
    rng = np.random.default_rng(0)
    T, n, gamma = 40, 3, 0.9
    rewards = rng.normal(size=T).astype(np.float32)
    term = rng.random(T) < 0.1
    trunc = (rng.random(T) < 0.1) & ~term
    buf = ReplayBuffer(64, (1,), gamma=gamma, n_step=n)
    fill(buf, rewards, term, trunc)
    s = buf.gather(np.arange(T))
    for i in range(T):
        g, d, last = reference_n_step(rewards, term, trunc, i, n, gamma, T - 1)
        assert s.rewards[i] == pytest.approx(g, rel=1e-5, abs=1e-6)
        assert s.discounts[i] == pytest.approx(d, rel=1e-6)
        assert s.next_obs[i, 0] == last + 1


def test_uniform_sampling_covers_the_buffer() -> None:
    buf = ReplayBuffer(8, (1,))
    fill(buf, [0.0] * 8, [False] * 8, [False] * 8)
    idx = buf.sample_indices(np.random.default_rng(1), 4000)
    counts = np.bincount(idx, minlength=8)
    assert counts.min() > 400  # each of 8 expected 500 times
    s = buf.sample(np.random.default_rng(1), 32, n_batches=5)
    assert s.obs.shape == (5, 32, 1) and s.actions.shape == (5, 32)


def test_sum_tree_find_matches_cumulative_sums() -> None:
    rng = np.random.default_rng(2)
    p = rng.random(13)
    tree = SumTree(13)
    tree.set(np.arange(13), p)
    assert tree.total == pytest.approx(p.sum())
    u = rng.random(1000) * p.sum()
    expected = np.searchsorted(np.cumsum(p), u, side="right")
    np.testing.assert_array_equal(tree.find(u), expected)


def test_prioritized_sampling_is_proportional_to_priority() -> None:
    buf = ReplayBuffer(4, (1,), prioritized=True, alpha=1.0)
    fill(buf, [0.0] * 4, [False] * 4, [False] * 4)
    buf.update_priorities(np.arange(4), np.array([1.0, 2.0, 3.0, 4.0]) - 1e-6)
    idx = buf.sample_indices(np.random.default_rng(3), 100, n_batches=200)
    freq = np.bincount(idx.ravel(), minlength=4) / idx.size
    np.testing.assert_allclose(freq, [0.1, 0.2, 0.3, 0.4], atol=0.01)
    s = buf.gather(np.array([[0, 3]]), beta=1.0)
    # w_i = (N P(i))^-beta normalised by the batch max: P = .1 and .4 -> w = 1 and 0.25
    np.testing.assert_allclose(s.weights, [[1.0, 0.25]], rtol=1e-5)


def test_state_round_trip() -> None:
    buf = ReplayBuffer(6, (1,), n_envs=2, prioritized=True)
    for t in range(5):
        buf.add(
            np.full((2, 1), t),
            np.array([0, 1]),
            np.ones(2),
            np.full((2, 1), t + 1),
            np.array([False, t == 3]),
            np.zeros(2, bool),
        )
    other = ReplayBuffer(6, (1,), n_envs=2, prioritized=True)
    other.load_state(buf.state_arrays(), buf.state_dict())
    a = buf.sample(np.random.default_rng(4), 16)
    b = other.sample(np.random.default_rng(4), 16)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert other.tree is not None and buf.tree is not None
    np.testing.assert_array_equal(other.tree.tree, buf.tree.tree)


def test_ring_rows_split_the_capacity_over_the_envs() -> None:
    # 10 transitions over 3 envs: ceil(10 / 3) = 4 rows, one column per env
    assert ring_rows(10, 3, 1) == 4 and ring_rows(9, 3, 5) == 3
    for capacity, n_envs, n_step, name in [
        (0, 1, 1, "buffer_size"),
        (5, 0, 1, "n_envs"),
        (5, 1, 0, "n_step"),
    ]:
        with pytest.raises(ConfigError, match=name):
            ring_rows(capacity, n_envs, n_step)


def test_a_checkpoint_whose_replay_arrays_disagree_is_refused() -> None:
    buf = ReplayBuffer(6, (1,), n_envs=2)
    fill2 = [
        (np.full((2, 1), t), np.array([0, 1]), np.ones(2), np.full((2, 1), t + 1)) for t in range(2)
    ]
    for o, a, r, o2 in fill2:
        buf.add(o, a, r, o2, np.zeros(2, bool), np.zeros(2, bool))
    arrays = buf.state_arrays()
    arrays["replay/rewards"] = arrays["replay/rewards"][:1]  # 1 row where obs has 2
    other = ReplayBuffer(6, (1,), n_envs=2)
    with pytest.raises(CheckpointError, match="replay/rewards holds 1 rows"):
        other.load_state(arrays, buf.state_dict())
    del arrays["replay/next_obs"]
    with pytest.raises(CheckpointError, match="next_obs"):
        other.load_state(arrays, buf.state_dict())
    with pytest.raises(CheckpointError, match="shape differs"):
        ReplayBuffer(8, (1,), n_envs=2).load_state(buf.state_arrays(), buf.state_dict())
