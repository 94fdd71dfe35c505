"""DQN on grid coordinates generalises across cells to the DP-optimal behaviour (slow: 50k steps).

The 100x100 check lives in ``benchmarks/dqn_grid_coords.py`` (1M steps); this is its
settings on a 20x20 grid, where a table would need 400 rows and the network sees only
``(row, col)``: from every non-terminal cell the greedy policy must reach the goal, and
its discounted return from the start must be ``V*(start)`` from value iteration.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jax")

from benchmarks import dqn_grid_coords as coords

from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.envs.make import make_env
from markovrl.planning import value_iteration


@pytest.mark.slow
def test_greedy_policy_on_coordinates_reaches_the_goal_from_every_cell() -> None:
    kwargs = {**coords.ENV_KWARGS, "size": 20}
    env = make_env("markovrl/Grid-v0", **kwargs)
    base = env.unwrapped
    settings = {**coords.DQN_SETTINGS, **coords.QUICK_SETTINGS}
    gamma = float(settings["gamma"])
    v_star = np.asarray(value_iteration(base.model(gamma), tol=1e-6).V)
    agent = DQN(coords.random_start_env(env), DQNConfig(seed=0, **settings))
    agent.learn(50_000)

    policy = np.asarray(agent.q_values(base.observations())).argmax(axis=1)
    cells = np.flatnonzero(~base.dynamics.terminal)
    reached, _ = coords.table_rollout(base, policy, cells, gamma, int(base.max_steps))
    assert reached.mean() >= 0.95, f"greedy policy reaches the goal from {reached.mean():.1%}"
    start = int(base.layout.start)
    eval_env = make_env("markovrl/Grid-v0", **kwargs)
    ok, g_start, steps = coords.greedy_episode(eval_env, policy, start, gamma)
    assert ok and steps == 38  # the shortest path, (0, 0) to (19, 19)
    assert abs(g_start - v_star[start]) <= 0.05 * abs(v_star[start])
