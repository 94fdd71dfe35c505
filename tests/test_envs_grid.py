"""markovrl/Grid-v0 (text section 5): Gymnasium API, exact model == dynamics, layouts, bad input."""

from __future__ import annotations

import time
import warnings
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import markovrl  # noqa: F401  (registers the ids)
from markovrl.envs import (
    MAZE_TEXT,
    GridEnv,
    GridLayout,
    build_dynamics,
    render_grid_text,
    step_dynamics,
)
from markovrl.errors import ValidationError
from markovrl.mdp import TabularMDP

WALLED = """\
S . # . B
. # . . .
. . . # G
"""

VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("markovrl/GridMaze-v0", {}),
    ("markovrl/GridMaze-v0", {"slippery": 0.2}),
    *[("markovrl/Grid-v0", {"size": 6, "obs": o}) for o in ("index", "onehot", "coords", "image")],
    ("markovrl/Grid-v0", {"size": 6, "moves": 8, "obs": "coords"}),
    ("markovrl/Grid-v0", {"size": (4, 7), "moves": 8, "slippery": 0.3, "obs": "onehot"}),
    ("markovrl/Grid-v0", {"layout": WALLED, "slippery": 1.0}),
    ("markovrl/Grid-v0", {"size": 5, "obs": "image", "image_channels": 1, "image_scale": 3}),
]


@pytest.mark.parametrize(("env_id", "kwargs"), VARIANTS)
def test_check_env_passes_without_warnings(env_id: str, kwargs: dict[str, Any]) -> None:
    env = gymnasium.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def _episode(env: gymnasium.Env[Any, Any], seed: int, n: int = 60) -> list[Any]:
    obs, _ = env.reset(seed=seed)
    out: list[Any] = [np.asarray(obs).tolist()]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obs, r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
        out.append((info["state"], r, term, trunc))
        if term or trunc:
            obs, _ = env.reset()
    return out


def test_reset_seed_determinism_with_slippery_moves() -> None:
    env = gymnasium.make("markovrl/Grid-v0", size=5, moves=8, slippery=0.4, bomb_density=0.0)
    a, b = _episode(env, 7), _episode(env, 7)
    c = _episode(env, 8)
    assert a == b
    assert a != c


def test_make_and_make_vec() -> None:
    env = gymnasium.make("markovrl/Grid-v0", size=100, moves=8, obs="coords")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (2,) and env.action_space.n == 8
    assert obs.tolist() == [0.0, 0.0]
    venv = gymnasium.make_vec("markovrl/Grid-v0", num_envs=3, size=8, obs="onehot")
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 64) and np.all(obs[:, 0] == 1.0)
    obs, _r, _term, _trunc, info = venv.step(np.array([3, 1, 0]))
    assert obs.shape == (3, 64) and "is_success" in info
    venv.close()


# --------------------------------------------------------------------------- model == dynamics
@pytest.mark.parametrize(
    "kwargs",
    [
        {"layout": MAZE_TEXT, "slippery": 0.3},
        {"size": 6, "moves": 8, "slippery": 0.5, "wall_density": 0.2},
        {"layout": WALLED, "moves": 8, "slippery": 1.0},
        {"size": 5, "moves": 8},
    ],
)
def test_step_samples_match_the_model(kwargs: dict[str, Any]) -> None:
    """Every sampled transition is in the model with its reward; frequencies match P."""
    env = GridEnv(**kwargs, max_steps=None)
    mdp = env.mdp
    S, A = mdp.n_states, mdp.n_actions
    env.reset(seed=3)
    open_states = np.flatnonzero(~mdp.terminal & (env.layout.cells.ravel() != 2))
    n = 50 if kwargs.get("slippery", 0.0) == 0.0 else 2000
    for s in [*open_states[:3].tolist(), env.layout.start]:
        for a in range(A):
            counts: dict[int, int] = {}
            for _ in range(n):
                env.state = s
                _, r, term, _, info = env.step(a)
                s2 = info["state"]
                nxt, p, rew = mdp.next_state_distribution(s, a)
                k = np.flatnonzero(nxt == s2)
                assert k.size == 1, (s, a, s2)
                assert r == rew[k[0]] and term == bool(mdp.terminal[s2])
                counts[s2] = counts.get(s2, 0) + 1
            nxt, p, _ = mdp.next_state_distribution(s, a)
            freq = np.array([counts.get(int(x), 0) for x in nxt]) / n
            tol = 4.5 * np.sqrt(p * (1 - p) / n) + 1e-12
            assert np.all(np.abs(freq - p) <= tol), (s, a, freq, p)
    assert S == env.layout.n_states


def test_env_and_dynamics_and_mdp_step_replay_the_same_rng() -> None:
    """One rng.random() per stochastic row, none per deterministic one: all three agree."""
    env = GridEnv(size=7, moves=8, slippery=0.35, bomb_density=0.05, max_steps=None)
    env.reset(seed=11)
    rng_d = np.random.default_rng(11)
    rng_m = np.random.default_rng(11)
    s_d = s_m = env.layout.start
    acts = np.random.default_rng(1).integers(8, size=500)
    for a in acts.tolist():
        _, r, term, _, info = env.step(a)
        s_d, r_d, t_d = step_dynamics(env.dynamics, s_d, a, rng_d)
        s_m, r_m, t_m = env.mdp.step(s_m, a, rng_m)
        assert info["state"] == s_d == s_m and r == r_d == r_m and term == t_d == t_m
        if term:
            env.reset()
            s_d = s_m = env.layout.start
    det = GridEnv(size=7, moves=4)
    det.reset(seed=0)
    before = det.np_random.bit_generator.state
    det.step(3)
    assert det.np_random.bit_generator.state == before  # no draw when deterministic


def test_model_passes_validation_and_sums_to_one() -> None:
    for kw in ({"size": 9, "moves": 8, "slippery": 0.25}, {"size": 9, "moves": 4}):
        env = GridEnv(**kw)
        d = env.dynamics
        R = d.P.copy()
        R.data = d.rewards
        mdp = TabularMDP(d.P, R, 0.9, terminal=d.terminal, initial=d.start_state)
        assert np.allclose(np.asarray(mdp.P.sum(axis=1)).ravel(), 1.0)
        assert np.allclose(d.cumprobs[d.indptr[1:] - 1], 1.0)
        assert env.model(0.9).gamma == 0.9 and env.mdp.gamma == 0.99
        # the model shares the arrays step reads: model == dynamics by construction
        assert np.shares_memory(env.mdp.P.indices, d.indices)
        assert np.shares_memory(env.mdp.transition_rewards, d.rewards)


def test_slippery_row_probabilities() -> None:
    env = GridEnv(layout=MAZE_TEXT, slippery=0.3, max_steps=None)
    nxt, p, r = env.mdp.next_state_distribution(12, 0)  # centre cell, action up
    assert dict(zip(nxt.tolist(), p.tolist(), strict=True)) == pytest.approx(
        {7: 0.7, 17: 0.1, 11: 0.1, 13: 0.1}
    )
    nxt, p, r = env.mdp.next_state_distribution(0, 3)  # corner: up and left both bump
    assert dict(zip(nxt.tolist(), p.tolist(), strict=True)) == pytest.approx(
        {0: 0.2, 1: 0.7, 5: 0.1}
    )
    assert r[nxt == 0][0] == -1.0


def test_diagonal_moves_and_walls() -> None:
    env = GridEnv(layout=WALLED, moves=8, max_steps=None)
    mdp = env.mdp
    # from (0, 0): down-right (5) goes to (1, 1), a wall: the state stays, bump reward
    assert mdp.next_state_distribution(0, 5)[0].tolist() == [0]
    assert mdp.next_state_distribution(0, 5)[2].tolist() == [-1.0]
    # from (1, 0): up-right (4) -> (0, 1), a free cell: +1
    assert mdp.next_state_distribution(5, 4)[0].tolist() == [1]
    # from (1, 2): up-right -> (0, 3); down-right -> (2, 3) is a wall
    assert mdp.next_state_distribution(7, 4)[0].tolist() == [3]
    assert mdp.next_state_distribution(7, 5)[0].tolist() == [7]
    # from (1, 3) up-right (4) -> (0, 4), the bomb: -100 and terminal
    s2, _p, r = mdp.next_state_distribution(8, 4)
    assert s2.tolist() == [4] and r.tolist() == [-100.0] and mdp.terminal[4]


# --------------------------------------------------------------------------- layouts
def test_ascii_round_trip() -> None:
    lay = GridLayout.from_ascii(WALLED)
    assert lay.to_ascii() == WALLED
    assert GridLayout.from_ascii(["S.#.B", ".#...", "...#G"]) == lay
    assert (
        GridLayout.from_ascii(GridLayout.from_ascii(MAZE_TEXT).to_ascii()).to_ascii() == MAZE_TEXT
    )
    gen = GridLayout.generate((6, 9), 0.2, 0.2, seed=4)
    assert GridLayout.from_ascii(gen.to_ascii()) == gen


def test_generated_goal_reachable_and_seeded() -> None:
    from markovrl.envs.grid import _check_reachable

    for seed in range(20):
        lay = GridLayout.generate(12, bomb_density=0.3, wall_density=0.3, seed=seed)
        _check_reachable(lay, 4)
        assert lay.start == 0 and lay.goals.tolist() == [143]
    assert GridLayout.generate(8, seed=1) == GridLayout.generate(8, seed=1)
    assert GridLayout.generate(8, seed=1) != GridLayout.generate(8, seed=2)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"layout": ". . .\n. . G"}, "start"),
        ({"layout": "S . .\n. . ."}, "goal"),
        ({"layout": "S . #\n. # G"}, "reachable"),
        ({"layout": "S B .\nB . G"}, "reachable"),
        ({"size": 1}, "size"),
        ({"size": (3, 1)}, "size"),
        ({"size": "big"}, "size"),
        ({"moves": 6}, "moves must be 4 or 8"),
        ({"slippery": 1.5}, "slippery"),
        ({"slippery": -0.1}, "slippery"),
        ({"obs": "pixels"}, "obs must be one of"),
        ({"layout": "S . .\n. G"}, "ragged"),
        ({"layout": "S . x\n. . G"}, "unknown cell"),
        ({"bomb_density": 1.2}, "bomb_density"),
        ({"layout": MAZE_TEXT, "size": 5}, "not both"),
        ({"render_mode": "svg"}, "render_mode"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode='svg'")
def test_bad_input_names_the_argument(kwargs: dict[str, Any], words: str) -> None:
    with pytest.raises(ValidationError, match=words):
        gymnasium.make("markovrl/Grid-v0", **kwargs)


def test_reachability_depends_on_moves() -> None:
    diag = "S #\n# G"
    with pytest.raises(ValidationError, match="moves=4"):
        GridEnv(layout=diag, moves=4)
    env = GridEnv(layout=diag, moves=8)
    assert env.mdp.next_state_distribution(0, 5)[0].tolist() == [3]


# --------------------------------------------------------------------------- observations
def test_observation_modes_encode_the_state() -> None:
    kw = {"size": (4, 5), "bomb_density": 0.0, "wall_density": 0.0}
    coords = GridEnv(**kw, obs="coords")
    coords.reset(seed=0)
    obs, *_ = coords.step(1)  # down to (1, 0)
    assert obs.tolist() == pytest.approx([1 / 3, 0.0])
    assert coords.observations([0, 19]).tolist() == [[0.0, 0.0], [1.0, 1.0]]
    onehot = GridEnv(**kw, obs="onehot")
    assert np.flatnonzero(onehot.observation(7)).tolist() == [7]
    img = GridEnv(**kw, obs="image", image_scale=2)
    o0, o1 = img.observation(0), img.observation(1)
    assert o0.shape == (8, 10, 3) and o0.dtype == np.uint8
    diff = np.argwhere(np.any(o0 != o1, axis=2))
    assert diff[:, 0].max() < 2 and diff[:, 1].max() < 4  # only cells (0, 0) and (0, 1) change


# --------------------------------------------------------------------------- rendering
def test_render_ansi_rgb_and_policy_overlay() -> None:
    env = gymnasium.make("markovrl/GridMaze-v0", render_mode="ansi")
    env.reset(seed=0)
    env.step(3)
    text = env.render()
    assert text.splitlines()[0].split() == ["S", "@", ".", ".", "."]
    pic = gymnasium.make("markovrl/GridMaze-v0", render_mode="rgb_array")
    pic.reset(seed=0)
    arr = pic.render()
    assert arr.dtype == np.uint8 and arr.shape[2] == 3 and arr.shape[0] == arr.shape[1] >= 5
    lay = GridLayout.from_ascii(MAZE_TEXT)
    actions = np.full(25, 1)
    actions[4] = 7
    values = np.arange(25, dtype=float)
    out = render_grid_text(lay, actions=actions, values=values)
    rows = out.splitlines()
    assert len(rows) == 5 and "↓ 0.0" in rows[0] and "↖ 4.0" in rows[0]
    assert "B 6.0" in rows[1] and "G 24.0" in rows[4]
    overlay = env.unwrapped.render_policy(np.eye(4)[actions % 4])  # pi[s, a] -> argmax
    assert overlay.splitlines()[1].split() == ["↓", "B", "↓", "B", "↓"]


# --------------------------------------------------------------------------- scale
def test_million_state_8_move_model_builds_quickly() -> None:
    """The text's 1000x1000 grid with 8 moves: 8e6 state-actions, vectorised build."""
    t0 = time.perf_counter()
    lay = GridLayout.generate(1000, bomb_density=0.1, wall_density=0.1, seed=0)
    dyn = build_dynamics(lay, moves=8)
    mdp = dyn.to_mdp(0.99)
    elapsed = time.perf_counter() - t0
    assert (mdp.n_states, mdp.n_actions, mdp.P.nnz) == (1_000_000, 8, 8_000_000)
    assert elapsed < 10.0
    # spot-check a free interior cell against the rules
    s = next(int(x) for x in range(1001, 5000) if lay.cells.ravel()[x] == 0)
    r, c = divmod(s, 1000)
    up_right = (r - 1) * 1000 + (c + 1)
    nxt, _, _rew = mdp.next_state_distribution(s, 4)
    expected = s if lay.cells[r - 1, c + 1] == 2 else up_right
    assert nxt.tolist() == [expected]


@pytest.mark.parametrize(("moves", "slippery"), [(4, 0.3), (8, 0.45), (8, 1.0), (4, 1.0)])
def test_cumprobs_are_each_rows_running_sum_exactly(moves: int, slippery: float) -> None:
    """A compiled learner inverts cumprobs; it must equal np.cumsum of the row bit for bit."""
    d = GridEnv(size=6, moves=moves, slippery=slippery, wall_density=0.2).dynamics
    assert np.all(d.probs > 0.0)
    for row in range(d.n_states * d.n_actions):
        lo, hi = d.indptr[row], d.indptr[row + 1]
        assert np.array_equal(d.cumprobs[lo:hi], np.cumsum(d.probs[lo:hi]))
        assert np.all(np.diff(d.indices[lo:hi]) > 0)  # sorted, no duplicates
