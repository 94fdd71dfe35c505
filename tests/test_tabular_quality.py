"""Tabular control learns what dynamic programming says is optimal (text 2.3 and 4), over seeds."""

from __future__ import annotations

import numpy as np
import pytest

from markovrl.config import config_from_mapping, load_preset
from markovrl.envs.make import make_env
from markovrl.mdp import TabularMDP
from markovrl.planning import value_iteration
from markovrl.policies import deterministic
from markovrl.tabular import (
    SARSA,
    DoubleQLearning,
    ExpectedSARSA,
    MonteCarloControl,
    QLearning,
    TabularConfig,
)


def _maze_truth():
    mdp = make_env("markovrl/GridMaze-v0").unwrapped.model(0.9)
    q = value_iteration(mdp, tol=1e-9).Q
    optimal = np.isclose(q, q.max(axis=1, keepdims=True), atol=1e-6)  # every optimal action
    return mdp, q, optimal


def _greedy_path(mdp, actions, start=0, limit=50):
    s, path = start, []
    while not mdp.terminal[s] and len(path) < limit:
        path.append(s)
        nxt, _, _ = mdp.next_state_distribution(s, int(actions[s]))
        s = int(nxt[0])
    return path, s


def _optimal_on_paths(mdp, q_star, optimal, actions):
    """The learned greedy policy takes a DP-optimal action in every state the DP-optimal
    policy visits from the start, and in every state it visits itself, and reaches the goal."""
    dp_path, _ = _greedy_path(mdp, q_star.argmax(axis=1))
    own_path, end = _greedy_path(mdp, actions)
    return (
        end == 24
        and all(optimal[s, actions[s]] for s in dp_path)
        and all(optimal[s, actions[s]] for s in own_path)
    )


def test_q_learning_finds_the_optimal_maze_policy_for_9_of_10_seeds():
    """Budget: 10,000 episodes at alpha 0.5, gamma 0.9 (the text's), epsilon 0.3."""
    mdp, q_star, optimal = _maze_truth()
    wins = 0
    for seed in range(10):
        agent = QLearning(
            make_env("markovrl/GridMaze-v0"),
            TabularConfig(alpha=0.5, gamma=0.9, epsilon=0.3, seed=seed),
        )
        agent.learn(episodes=10_000)
        wins += _optimal_on_paths(mdp, q_star, optimal, agent.greedy_actions())
    assert wins >= 9


@pytest.mark.parametrize(
    "cls", [SARSA, ExpectedSARSA, MonteCarloControl, DoubleQLearning], ids=lambda c: c.name
)
def test_other_learners_reach_the_optimal_maze_policy_with_the_preset(cls):
    """The gridmaze preset's settings; on-policy methods decay epsilon to 0 so that the
    policy they evaluate becomes the greedy one."""
    mdp, q_star, optimal = _maze_truth()
    table = load_preset(cls.name, "gridmaze")
    table.pop("__env__")
    episodes = table.pop("__run__")["episodes"]
    wins = 0
    for seed in range(5):
        cfg = config_from_mapping(cls.Config, {**table, "seed": seed})
        agent = cls(make_env("markovrl/GridMaze-v0"), cfg)
        agent.learn(episodes=episodes)
        wins += _optimal_on_paths(mdp, q_star, optimal, agent.greedy_actions())
    assert wins >= 4


def _reach_probability(mdp: TabularMDP, actions: np.ndarray, goal: int, sweeps: int = 5000):
    """P(reach the goal eventually from the start) under ``actions``, exactly through the model."""
    P_pi = mdp.P_pi(deterministic(actions, mdp.n_actions)).tocsr()
    target = np.zeros(mdp.n_states)
    target[goal] = 1.0
    x = np.zeros(mdp.n_states)
    for _ in range(sweeps):
        x = np.where(mdp.terminal, target, P_pi @ x)
    return float(mdp.initial @ x)


@pytest.mark.slow
def test_q_learning_on_slippery_frozenlake_8x8_is_within_5_points_of_optimal():
    env = make_env("FrozenLake-v1", map_name="8x8", is_slippery=True)
    gamma = 0.999
    mdp = TabularMDP.from_gymnasium(env, gamma=gamma)
    best = _reach_probability(mdp, value_iteration(mdp, tol=1e-8).actions, goal=63)
    assert best > 0.95
    cfg = dict(
        alpha=0.2, alpha_schedule="linear", alpha_end=0.01, alpha_duration=300_000,
        gamma=gamma, epsilon=1.0, epsilon_schedule="linear", epsilon_end=0.05,
        epsilon_duration=200_000,
    )  # fmt: skip
    for seed in range(3):
        agent = QLearning(
            make_env("FrozenLake-v1", map_name="8x8", is_slippery=True),
            TabularConfig(seed=seed, **cfg),
        )
        assert agent.backend == "compiled"
        agent.learn(episodes=300_000)
        learned = _reach_probability(mdp, agent.greedy_actions(), goal=63)
        assert learned >= best - 0.05, (seed, learned, best)
