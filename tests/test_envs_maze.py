"""The text's robot maze (section 4.3) as markovrl/GridMaze-v0: layout, first episode, DP optimum."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import markovrl
from markovrl.bellman import bellman_optimality_v, q_backup
from markovrl.envs import GridMazeEnv, register_envs
from markovrl.mdp import TabularMDP


def make() -> GridMazeEnv:
    env = gymnasium.make("markovrl/GridMaze-v0")
    u = env.unwrapped
    assert isinstance(u, GridMazeEnv)
    return u


def test_import_registers_both_ids_idempotently() -> None:
    register_envs()
    register_envs()
    assert "markovrl/GridMaze-v0" in gymnasium.registry
    assert "markovrl/Grid-v0" in gymnasium.registry
    assert markovrl.__version__


def test_layout_is_the_texts_maze() -> None:
    lay = make().layout
    assert lay.shape == (5, 5)
    assert lay.start == 0
    assert lay.bombs.tolist() == [6, 8, 16, 19, 22]
    assert lay.goals.tolist() == [24]
    assert lay.state(4, 4) == 24 and lay.coords(6) == (1, 1)


def test_texts_first_episode() -> None:
    """Step 1: from 0, right (3) gives +1 into 1. Step 2: from 1, down (1) hits the bomb in 6."""
    env = gymnasium.make("markovrl/GridMaze-v0")
    obs, info = env.reset(seed=0)
    assert obs == 0 and info["is_success"] is False
    obs, r, term, trunc, info = env.step(3)
    assert (obs, r, term, trunc) == (1, 1.0, False, False)
    assert info["is_success"] is False
    obs, r, term, trunc, info = env.step(1)
    assert (obs, r, term, trunc) == (6, -100.0, True, False)
    assert info["is_success"] is False


def test_bump_keeps_state_with_minus_one() -> None:
    env = gymnasium.make("markovrl/GridMaze-v0")
    env.reset(seed=0)
    obs, r, term, _, _ = env.step(0)  # up from (0, 0): the border
    assert (obs, r, term) == (0, -1.0, False)
    obs, r, term, _, _ = env.step(2)  # left from (0, 0)
    assert (obs, r, term) == (0, -1.0, False)


def test_goal_is_terminal_success_worth_1000() -> None:
    env = gymnasium.make("markovrl/GridMaze-v0")
    env.reset(seed=0)
    # 0 -> 1 -> 2 -> 7 -> 12 -> 13 -> 18 -> 23 -> 24 avoids every bomb
    path = [3, 3, 1, 1, 3, 1, 1, 3]
    for a in path[:-1]:
        _, r, term, _, info = env.step(a)
        assert r == 1.0 and not term and not info["is_success"]
    obs, r, term, trunc, info = env.step(path[-1])
    assert (obs, r, term, trunc) == (24, 1000.0, True, False)
    assert info["is_success"] is True


def test_time_limit_truncates_at_100_steps() -> None:
    env = gymnasium.make("markovrl/GridMaze-v0")
    env.reset(seed=0)
    for t in range(1, 101):
        _, _, term, trunc, _ = env.step(0)  # bump forever
        assert not term
        assert trunc == (t == 100)


def test_model_rows_match_the_rules() -> None:
    mdp = make().mdp
    assert isinstance(mdp, TabularMDP)
    assert (mdp.n_states, mdp.n_actions, mdp.gamma) == (25, 4, 0.99)
    assert np.flatnonzero(mdp.terminal).tolist() == [6, 8, 16, 19, 22, 24]
    assert mdp.initial[0] == 1.0
    nxt, p, r = mdp.next_state_distribution(1, 1)
    assert nxt.tolist() == [6] and p.tolist() == [1.0] and r.tolist() == [-100.0]
    nxt, p, r = mdp.next_state_distribution(23, 3)
    assert nxt.tolist() == [24] and r.tolist() == [1000.0]
    assert make().model(0.9).gamma == 0.9


def _optimal_q(mdp: TabularMDP, gamma: float, sweeps: int) -> np.ndarray:
    v = np.zeros(mdp.n_states)
    for _ in range(sweeps):
        v = bellman_optimality_v(mdp.r, gamma, mdp.P, v, mdp.terminal)
    return np.asarray(q_backup(mdp.r, gamma, mdp.P, v, mdp.terminal))


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_dp_optimal_policy_reaches_the_goal(gamma: float) -> None:
    """With goal +1000, the greedy policy of Q* walks from the start to the goal."""
    env = make()
    mdp = env.model(gamma)
    q = _optimal_q(mdp, gamma, sweeps=3000 if gamma == 0.99 else 400)
    pi = q.argmax(axis=1)
    s, rng = 0, np.random.default_rng(0)
    for _ in range(25):
        s, _, done = mdp.step(s, int(pi[s]), rng)
        if done:
            break
    assert s == 24
    # the shortest safe path has 8 steps: 7 free cells then the goal
    v0 = q[0].max()
    expected = sum(gamma**k for k in range(7)) + gamma**7 * 1000.0
    assert v0 == pytest.approx(expected, rel=1e-9)


def test_goal_of_100_would_not_beat_wandering_at_099() -> None:
    """The docstring's reason for +1000: at gamma 0.99 wandering (+1 a step) is worth 100.

    With a goal of +100 the 8-step path is worth 6.79 + 0.99^7 * 100 = 100 exactly, the same
    as never stopping, so reaching the goal is not better; with +1000 it is worth ~939.
    """
    q100 = _optimal_q(GridMazeEnv(goal_reward=100.0).model(0.99), 0.99, sweeps=3000)
    reach = sum(0.99**k for k in range(7)) + 0.99**7 * 100.0
    assert reach == pytest.approx(1.0 / (1.0 - 0.99), rel=1e-12)
    assert q100[0].max() == pytest.approx(100.0, abs=1e-6)
    q1000 = _optimal_q(make().model(0.99), 0.99, sweeps=3000)
    assert q1000[0].max() > 9 * q100[0].max()
