"""MinAtar Breakout (Young & Tian 2019, arXiv:1903.03176) as pure JAX functions.

The same game as ``markovrl/MinAtar-Breakout-v0`` (:mod:`markovrl.envs.minatar`, itself
checked step for step against the original ``minatar`` package), written functionally so
that acting, stepping, storing and learning can run in one compiled loop: the game is a
:class:`BreakoutState` pytree of ``jnp`` arrays, :func:`reset` draws the ball's start
(left or right) from a key, :func:`start` fixes it (0: left, as the numpy env's
``reset(options={"ball_start": 0})``), and :func:`step` plays one frame of a full-set or
minimal-set action, repeating the previous executed action with probability
``sticky_action_prob`` (Machado et al. 2018; the paper's 0.1) drawn from the step's key.
Every function is jittable and vmaps over a batch of games; a finished game stays
finished with reward 0, as in the numpy env. :func:`auto_reset_step` adds what a training
loop needs: the registered id's time limit (:data:`BREAKOUT_MAX_STEPS`) and a fresh game
after termination or truncation, while still returning the observation the step produced.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from markovrl.envs.minatar import (
    BREAKOUT_ACTIONS,
    BREAKOUT_MAX_STEPS,
    BREAKOUT_MINIMAL_ACTIONS,
)

__all__ = [
    "AutoResetStep",
    "BreakoutState",
    "auto_reset_step",
    "n_actions",
    "observation",
    "reset",
    "start",
    "step",
]

SIZE = 10
_LEFT, _RIGHT = BREAKOUT_ACTIONS.index("left"), BREAKOUT_ACTIONS.index("right")
# Ball directions: 0 up-left, 1 up-right, 2 down-right, 3 down-left (the numpy env's tables).
_DX = jnp.array([-1, 1, 1, -1], dtype=jnp.int32)
_DY = jnp.array([-1, -1, 1, 1], dtype=jnp.int32)
_FLIP_X = jnp.array([1, 0, 3, 2], dtype=jnp.int32)  # off a side wall
_FLIP_Y = jnp.array([3, 2, 1, 0], dtype=jnp.int32)  # off the top, a brick, or the paddle's centre
_REVERSE = jnp.array([2, 3, 0, 1], dtype=jnp.int32)  # off the paddle's edge
_START_X = jnp.array([0, 9], dtype=jnp.int32)  # left corner moving down-right, right down-left
_START_DIR = jnp.array([2, 3], dtype=jnp.int32)
_MINIMAL = jnp.array(BREAKOUT_MINIMAL_ACTIONS, dtype=jnp.int32)
_ROWS = jnp.arange(SIZE, dtype=jnp.int32)


class BreakoutState(NamedTuple):
    """One game of Breakout; every field a ``jnp`` array (a leading batch axis under vmap)."""

    ball_x: Any  # int32 column of the ball
    ball_y: Any  # int32 row of the ball
    ball_dir: Any  # int32 direction, 0 up-left, 1 up-right, 2 down-right, 3 down-left
    last_x: Any  # int32 column of the trail (the ball's previous cell)
    last_y: Any  # int32 row of the trail
    paddle: Any  # int32 column of the paddle (on the bottom row)
    bricks: Any  # (10, 10) bool
    strike: Any  # bool: the ball struck a brick on the previous step
    terminal: Any  # bool: the ball was lost
    last_action: Any  # int32 previous executed action (full-set index), for sticky actions
    t: Any  # int32 steps taken in this game (for the time limit)


def n_actions(minimal_action_set: bool = False) -> int:
    """6 (the paper's full set) or 3 (no-op, left, right)."""
    return len(BREAKOUT_MINIMAL_ACTIONS) if minimal_action_set else len(BREAKOUT_ACTIONS)


def start(ball_start: Any) -> BreakoutState:
    """The opening position with the ball on the left (0, moving down-right) or right (1)."""
    b = jnp.asarray(ball_start, dtype=jnp.int32)
    x = _START_X[b]
    y = jnp.int32(3)
    bricks = (_ROWS >= 1)[:, None] & (_ROWS <= 3)[:, None] & jnp.ones((SIZE, SIZE), dtype=bool)
    return BreakoutState(
        ball_x=x,
        ball_y=y,
        ball_dir=_START_DIR[b],
        last_x=x,
        last_y=y,
        paddle=jnp.int32(4),
        bricks=bricks,
        strike=jnp.bool_(False),
        terminal=jnp.bool_(False),
        last_action=jnp.int32(0),
        t=jnp.int32(0),
    )


def observation(state: BreakoutState) -> Any:
    """The channels paddle, ball, trail, brick (``BREAKOUT_CHANNELS``) as a ``(10, 10, 4)`` uint8 array."""

    def cell(y: Any, x: Any) -> Any:
        return (_ROWS == y)[:, None] & (_ROWS == x)[None, :]

    channels = (
        cell(SIZE - 1, state.paddle),
        cell(state.ball_y, state.ball_x),
        cell(state.last_y, state.last_x),
        state.bricks,
    )
    return jnp.stack(channels, axis=-1).astype(jnp.uint8)


def reset(key: Any) -> tuple[BreakoutState, Any]:
    """A new game, the ball's start a fair coin from ``key``: ``(state, observation)``."""
    state = start(jax.random.randint(key, (), 0, 2))
    return state, observation(state)


def _advance(s: BreakoutState, action: Any) -> tuple[BreakoutState, Any]:
    """One frame for a full-set action (the numpy env's ``_advance``, branch by branch)."""
    paddle = jnp.where(
        action == _LEFT,
        jnp.maximum(0, s.paddle - 1),
        jnp.where(action == _RIGHT, jnp.minimum(SIZE - 1, s.paddle + 1), s.paddle),
    )
    x0, y0, d = s.ball_x, s.ball_y, s.ball_dir
    x, y = x0 + _DX[d], y0 + _DY[d]
    wall = (x < 0) | (x >= SIZE)  # a side wall: stay in the edge column, reflect horizontally
    x = jnp.clip(x, 0, SIZE - 1)
    d = jnp.where(wall, _FLIP_X[d], d)
    top = y < 0
    yc = jnp.clip(y, 0, SIZE - 1)
    brick = ~top & s.bricks[yc, x]
    breaks = brick & ~s.strike  # a brick breaks unless the ball struck one on the last step
    bottom = ~top & ~brick & (y == SIZE - 1)
    refill = bottom & ~s.bricks.any()  # all bricks broken: three new rows
    centre = bottom & (x0 == paddle)  # the ball came down over the paddle: straight back up
    corner = bottom & ~centre & (x == paddle)  # the paddle's corner: back the way it came
    lost = bottom & ~centre & ~corner
    hit = (_ROWS[:, None] == yc) & (_ROWS[None, :] == x)
    bricks = jnp.where(breaks & hit, False, s.bricks)
    bricks = bricks | (refill & ((_ROWS >= 1) & (_ROWS <= 3))[:, None])
    d = jnp.where(top | breaks | centre, _FLIP_Y[d], jnp.where(corner, _REVERSE[d], d))
    y = jnp.where(top, 0, jnp.where(breaks | centre | corner, y0, y))
    new = s._replace(
        ball_x=x,
        ball_y=y,
        ball_dir=d,
        last_x=x0,
        last_y=y0,
        paddle=paddle,
        bricks=bricks,
        strike=brick,
        terminal=lost,
    )
    return new, breaks.astype(jnp.float32)


def step(
    state: BreakoutState,
    action: Any,
    key: Any,
    sticky_action_prob: Any = 0.1,
    minimal_action_set: bool = False,
) -> tuple[BreakoutState, Any, Any, Any]:
    """One step: ``(state, observation, reward, terminated)``.

    ``action`` indexes the full set of six (or, with ``minimal_action_set``, the three
    that act); with probability ``sticky_action_prob`` (drawn from ``key``) the previous
    executed action is repeated instead. A finished game is returned unchanged with
    reward 0 and ``terminated`` true, as the numpy env does. The action is not checked
    (a compiled function cannot raise): the numpy env is the checked interface.
    """
    a = jnp.asarray(action, dtype=jnp.int32)
    executed = _MINIMAL[a] if minimal_action_set else a
    sticky = jax.random.uniform(key) < sticky_action_prob
    executed = jnp.where(sticky, state.last_action, executed)
    new, reward = _advance(state, executed)
    new = new._replace(last_action=executed, t=state.t + 1)
    done = state.terminal
    new = jax.tree.map(lambda old, n: jnp.where(done, old, n), state, new)
    reward = jnp.where(done, 0.0, reward)
    return new, observation(new), reward, new.terminal


class AutoResetStep(NamedTuple):
    """What :func:`auto_reset_step` returns."""

    state: BreakoutState  # the game to act in next (a fresh one after the episode ended)
    obs: Any  # its observation
    reward: Any
    terminated: Any  # the ball was lost
    truncated: Any  # the time limit was reached without termination
    next_obs: Any  # the observation the step produced (the last of its episode if it ended)


def auto_reset_step(
    state: BreakoutState,
    action: Any,
    key: Any,
    sticky_action_prob: Any = 0.1,
    minimal_action_set: bool = False,
    max_steps: int = BREAKOUT_MAX_STEPS,
) -> AutoResetStep:
    """:func:`step`, then a new game (its start drawn from ``key``) when the episode ends.

    The episode ends on termination or, as the registered id's time limit, after
    ``max_steps`` steps (truncation). ``next_obs`` is what a replay memory stores as the
    transition's next state; ``obs`` is where the agent acts next.
    """
    k_step, k_reset = jax.random.split(key)
    new, next_obs, reward, terminated = step(
        state, action, k_step, sticky_action_prob, minimal_action_set
    )
    truncated = ~terminated & (new.t >= max_steps)
    fresh, fresh_obs = reset(k_reset)
    end = terminated | truncated
    new = jax.tree.map(lambda f, n: jnp.where(end, f, n), fresh, new)
    obs = jnp.where(end, fresh_obs, next_obs)
    return AutoResetStep(new, obs, reward, terminated, truncated, next_obs)
