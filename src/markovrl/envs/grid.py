"""The text's robot maze (section 4.3) and its scalable extension (section 5) as Gymnasium envs.

:class:`GridEnv` is a grid world whose every step is read from its own exact model, so
``env.unwrapped.mdp`` (a :class:`~markovrl.mdp.TabularMDP`) is, by construction, what
``step`` does. Two registered ids use it:

``markovrl/GridMaze-v0``
    The text's 5x5 maze: start 0 at (0, 0), bombs at 6, 8, 16, 19, 22, goal 24; states
    row-major (``state = 5 * row + col``). Actions 0 up, 1 down, 2 left, 3 right: the text
    numbers them 1-4 in its first Q-table and 0-3 afterwards ("right (3)"); markovrl uses
    0-3. Rewards: +1 for a step onto a free cell (or the start), -100 onto a bomb
    (terminal), +1000 onto the goal (terminal), and -1 for bumping into the border
    (the state stays). The goal reward must beat wandering: at gamma 0.99 collecting +1 a
    step forever is worth up to 1 / (1 - gamma) = 100, so a goal worth +100 would not make
    reaching it clearly better; +1000 does, for every gamma up to 0.99. A time limit of
    100 steps truncates (not terminates) an episode. The text's first episode holds
    exactly: from 0, right (3) gives +1 into 1; from 1, down (1) hits the bomb in 6 for
    -100 and the episode ends.

``markovrl/Grid-v0``
    Any size from 2x2 up (1000x1000 is the text's example), ``moves=4`` or ``moves=8``
    (8 adds the diagonals; action order up, down, left, right, up-right, down-right,
    down-left, up-left); a layout from an ASCII map (``S . B G #``, ``#`` a wall that keeps
    the state like the border) or generated from ``layout_seed`` with ``bomb_density`` and
    ``wall_density`` (the goal always reachable); ``slippery=p`` (intended move with
    ``1 - p``, each other move with ``p / (A - 1)``); observations ``"index"``
    (Discrete(S)), ``"onehot"``, ``"coords"`` (row and column scaled to [0, 1]) or
    ``"image"`` (a small uint8 picture for the CNN path).

Randomness: ``step`` draws one ``self.np_random.random()`` only when the transition has
more than one possible next state (never when ``slippery=0``), inverted through the row's
cumulative probabilities exactly as :meth:`markovrl.mdp.TabularMDP.step` does, so a
compiled learner stepping ``env.unwrapped.dynamics`` with the same generator replays the
environment exactly. ``info`` always carries ``"is_success"`` (the goal was reached) and
``"state"`` (the state index, whatever the observation mode).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from markovrl.envs.dynamics import GridDynamics, build_dynamics, move_targets
from markovrl.envs.layout import GOAL, MAZE_TEXT, GridLayout, render_grid_text
from markovrl.errors import ValidationError

__all__ = ["OBS_MODES", "GridEnv", "GridMazeEnv"]

ObsMode = Literal["index", "onehot", "coords", "image"]
OBS_MODES: tuple[str, ...] = ("index", "onehot", "coords", "image")

# Colours of the picture observations and of rgb_array rendering.
_RGB = np.array(
    [
        [255, 255, 255],  # free
        [200, 220, 255],  # start
        [64, 64, 64],  # wall
        [220, 40, 40],  # bomb
        [40, 180, 40],  # goal
    ],
    dtype=np.uint8,
)
_AGENT_RGB = np.array([30, 60, 220], dtype=np.uint8)
_GRAY = np.array([255, 230, 0, 90, 160], dtype=np.uint8)
_AGENT_GRAY = np.uint8(40)


def _check_reachable(layout: GridLayout, moves: int) -> None:
    """Raise if no goal can be reached from the start without crossing a bomb."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order

    T = move_targets(layout, moves)
    S = layout.n_states
    graph = sp.csr_matrix(
        (np.ones(T.size, dtype=np.int8), T.reshape(-1), np.arange(0, T.size + 1, moves)),
        shape=(S, S),
    )
    reached = breadth_first_order(graph, layout.start, directed=True, return_predecessors=False)
    if not np.any(layout.cells.ravel()[reached] == GOAL):
        raise ValidationError(
            "layout: no goal 'G' is reachable from the start 'S' with "
            f"moves={moves} (bombs end the episode and walls block); open a path"
        )


class GridEnv(gymnasium.Env[Any, np.int64]):
    """A grid world with bombs, walls and goals whose exact model is ``self.mdp``.

    Args:
        layout: an ASCII map (a string with one row per line, or a list of row strings)
            of ``S . B G #``, or a :class:`GridLayout`. Leave out to generate one.
        size: rows and columns of a generated layout (an int for a square grid, or
            ``(rows, cols)``), at least 2. Default 10 when ``layout`` is not given.
        moves: 4 (up, down, left, right) or 8 (plus up-right, down-right, down-left,
            up-left).
        slippery: probability ``p`` in [0, 1] that the intended move is replaced by one of
            the other moves, uniformly.
        obs: ``"index"``, ``"onehot"``, ``"coords"`` or ``"image"``.
        bomb_density, wall_density, layout_seed: how a layout is generated.
        step_reward, bomb_reward, goal_reward, bump_reward: rewards for a step onto a free
            cell, onto a bomb, onto a goal, and into a wall or the border.
        gamma: the discount of :attr:`mdp` (default 0.99; :meth:`model` gives another).
        max_steps: truncate an episode after this many steps; ``"auto"`` (the default)
            means ``max(100, 4 * (rows + cols))``, ``None`` no limit (``GridMaze-v0``
            uses Gymnasium's ``TimeLimit`` of 100 steps instead).
        render_mode: ``"ansi"`` (text) or ``"rgb_array"`` (a picture).
        image_scale: pixels per cell of ``"image"`` observations.
        image_channels: 3 (RGB) or 1 (gray) for ``"image"`` observations.

    Attributes:
        layout: the :class:`GridLayout`.
        dynamics: the :class:`~markovrl.envs.dynamics.GridDynamics` arrays ``step`` reads.
        mdp: the :class:`~markovrl.mdp.TabularMDP` at ``gamma`` (built on first use).
        state: the current state index.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        layout: str | Sequence[str] | GridLayout | None = None,
        size: int | Sequence[int] | None = None,
        moves: int = 4,
        slippery: float = 0.0,
        obs: ObsMode = "index",
        bomb_density: float = 0.1,
        wall_density: float = 0.1,
        layout_seed: int = 0,
        step_reward: float = 1.0,
        bomb_reward: float = -100.0,
        goal_reward: float = 1000.0,
        bump_reward: float = -1.0,
        gamma: float = 0.99,
        max_steps: int | Literal["auto"] | None = "auto",
        render_mode: str | None = None,
        image_scale: int = 1,
        image_channels: int = 3,
    ) -> None:
        if isinstance(moves, bool) or moves not in (4, 8):
            raise ValidationError(f"moves must be 4 or 8; got {moves!r}")
        try:
            p = float(slippery)
        except (TypeError, ValueError):
            raise ValidationError(
                f"slippery must be a probability in [0, 1]; got {slippery!r}"
            ) from None
        if not np.isfinite(p) or p < 0.0 or p > 1.0:
            raise ValidationError(f"slippery must be a probability in [0, 1]; got {slippery!r}")
        if obs not in OBS_MODES:
            raise ValidationError(
                f"obs must be one of {', '.join(repr(m) for m in OBS_MODES)}; got {obs!r}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValidationError(
                f"render_mode must be 'ansi', 'rgb_array' or None; got {render_mode!r}"
            )
        if image_channels not in (1, 3):
            raise ValidationError(f"image_channels must be 1 or 3; got {image_channels!r}")
        if isinstance(image_scale, bool) or not isinstance(image_scale, int) or image_scale < 1:
            raise ValidationError(f"image_scale must be a positive integer; got {image_scale!r}")
        for name, val in (
            ("step_reward", step_reward),
            ("bomb_reward", bomb_reward),
            ("goal_reward", goal_reward),
            ("bump_reward", bump_reward),
        ):
            if not isinstance(val, (int, float)) or not np.isfinite(val):
                raise ValidationError(f"{name} must be a finite number; got {val!r}")
        g = float(gamma)
        if not np.isfinite(g) or g < 0.0 or g > 1.0:
            raise ValidationError(f"gamma must be in [0, 1]; got {gamma!r}")

        generated = layout is None
        if layout is None:
            lay = GridLayout.generate(
                10 if size is None else size, bomb_density, wall_density, seed=layout_seed
            )
        else:
            if size is not None:
                raise ValidationError(
                    "give either layout (an ASCII map) or size (a generated grid), not both"
                )
            lay = layout if isinstance(layout, GridLayout) else GridLayout.from_ascii(layout)
        if not generated:
            _check_reachable(lay, moves)

        self.layout: GridLayout = lay
        self.moves = int(moves)
        self.slippery = p
        self.obs_mode: str = obs
        self.gamma = g
        self.rewards = {
            "step": float(step_reward),
            "bomb": float(bomb_reward),
            "goal": float(goal_reward),
            "bump": float(bump_reward),
        }
        self.render_mode = render_mode
        self.image_scale = int(image_scale)
        self.image_channels = int(image_channels)
        H, W = lay.shape
        if max_steps == "auto":
            self.max_steps: int | None = max(100, 4 * (H + W))
        elif max_steps is None:
            self.max_steps = None
        elif isinstance(max_steps, int) and not isinstance(max_steps, bool) and max_steps >= 1:
            self.max_steps = max_steps
        else:
            raise ValidationError(
                f"max_steps must be a positive integer, 'auto' or None; got {max_steps!r}"
            )

        self.dynamics: GridDynamics = build_dynamics(
            lay, moves, p, step_reward, bomb_reward, goal_reward, bump_reward
        )
        self._mdp: Any = None
        self._goal = lay.cells.ravel() == GOAL
        S = lay.n_states
        self.action_space = spaces.Discrete(self.moves)
        self.observation_space: spaces.Space[Any]
        if obs == "index":
            self.observation_space = spaces.Discrete(S)
        elif obs == "onehot":
            self.observation_space = spaces.Box(0.0, 1.0, shape=(S,), dtype=np.float32)
        elif obs == "coords":
            self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        else:
            shape = (H * self.image_scale, W * self.image_scale, self.image_channels)
            self.observation_space = spaces.Box(0, 255, shape=shape, dtype=np.uint8)
            self._background = self._picture(self.image_scale, self.image_channels)
        self.state: int = lay.start
        self._steps = 0

    # ------------------------------------------------------------------ the model
    @property
    def mdp(self) -> Any:
        """The exact :class:`~markovrl.mdp.TabularMDP` (at ``self.gamma``) of this env."""
        if self._mdp is None:
            self._mdp = self.dynamics.to_mdp(self.gamma)
        return self._mdp

    def model(self, gamma: float | None = None) -> Any:
        """The exact model with discount ``gamma`` (default ``self.gamma``)."""
        if gamma is None or float(gamma) == self.gamma:
            return self.mdp
        return self.dynamics.to_mdp(float(gamma))

    # ------------------------------------------------------------------ observations
    def observation(self, state: int) -> Any:
        """The observation of a state index in this env's observation mode."""
        s = int(state)
        if self.obs_mode == "index":
            return s
        if self.obs_mode == "onehot":
            o = np.zeros(self.layout.n_states, dtype=np.float32)
            o[s] = 1.0
            return o
        if self.obs_mode == "coords":
            r, c = divmod(s, self.layout.cols)
            return np.array(
                [r / (self.layout.rows - 1), c / (self.layout.cols - 1)], dtype=np.float32
            )
        img = self._background.copy()
        r, c = divmod(s, self.layout.cols)
        k = self.image_scale
        img[r * k : (r + 1) * k, c * k : (c + 1) * k] = (
            _AGENT_RGB if self.image_channels == 3 else _AGENT_GRAY
        )
        return img

    def observations(self, states: Any = None) -> np.ndarray:
        """Observations of many states at once (default: every state), stacked."""
        s = np.arange(self.layout.n_states) if states is None else np.asarray(states).ravel()
        if self.obs_mode == "index":
            return s.astype(np.int64)
        if self.obs_mode == "onehot":
            out = np.zeros((s.size, self.layout.n_states), dtype=np.float32)
            out[np.arange(s.size), s] = 1.0
            return out
        if self.obs_mode == "coords":
            r, c = np.divmod(s, self.layout.cols)
            return np.stack(
                [r / (self.layout.rows - 1), c / (self.layout.cols - 1)], axis=1
            ).astype(np.float32)
        return np.stack([self.observation(int(x)) for x in s])

    def _picture(self, scale: int, channels: int) -> np.ndarray:
        cells = self.layout.cells
        img = _RGB[cells] if channels == 3 else _GRAY[cells][:, :, None]
        if scale > 1:
            img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
        return np.ascontiguousarray(img)

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self.state = self.layout.start
        self._steps = 0
        return self.observation(self.state), {"state": self.state, "is_success": False}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < self.moves:
            raise ValidationError(f"action must be in 0..{self.moves - 1}; got {action!r}")
        dyn = self.dynamics
        row = self.state * self.moves + a
        if dyn.deterministic:
            k = row
        else:
            lo = int(dyn.indptr[row])
            hi = int(dyn.indptr[row + 1])
            k = lo
            if hi - lo > 1:  # draw exactly as TabularMDP.step does
                cum = dyn.cumprobs[lo:hi]
                u = self.np_random.random() * cum[-1]
                k = lo + min(int(np.searchsorted(cum, u, side="right")), hi - lo - 1)
        s2 = int(dyn.indices[k])
        reward = float(dyn.rewards[k])
        terminated = bool(dyn.terminal[s2])
        self.state = s2
        self._steps += 1
        truncated = not terminated and self.max_steps is not None and self._steps >= self.max_steps
        info = {"state": s2, "is_success": bool(self._goal[s2])}
        return self.observation(s2), reward, terminated, truncated, info

    def render(self) -> Any:  # type: ignore[override]
        if self.render_mode == "ansi":
            return render_grid_text(self.layout, agent=self.state)
        if self.render_mode == "rgb_array":
            H, W = self.layout.shape
            k = max(1, min(32, 512 // max(H, W)))
            img = self._picture(k, 3)
            r, c = divmod(self.state, W)
            img[r * k : (r + 1) * k, c * k : (c + 1) * k] = _AGENT_RGB
            return img
        return None

    def render_policy(
        self, policy: Any = None, values: Any = None, value_format: str = ".1f"
    ) -> str:
        """This grid as text with a policy as arrows and/or a value function.

        ``policy`` is the action of each state ``(S,)`` or ``pi[s, a]`` / ``Q[s, a]``
        ``(S, A)`` (its argmax is drawn); see :func:`~markovrl.envs.render_grid_text`.
        """
        return render_grid_text(self.layout, policy, values, value_format=value_format)

    def __repr__(self) -> str:
        return (
            f"GridEnv({self.layout.rows}x{self.layout.cols}, moves={self.moves}, "
            f"slippery={self.slippery}, obs={self.obs_mode!r})"
        )


class GridMazeEnv(GridEnv):
    """The text's 5x5 robot maze (section 4.3); see the module docstring for its rules.

    Keyword arguments are those of :class:`GridEnv` (``layout`` defaults to the text's
    maze, ``max_steps`` to None: the registered id truncates at 100 steps with
    Gymnasium's ``TimeLimit``).
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("layout", MAZE_TEXT)
        kwargs.setdefault("max_steps", None)
        super().__init__(**kwargs)
