"""The JAX MinAtar Breakout (envs/minatar_jax.py) against the numpy env, step for step.

The numpy env (markovrl/MinAtar-Breakout-v0) is itself checked against the original
``minatar`` package in tests/test_envs_minatar.py. Here the JAX games are played in one
compiled ``lax.scan`` (sticky actions off, so the only randomness is each game's start),
and the numpy env replays the same actions, each of its games started where the JAX game
started (``reset(options={"ball_start": ...})``); every observation, reward and
termination must agree exactly.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from markovrl.envs import minatar_jax as mj
from markovrl.envs.minatar import MinAtarBreakoutEnv


def ball_start(obs: np.ndarray) -> int:
    """0 if a fresh game's ball is in the left corner, 1 if in the right."""
    assert obs[3, 0, 1] + obs[3, 9, 1] == 1
    return int(obs[3, 9, 1])


@functools.partial(jax.jit, static_argnames=("n", "minimal"))
def play(key: Any, actions: Any, n: int, minimal: bool = False) -> Any:
    """``n`` steps of :func:`mj.auto_reset_step` from a reset, sticky actions off."""
    k0, k = jax.random.split(key)
    state, obs0 = mj.reset(k0)

    def body(state: Any, xs: Any) -> Any:
        a, key = xs
        out = mj.auto_reset_step(state, a, key, 0.0, minimal, max_steps=10**9)
        return out.state, (out.obs, out.next_obs, out.reward, out.terminated, out.truncated)

    _, ys = jax.lax.scan(body, state, (actions, jax.random.split(k, n)))
    return obs0, ys


def replay_in_numpy(minimal: bool, obs0: Any, ys: Any, actions: np.ndarray) -> tuple[int, float]:
    """Step the numpy env through ``actions``, asserting each step equals the JAX one."""
    obs, next_obs, rewards, terms, truncs = (np.asarray(y) for y in ys)
    obs0 = np.asarray(obs0)
    env = MinAtarBreakoutEnv(sticky_action_prob=0.0, minimal_action_set=minimal)
    o, _ = env.reset(options={"ball_start": ball_start(obs0)})
    assert np.array_equal(o, obs0)
    games = 0
    for t, a in enumerate(actions):
        o, r, term, trunc, _ = env.step(int(a))
        assert np.array_equal(o, next_obs[t]), t
        assert (r, term, trunc) == (float(rewards[t]), bool(terms[t]), bool(truncs[t])), t
        if term:
            games += 1
            o, _ = env.reset(options={"ball_start": ball_start(obs[t])})
        assert np.array_equal(o, obs[t]), t
    return games, float(rewards.sum())


def test_random_actions_match_the_numpy_env_step_for_step() -> None:
    """5 seeds x 3,000 uniformly random actions of the full set (about 270 games each)."""
    n = 3_000
    games = 0
    total = 0.0
    for seed in range(5):
        actions = np.random.default_rng(seed).integers(6, size=n)
        obs0, ys = play(jax.random.key(seed), jnp.asarray(actions), n)
        g, r = replay_in_numpy(False, obs0, ys, actions)
        games += g
        total += r
    assert games > 1_000
    # the original's README: a random policy scores 0.5 a game on average
    assert 0.4 < total / games < 0.6


def test_minimal_action_set_matches_the_numpy_env() -> None:
    n = 2_000
    actions = np.random.default_rng(11).integers(3, size=n)
    obs0, ys = play(jax.random.key(11), jnp.asarray(actions), n, minimal=True)
    games, _ = replay_in_numpy(True, obs0, ys, actions)
    assert games > 100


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


def test_long_games_clear_and_refill_the_bricks_as_the_numpy_env() -> None:
    """A paddle that chases the ball (5% random actions): all 30 bricks are broken and
    refilled, and the ball meets the paddle's centre and corners, in both alike."""
    env = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    scratch = MinAtarBreakoutEnv(sticky_action_prob=0.0)
    step = jax.jit(mj.step)
    key = jax.random.key(0)
    rng = np.random.default_rng(0)
    refills = 0
    total = 0.0
    for game in range(3):
        o, _ = env.reset(options={"ball_start": game % 2})
        state = mj.start(game % 2)
        for _ in range(600):
            if rng.random() < 0.05:
                a = int(rng.integers(6))
            else:
                x = landing_x(env, scratch)
                a = 0 if x == env.paddle else (1 if x < env.paddle else 3)
            before = int(env.bricks.sum())
            o, r, term, _, _ = env.step(a)
            state, jo, jr, jterm = step(state, a, key, 0.0)
            assert np.array_equal(o, np.asarray(jo))
            assert (r, term) == (float(jr), bool(jterm))
            assert np.array_equal(env.bricks, np.asarray(state.bricks))
            assert (env.ball_dir, env.strike) == (int(state.ball_dir), bool(state.strike))
            refills += int(env.bricks.sum()) > before
            total += r
            if term:
                break
    assert refills >= 1 and total >= 60


def test_every_branch_of_one_step_matches_from_random_states() -> None:
    """20,000 random states (bricks anywhere in rows 0-8, also none, the ball anywhere above
    the paddle's row, any direction, either strike flag), one vmapped step each: walls,
    corners, bricks struck twice in a row, the paddle, refills."""
    rng = np.random.default_rng(7)
    n = 20_000
    envs = []
    fields: dict[str, list[Any]] = {f: [] for f in mj.BreakoutState._fields}
    actions = rng.integers(6, size=n)
    for _ in range(n):
        bricks = rng.random((10, 10)) < rng.random() ** 2  # often few or none: refills
        bricks[9] = False
        x, y, d = int(rng.integers(10)), int(rng.integers(9)), int(rng.integers(4))
        strike, paddle = bool(rng.random() < 0.5), int(rng.integers(10))
        env = MinAtarBreakoutEnv(sticky_action_prob=0.0)
        env.bricks[:] = bricks
        env.ball_x, env.ball_dir, env.last_x, env.ball_y, env.last_y = x, d, x, y, y
        env.strike, env.paddle, env.terminal = strike, paddle, False
        envs.append(env)
        values: dict[str, Any] = {"ball_x": x, "ball_y": y, "ball_dir": d, "last_x": x, "last_y": y}
        values |= {"paddle": paddle, "bricks": bricks, "strike": strike, "terminal": False}
        values |= {"last_action": 0, "t": 0}
        for f in fields:
            fields[f].append(values[f])
    state = mj.BreakoutState(
        **{
            f: jnp.asarray(
                np.array(v), dtype=bool if f in ("bricks", "strike", "terminal") else jnp.int32
            )
            for f, v in fields.items()
        }
    )
    keys = jax.random.split(jax.random.key(0), n)
    new, obs, rew, term = jax.jit(jax.vmap(lambda s, a, k: mj.step(s, a, k, 0.0)))(
        state, jnp.asarray(actions), keys
    )
    obs, rew, term = np.asarray(obs), np.asarray(rew), np.asarray(term)
    bricks, dirs, strikes = (np.asarray(v) for v in (new.bricks, new.ball_dir, new.strike))
    refills = 0
    for i, env in enumerate(envs):
        empty = not env.bricks.any()
        o, r, t, _, _ = env.step(int(actions[i]))
        assert np.array_equal(o, obs[i]), i
        assert (r, t) == (float(rew[i]), bool(term[i])), i
        assert np.array_equal(env.bricks, bricks[i]) and env.strike == strikes[i], i
        assert env.ball_dir == dirs[i], i
        refills += int(empty and env.bricks.any())
    assert refills > 10


def test_a_finished_game_stays_finished() -> None:
    state = mj.start(0)
    for _ in range(6):  # the ball lands beside the paddle on step 6 (tests/test_envs_minatar.py)
        state, obs, _, term = mj.step(state, 0, jax.random.key(0), 0.0)
    assert bool(term) and int(state.t) == 6
    after, obs2, r2, term2 = mj.step(state, 1, jax.random.key(0), 0.0)
    assert bool(term2) and float(r2) == 0.0 and np.array_equal(np.asarray(obs), np.asarray(obs2))
    assert int(after.paddle) == 4 and int(after.t) == 6


def test_auto_reset_truncates_at_the_time_limit() -> None:
    """``max_steps=5``: the ball lands on step 6, so step 5 truncates and a new game starts."""
    state = mj.start(0)
    outs = []
    for i in range(5):
        out = mj.auto_reset_step(state, 0, jax.random.key(i), 0.0, max_steps=5)
        outs.append((bool(out.terminated), bool(out.truncated)))
        state = out.state
    assert outs == [(False, False)] * 4 + [(False, True)]
    assert int(state.t) == 0 and np.array_equal(
        np.asarray(out.obs), np.asarray(mj.observation(state))
    )
    assert not np.array_equal(np.asarray(out.next_obs), np.asarray(out.obs))


def test_sticky_actions_repeat_with_the_given_probability() -> None:
    """The first action of a game repeats the no-op with probability p: "left" from column 4
    leaves the paddle in 4 with probability 0.1 (20,000 games: a 4-sigma band); with p = 1
    the paddle never moves; the start is a fair coin."""
    n = 20_000
    keys = jax.random.split(jax.random.key(3), n)

    @jax.jit
    @jax.vmap
    def first(key: Any) -> Any:
        k0, k1 = jax.random.split(key)
        state, obs = mj.reset(k0)
        s1 = mj.step(state, 1, k1, 0.1)[0]
        s2 = mj.step(state, 1, k1, 1.0)[0]
        return obs[3, 9, 1], s1.paddle, s2.paddle

    right, paddle, never = (np.asarray(v) for v in first(keys))
    sigma = (n * 0.1 * 0.9) ** 0.5
    assert abs(int((paddle == 4).sum()) - n * 0.1) < 4 * sigma
    assert set(paddle.tolist()) == {3, 4} and (never == 4).all()
    assert abs(int(right.sum()) - n / 2) < 4 * (n * 0.25) ** 0.5


def test_jit_and_vmap_equal_the_unbatched_call() -> None:
    """Three games of 20 steps with sticky actions p = 0.5 (so the keys matter): the
    vmapped, jitted scan equals the plain Python loop of unjitted calls."""
    n_games, n = 3, 20
    actions = np.random.default_rng(1).integers(6, size=(n_games, n))
    keys = jax.random.split(jax.random.key(5), (n_games, n))
    starts = jax.random.split(jax.random.key(6), n_games)

    def game(k0: Any, acts: Any, ks: Any) -> Any:
        state, _ = mj.reset(k0)

        def body(s: Any, xs: Any) -> Any:
            out = mj.auto_reset_step(s, xs[0], xs[1], 0.5)
            return out.state, (out.obs, out.reward, out.terminated)

        return jax.lax.scan(body, state, (acts, ks))[1]

    batched = jax.jit(jax.vmap(game))(starts, jnp.asarray(actions), keys)
    for g in range(n_games):
        state, _ = mj.reset(starts[g])
        for t in range(n):
            out = mj.auto_reset_step(state, int(actions[g, t]), keys[g, t], 0.5)
            state = out.state
            assert np.array_equal(np.asarray(out.obs), np.asarray(batched[0][g, t]))
            assert float(out.reward) == float(batched[1][g, t])
            assert bool(out.terminated) == bool(batched[2][g, t])
    assert mj.n_actions() == 6 and mj.n_actions(True) == 3
