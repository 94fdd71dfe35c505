"""markovrl's Gymnasium environments: the text's robot maze (4.3) and scalable grids (5).

``import markovrl`` registers ``markovrl/GridMaze-v0`` (the text's 5x5 maze, 100-step time
limit) and ``markovrl/Grid-v0`` (any size, 4 or 8 moves, ASCII or generated layouts,
slippery moves, index/onehot/coords/image observations). Each exports its exact model as
``env.unwrapped.mdp`` and its raw arrays as ``env.unwrapped.dynamics``;
:func:`render_grid_text` draws a layout with a policy and values. ``markovrl/MinAtar-Breakout-v0``
is MinAtar's Breakout (Young & Tian 2019), the text's DQN showcase on a 10x10 grid.
"""

from __future__ import annotations

from markovrl.envs.dynamics import GridDynamics, build_dynamics, step_dynamics
from markovrl.envs.grid import OBS_MODES, GridEnv, GridMazeEnv
from markovrl.envs.layout import ARROWS, MAZE_TEXT, MOVES_4, MOVES_8, GridLayout, render_grid_text
from markovrl.envs.minatar import MinAtarBreakoutEnv

__all__ = [
    "ARROWS",
    "ENV_IDS",
    "MAZE_TEXT",
    "MOVES_4",
    "MOVES_8",
    "OBS_MODES",
    "GridDynamics",
    "GridEnv",
    "GridLayout",
    "GridMazeEnv",
    "MinAtarBreakoutEnv",
    "build_dynamics",
    "register_envs",
    "render_grid_text",
    "step_dynamics",
]

#: The ids markovrl registers with Gymnasium.
ENV_IDS: tuple[str, ...] = (
    "markovrl/GridMaze-v0",
    "markovrl/Grid-v0",
    "markovrl/MinAtar-Breakout-v0",
)


def register_envs() -> None:
    """Register markovrl's environments with Gymnasium (idempotent)."""
    import gymnasium

    if "markovrl/GridMaze-v0" not in gymnasium.registry:
        gymnasium.register(
            id="markovrl/GridMaze-v0",
            entry_point="markovrl.envs.grid:GridMazeEnv",
            max_episode_steps=100,
        )
    if "markovrl/Grid-v0" not in gymnasium.registry:
        gymnasium.register(id="markovrl/Grid-v0", entry_point="markovrl.envs.grid:GridEnv")
    if "markovrl/MinAtar-Breakout-v0" not in gymnasium.registry:
        from markovrl.envs.minatar import BREAKOUT_MAX_STEPS

        gymnasium.register(
            id="markovrl/MinAtar-Breakout-v0",
            entry_point="markovrl.envs.minatar:MinAtarBreakoutEnv",
            max_episode_steps=BREAKOUT_MAX_STEPS,
        )
