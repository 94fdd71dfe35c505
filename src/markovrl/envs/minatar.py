"""MinAtar Breakout (Young & Tian 2019, "MinAtar: An Atari-Inspired Testbed for Thorough and
Reproducible Reinforcement Learning Experiments", arXiv:1903.03176) as markovrl/MinAtar-Breakout-v0.

Breakout on a 10x10 grid, written in numpy after the original ``minatar`` package (v1.0.15):
the observation is four 0/1 channels, paddle, ball, trail (the ball's previous cell, which
gives its direction) and brick, as a ``(10, 10, 4)`` uint8 array (the original's booleans
as bytes, so replay stores one byte a cell); a brick broken gives +1 and the episode
terminates when the ball reaches the bottom row past the paddle. The action set is the
paper's full six actions (no-op, left, up, right, down, fire; only no-op, left and right
act), because the paper's results use it; ``minimal_action_set=True`` keeps the three that
act, in that order. Sticky actions (Machado et al. 2018) repeat the previous executed action
with probability ``sticky_action_prob`` (the paper's 0.1); unlike the original, the
previous action is reset to no-op by ``reset``, so an episode depends on its seed alone.
The ball starts on the left or the right at random from the env's own generator;
``reset(options={"ball_start": 0 or 1})`` fixes it (0: left, moving down-right), which is
how a test replays the original step for step. The authors' DQN ends episodes only by
termination; the registered id adds a 10,000-step time limit (far beyond the paper's
agents, whose returns stay below about 20) so that a greedy policy that keeps the ball
alive without breaking bricks cannot loop forever. The observation is not a Markov state
on its own: whether the ball struck a brick on the previous step (which decides whether
it breaks the next one it meets) is hidden, as in the original.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from markovrl.errors import ValidationError

__all__ = [
    "BREAKOUT_ACTIONS",
    "BREAKOUT_CHANNELS",
    "BREAKOUT_MAX_STEPS",
    "BREAKOUT_MINIMAL_ACTIONS",
    "MinAtarBreakoutEnv",
]

#: The six MinAtar actions, by index: no-op, left, up, right, down, fire.
BREAKOUT_ACTIONS: tuple[str, ...] = ("noop", "left", "up", "right", "down", "fire")
#: The actions that act in Breakout (no-op, left, right), as indices of the full set.
BREAKOUT_MINIMAL_ACTIONS: tuple[int, ...] = (0, 1, 3)
#: Observation channels, in order.
BREAKOUT_CHANNELS: tuple[str, ...] = ("paddle", "ball", "trail", "brick")
#: The registered id's time limit (the authors' code has none; see the module docstring).
BREAKOUT_MAX_STEPS = 10_000

_SIZE = 10
_LEFT, _RIGHT = 1, 3
# Ball directions: 0 up-left, 1 up-right, 2 down-right, 3 down-left (as in the original).
_DX = (-1, 1, 1, -1)
_DY = (-1, -1, 1, 1)
_FLIP_X = (1, 0, 3, 2)  # off a side wall
_FLIP_Y = (3, 2, 1, 0)  # off the top, a brick, or the paddle's centre
_REVERSE = (2, 3, 0, 1)  # off the paddle's edge: back the way it came
# (ball x, direction) of the two starts on row 3: the left corner moving down-right, the right
# corner moving down-left.
_STARTS = ((0, 2), (9, 3))
# rgb_array colours of paddle, ball, trail and brick; a later channel is drawn over an earlier
_COLOURS = np.array(
    [[0, 0, 0], [86, 180, 233], [240, 228, 66], [120, 120, 120], [213, 94, 0]], dtype=np.uint8
)
_PIXELS = 16  # rgb_array pixels per cell


class MinAtarBreakoutEnv(gymnasium.Env[np.ndarray, np.int64]):
    """MinAtar Breakout: bounce the ball off the paddle to break three rows of bricks.

    Args:
        sticky_action_prob: probability that the previous executed action is repeated in
            place of the chosen one (the paper's 0.1; 0 makes the game deterministic given
            the ball's start).
        minimal_action_set: three actions (no-op, left, right) instead of the full six.
        render_mode: ``None`` or ``"rgb_array"`` (a 160x160 picture of the grid).

    Example:
        >>> env = MinAtarBreakoutEnv(sticky_action_prob=0.0)
        >>> obs, _ = env.reset(seed=0, options={"ball_start": 0})
        >>> obs.shape, int(obs[..., 3].sum()), obs[9, 4, 0]
        ((10, 10, 4), 30, np.uint8(1))
        >>> obs, r, terminated, truncated, _ = env.step(0)
        >>> np.argwhere(obs[..., 1]).tolist(), np.argwhere(obs[..., 2]).tolist()
        ([[4, 1]], [[3, 0]])
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        sticky_action_prob: float = 0.1,
        minimal_action_set: bool = False,
        render_mode: str | None = None,
    ) -> None:
        try:
            p = float(sticky_action_prob)
        except (TypeError, ValueError):
            raise ValidationError(
                f"sticky_action_prob must be a probability in [0, 1]; got {sticky_action_prob!r}"
            ) from None
        if isinstance(sticky_action_prob, bool) or not 0.0 <= p <= 1.0:
            raise ValidationError(
                f"sticky_action_prob must be a probability in [0, 1]; got {sticky_action_prob!r}"
            )
        if not isinstance(minimal_action_set, bool):
            raise ValidationError(
                f"minimal_action_set must be true or false; got {minimal_action_set!r}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValidationError(f"render_mode must be 'rgb_array' or None; got {render_mode!r}")
        self.sticky_action_prob = p
        self.render_mode = render_mode
        self.action_set: tuple[int, ...] = (
            BREAKOUT_MINIMAL_ACTIONS if minimal_action_set else tuple(range(len(BREAKOUT_ACTIONS)))
        )
        self.action_space = spaces.Discrete(len(self.action_set))
        self.observation_space = spaces.Box(
            0, 1, shape=(_SIZE, _SIZE, len(BREAKOUT_CHANNELS)), dtype=np.uint8
        )
        self.bricks = np.zeros((_SIZE, _SIZE), dtype=bool)
        self._start(0)

    # ------------------------------------------------------------------ state
    def _start(self, ball_start: int) -> None:
        self.ball_x, self.ball_dir = _STARTS[ball_start]
        self.ball_y = 3
        self.last_x, self.last_y = self.ball_x, self.ball_y
        self.paddle = 4
        self.bricks[:] = False
        self.bricks[1:4, :] = True
        self.strike = False  # the ball struck a brick on the previous step
        self.terminal = False
        self.last_action = 0  # the previous executed action (full-set index), for sticky actions

    def observation(self) -> np.ndarray:
        """The four channels of the current state as a ``(10, 10, 4)`` uint8 array."""
        obs = np.zeros((_SIZE, _SIZE, len(BREAKOUT_CHANNELS)), dtype=np.uint8)
        obs[_SIZE - 1, self.paddle, 0] = 1
        obs[self.ball_y, self.ball_x, 1] = 1
        obs[self.last_y, self.last_x, 2] = 1
        obs[:, :, 3] = self.bricks
        return obs

    def _advance(self, action: int) -> float:
        """One frame of the game for a full-set action; returns the reward."""
        if action == _LEFT:
            self.paddle = max(0, self.paddle - 1)
        elif action == _RIGHT:
            self.paddle = min(_SIZE - 1, self.paddle + 1)
        x0, y0, d = self.ball_x, self.ball_y, self.ball_dir
        x, y = x0 + _DX[d], y0 + _DY[d]
        reward = 0.0
        struck = False
        if not 0 <= x < _SIZE:  # a side wall: stay in the edge column, reflect horizontally
            x = min(max(x, 0), _SIZE - 1)
            d = _FLIP_X[d]
        if y < 0:  # the top wall
            y = 0
            d = _FLIP_Y[d]
        elif self.bricks[y, x]:
            struck = True
            if not self.strike:  # a brick breaks unless the ball struck one on the last step
                reward = 1.0
                self.bricks[y, x] = False
                y = y0
                d = _FLIP_Y[d]
        elif y == _SIZE - 1:  # the paddle's row
            if not self.bricks.any():  # all bricks broken: three new rows
                self.bricks[1:4, :] = True
            if x0 == self.paddle:  # the ball came down over the paddle: straight back up
                d = _FLIP_Y[d]
                y = y0
            elif x == self.paddle:  # it meets the paddle's corner: back the way it came
                d = _REVERSE[d]
                y = y0
            else:
                self.terminal = True
        self.strike = struck
        self.last_x, self.last_y = x0, y0
        self.ball_x, self.ball_y, self.ball_dir = x, y, d
        return reward

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a game; ``options={"ball_start": 0 | 1}`` picks the ball's start (0: left)."""
        super().reset(seed=seed)
        start = None if options is None else options.get("ball_start")
        if start is None:
            start = int(self.np_random.integers(2))
        elif isinstance(start, bool) or start not in (0, 1):
            raise ValidationError(f"options['ball_start'] must be 0 or 1; got {start!r}")
        self._start(int(start))
        return self.observation(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        try:
            a = int(action)
        except (TypeError, ValueError):
            raise ValidationError(f"action must be an integer; got {action!r}") from None
        if not 0 <= a < len(self.action_set):
            raise ValidationError(
                f"action must be in 0..{len(self.action_set) - 1}; got {action!r}"
            )
        if self.terminal:  # as the original: a finished game stays finished, reward 0
            return self.observation(), 0.0, True, False, {}
        executed = self.action_set[a]
        if self.sticky_action_prob > 0.0 and self.np_random.random() < self.sticky_action_prob:
            executed = self.last_action
        self.last_action = executed
        reward = self._advance(executed)
        return self.observation(), reward, self.terminal, False, {}

    def render(self) -> Any:  # type: ignore[override]
        if self.render_mode != "rgb_array":
            return None
        obs = self.observation()
        # the last channel present in a cell colours it (channel k -> colour k + 1)
        index = np.max(obs * np.arange(1, len(BREAKOUT_CHANNELS) + 1, dtype=np.uint8), axis=2)
        img = _COLOURS[index]
        return np.ascontiguousarray(np.repeat(np.repeat(img, _PIXELS, axis=0), _PIXELS, axis=1))
