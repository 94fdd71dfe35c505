"""MinAtar Breakout (markovrl/MinAtar-Breakout-v0) against the original ``minatar`` package.

The two draw the ball's start from different generators (the original a shared
``RandomState``, markovrl the env's ``np.random.Generator``), so each comparison resets the
original first, reads which start it drew (the ball on the left or right edge) and passes
it to markovrl's ``reset(options={"ball_start": ...})``; from there both are deterministic
(sticky actions off) and every observation, reward and termination must agree.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium
import minatar
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import markovrl  # noqa: F401  (registers the ids)
from markovrl.envs.minatar import (
    BREAKOUT_MAX_STEPS,
    BREAKOUT_MINIMAL_ACTIONS,
    MinAtarBreakoutEnv,
)
from markovrl.errors import ValidationError

ID = "markovrl/MinAtar-Breakout-v0"


def original(sticky: float = 0.0, seed: int = 0) -> Any:
    env = minatar.Environment("breakout", sticky_action_prob=sticky)
    env.seed(seed)
    return env


def reset_both(ours: MinAtarBreakoutEnv, orig: Any) -> np.ndarray:
    orig.reset()
    start = int(orig.env.ball_x == 9)  # the original's draw: 0 starts left, 1 right
    obs, _ = ours.reset(options={"ball_start": start})
    assert np.array_equal(obs, orig.state().astype(np.uint8))
    return obs


def step_both(ours: MinAtarBreakoutEnv, orig: Any, a: int) -> tuple[float, bool]:
    r_orig, term_orig = orig.act(ours.action_set[a])
    obs, r, term, trunc, _ = ours.step(a)
    assert (r, term, trunc) == (float(r_orig), bool(term_orig), False)
    assert obs.dtype == np.uint8
    assert np.array_equal(obs, orig.state().astype(np.uint8))
    return r, term


def landing_x(env: MinAtarBreakoutEnv, scratch: MinAtarBreakoutEnv) -> int:
    """Where the ball will come down to row 8, found by playing the ball on in ``scratch``."""
    for name in ("ball_x", "ball_y", "ball_dir", "last_x", "last_y", "strike", "paddle"):
        setattr(scratch, name, getattr(env, name))
    scratch.bricks[:] = env.bricks
    for _ in range(40):
        if scratch.ball_y == 8 and scratch.ball_dir in (2, 3):
            break
        scratch._advance(0)
    return scratch.ball_x


def test_registered_with_the_papers_spaces() -> None:
    env = gymnasium.make(ID)
    assert env.spec is not None and env.spec.max_episode_steps == BREAKOUT_MAX_STEPS
    u = env.unwrapped
    assert isinstance(u, MinAtarBreakoutEnv)
    assert u.sticky_action_prob == 0.1  # the paper's
    assert env.action_space == gymnasium.spaces.Discrete(6)  # the paper's full action set
    assert env.observation_space.shape == (10, 10, 4)
    assert env.observation_space.dtype == np.uint8
    minimal = gymnasium.make(ID, minimal_action_set=True).unwrapped
    assert isinstance(minimal, MinAtarBreakoutEnv)
    assert minimal.action_set == BREAKOUT_MINIMAL_ACTIONS == tuple(original().minimal_action_set())


@pytest.mark.parametrize("kwargs", [{}, {"sticky_action_prob": 0.0}, {"minimal_action_set": True}])
def test_check_env_passes_without_warnings(kwargs: dict[str, Any]) -> None:
    env = gymnasium.make(ID, render_mode="rgb_array", **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_random_actions_match_the_original_step_for_step() -> None:
    """Uniformly random actions from reset: 40 seeds x 25 games (about 11 steps each)."""
    ours = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    steps = returns = 0.0
    for seed in range(40):
        orig = original(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(25):
            reset_both(ours, orig)
            done = False
            while not done:
                r, done = step_both(ours, orig, int(rng.integers(6)))
                steps += 1
                returns += r
    assert steps > 8_000
    # the original's README: a random policy scores 0.5 a game on average
    assert 0.4 < returns / 1000 < 0.6


def test_long_games_match_the_original() -> None:
    """A paddle that chases the ball (with 5% random actions) plays long games: bricks
    break, all 30 are cleared and refilled, the ball bounces off the paddle's centre and
    corners and off every wall, and the minimal action set maps onto the full one."""
    ours = MinAtarBreakoutEnv(sticky_action_prob=0.0, minimal_action_set=True)
    scratch = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    steps = 0
    total = 0.0
    refills = 0
    for seed in range(4):
        orig = original(seed=seed)
        rng = np.random.default_rng(seed)
        reset_both(ours, orig)
        for _ in range(800):
            if rng.random() < 0.05:
                a = int(rng.integers(3))
            else:
                x = landing_x(ours, scratch)
                a = 0 if x == ours.paddle else (1 if x < ours.paddle else 2)
            before = int(ours.bricks.sum())
            r, done = step_both(ours, orig, a)
            refills += int(ours.bricks.sum()) > before
            total += r
            steps += 1
            if done:
                reset_both(ours, orig)
    assert steps == 3200
    assert refills >= 1 and total >= 100


def _set_state(ours: MinAtarBreakoutEnv, orig: Any, rng: np.random.Generator) -> None:
    """The same random game state in both: bricks anywhere in rows 0-8, ball anywhere above
    the paddle's row (also inside a brick), any direction, either strike flag."""
    bricks = rng.random((10, 10)) < rng.random()
    bricks[9] = False
    x, y, d = int(rng.integers(10)), int(rng.integers(9)), int(rng.integers(4))
    strike, paddle = bool(rng.random() < 0.5), int(rng.integers(10))
    ours.bricks[:] = bricks
    ours.ball_x, ours.ball_y, ours.ball_dir, ours.last_x, ours.last_y = x, y, d, x, y
    ours.strike, ours.paddle, ours.terminal = strike, paddle, False
    e = orig.env
    e.brick_map = bricks.astype(float)  # the original keeps its bricks as floats
    e.ball_x, e.ball_y, e.ball_dir, e.last_x, e.last_y = x, y, d, x, y
    e.strike, e.pos, e.terminal = strike, paddle, False


def test_every_branch_of_one_step_matches_from_random_states() -> None:
    """20,000 random states, one step each: walls, corners, bricks struck twice in a row
    (the second passes into the brick without breaking it), the paddle, refills."""
    ours = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    orig = original()
    rng = np.random.default_rng(7)
    for _ in range(20_000):
        _set_state(ours, orig, rng)
        a = int(rng.integers(6))
        step_both(ours, orig, a)
        e = orig.env
        assert (ours.ball_dir, ours.strike) == (e.ball_dir, e.strike)
        assert np.array_equal(ours.bricks, e.brick_map == 1)


def test_sticky_actions_always_on_match_the_original() -> None:
    """With probability 1 every action repeats the previous one, no-op from the start, in
    both: the paddle never leaves column 4 whatever is chosen."""
    ours = MinAtarBreakoutEnv(sticky_action_prob=1.0)
    orig = original(sticky=1.0, seed=3)
    ours.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(30):
        reset_both(ours, orig)
        done = False
        while not done:
            _, done = step_both(ours, orig, int(rng.integers(6)))
            assert ours.paddle == 4


def test_sticky_actions_repeat_with_the_given_probability() -> None:
    """The first action of a game repeats the no-op with probability p: "left" from column 4
    leaves the paddle in 4 with probability 0.1 (2000 games: a 4-sigma band)."""
    env = MinAtarBreakoutEnv(sticky_action_prob=0.1)
    stayed = 0
    n = 2000
    for seed in range(n):
        env.reset(seed=seed)
        env.step(1)
        stayed += env.paddle == 4
    sigma = (n * 0.1 * 0.9) ** 0.5
    assert abs(stayed - n * 0.1) < 4 * sigma


def test_ball_start_is_a_fair_coin_from_the_seed() -> None:
    env = MinAtarBreakoutEnv()
    starts = []
    for seed in range(1000):
        obs, _ = env.reset(seed=seed)
        (ball,) = np.argwhere(obs[..., 1])
        assert ball.tolist() in ([3, 0], [3, 9])
        starts.append(int(ball[1] == 9))
    assert abs(sum(starts) - 500) < 4 * (1000 * 0.25) ** 0.5
    again = [int(env.reset(seed=s)[0][3, 9, 1]) for s in range(1000)]
    assert again == starts  # reset(seed=) reproduces the game


def test_time_limit_truncates_and_a_finished_game_stays_finished() -> None:
    env = gymnasium.make(ID, sticky_action_prob=0.0, max_episode_steps=5)
    env.reset(seed=0, options={"ball_start": 0})
    results = [env.step(0)[2:4] for _ in range(5)]  # the ball lands on step 6
    assert results == [(False, False)] * 4 + [(False, True)]
    u = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    u.reset(options={"ball_start": 0})
    for _ in range(6):
        _, _, term, _, _ = u.step(0)
    assert term
    obs, r, term, trunc, _ = u.step(1)
    assert (r, term, trunc) == (0.0, True, False) and obs[9, 4, 0] == 1


def test_render_draws_each_cell() -> None:
    env = MinAtarBreakoutEnv(render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    img = env.render()
    assert img.shape == (160, 160, 3) and img.dtype == np.uint8
    cells = img[::16, ::16]
    assert (cells.any(axis=2) == obs.any(axis=2)).all()
    assert MinAtarBreakoutEnv().render() is None


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"sticky_action_prob": 1.5}, "sticky_action_prob"),
        ({"sticky_action_prob": "often"}, "sticky_action_prob"),
        ({"minimal_action_set": "yes"}, "minimal_action_set"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, Any], word: str) -> None:
    with pytest.raises(ValidationError, match=word):
        MinAtarBreakoutEnv(**kwargs)


def test_bad_actions_and_starts_are_named() -> None:
    env = MinAtarBreakoutEnv(minimal_action_set=True)
    env.reset(seed=0)
    with pytest.raises(ValidationError, match=r"action must be in 0\.\.2"):
        env.step(3)
    with pytest.raises(ValidationError, match="ball_start"):
        env.reset(options={"ball_start": 2})


def test_an_episode_replays_from_its_generator_state() -> None:
    """All randomness (the ball's start, sticky actions) comes from ``env.np_random``: an
    episode started from a saved generator state replays exactly (how DQN resumes a run)."""
    env = gymnasium.make(ID)
    env.reset(seed=5)
    for _ in range(3):
        env.reset()
    state = env.unwrapped.np_random.bit_generator.state
    actions = np.random.default_rng(1).integers(6, size=400).tolist()

    def play() -> list[Any]:
        """20 games from the current generator state, resets drawing from it."""
        out = [env.reset()[0]]
        games = 0
        for a in actions:
            obs, r, term, trunc, _ = env.step(a)
            out.append((obs, r, term))
            if term or trunc:
                games += 1
                if games == 20:
                    break
                env.reset()
        assert games == 20
        return out

    first = play()
    env.reset(seed=0)
    env.unwrapped.np_random.bit_generator.state = state
    again = play()
    assert len(first) == len(again) > 1
    assert np.array_equal(first[0], again[0])
    for (o1, r1, t1), (o2, r2, t2) in zip(first[1:], again[1:], strict=True):
        assert np.array_equal(o1, o2) and (r1, t1) == (r2, t2)
