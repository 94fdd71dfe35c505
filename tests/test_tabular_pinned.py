"""Pinned results of every tabular learner on both paths (text 4.1-4.3).

A fixed-seed short run of each learner (Q-learning, SARSA, expected SARSA, double
Q-learning, Monte Carlo control) on ``markovrl/GridMaze-v0`` and slippery
``FrozenLake-v1`` must end with exactly the Q-table(s), visit counts and generator
states pinned here (sha256 of the tables' bytes and of the learner's and the
environment's generator states), on the compiled and on the generic path alike. Two
settings: a constant ``alpha`` with random tie-breaking over 300 episodes, and
``alpha = 1/N(s, a)`` with first-index ties and a decaying epsilon over a step budget
that ends mid-episode (so the generic path runs in several calls).

The digests are those of the compiled path before the TD methods shared one loop and one
kernel, so a change that moves a draw, its order or one rounding fails here.
"""

from __future__ import annotations

import hashlib
import json

import pytest

from markovrl.envs.make import make_env
from markovrl.tabular import (
    SARSA,
    DoubleQLearning,
    ExpectedSARSA,
    MonteCarloControl,
    QLearning,
)

LEARNERS = {
    c.name: c for c in (QLearning, SARSA, ExpectedSARSA, DoubleQLearning, MonteCarloControl)
}
ENVS = {
    "GridMaze": ("markovrl/GridMaze-v0", {}),
    "FrozenLake": ("FrozenLake-v1", {"is_slippery": True}),
}
SETTINGS = {
    "constant": (
        {"seed": 11, "epsilon": 0.2, "alpha": 0.3, "tie_break": "random"},
        {"episodes": 300},
    ),
    "one_over_n": (
        {
            "seed": 5,
            "epsilon": 1.0,
            "epsilon_schedule": "exponential",
            "epsilon_decay": 0.99,
            "epsilon_end": 0.05,
            "alpha_schedule": "1/N",
            "tie_break": "first",
        },
        {"total_steps": 4321},
    ),
}


def digests(algo: str, env: str, setting: str, backend: str) -> tuple[str, str, int]:
    """(tables digest, generators digest, steps) of one pinned run."""
    cls = LEARNERS[algo]
    env_id, kwargs = ENVS[env]
    cfg_kw, budget = SETTINGS[setting]
    agent = cls(make_env(env_id, **kwargs), cls.Config(backend=backend, **cfg_kw))
    summary = agent.learn(**budget)
    assert summary["backend"] == backend
    state = agent._arrays()
    h = hashlib.sha256()
    for key in sorted(state):
        h.update(key.encode())
        h.update(state[key].tobytes())
    states = {
        "rng": agent.rng.bit_generator.state,
        "env_rng": agent.env.unwrapped.np_random.bit_generator.state,
    }
    rng = hashlib.sha256(json.dumps(states, sort_keys=True).encode()).hexdigest()
    return h.hexdigest()[:16], rng[:16], agent.steps_done


PINNED: dict[tuple[str, str, str], tuple[str, str, int]] = {
    ("q-learning", "GridMaze", "constant"): ("a8107d227687f378", "c020b4f228938c9f", 10898),
    ("q-learning", "GridMaze", "one_over_n"): ("31306c9bd2097ced", "9beca053b631bfb3", 4321),
    ("q-learning", "FrozenLake", "constant"): ("c4febfc5a9bc4cdf", "07db1fa38b9f6ef0", 3583),
    ("q-learning", "FrozenLake", "one_over_n"): ("535155c2945b7aca", "319205ad72a8cfa6", 4321),
    ("sarsa", "GridMaze", "constant"): ("8485b9dbd2f88616", "7d2526c483762d49", 3908),
    ("sarsa", "GridMaze", "one_over_n"): ("97dff49343deab4d", "1f332e8c7de59cfc", 4321),
    ("sarsa", "FrozenLake", "constant"): ("bafbdb921ee4dcee", "887851e8dfd7db2e", 2681),
    ("sarsa", "FrozenLake", "one_over_n"): ("fa553cbc4266b9fc", "96fbf656681e07e5", 4321),
    ("expected-sarsa", "GridMaze", "constant"): ("68edeb60553714b2", "49a8b949d0389f4c", 3830),
    ("expected-sarsa", "GridMaze", "one_over_n"): ("5c74b5dca7792640", "5d3ff54c41e92079", 4321),
    ("expected-sarsa", "FrozenLake", "constant"): ("4899c039d179fe79", "c84b3d692fc2dd2d", 3605),
    ("expected-sarsa", "FrozenLake", "one_over_n"): ("10252ef53c40efae", "dd59aea6819cc003", 4321),
    ("double-q-learning", "GridMaze", "constant"): ("0831b7d4b549c535", "6c8e3b351fb939eb", 11054),
    ("double-q-learning", "GridMaze", "one_over_n"): ("95dd023e1563161a", "bcba209e9456c906", 4321),
    ("double-q-learning", "FrozenLake", "constant"): ("a39e525137aff6a0", "7326c971c0a9fbc7", 2382),
    ("double-q-learning", "FrozenLake", "one_over_n"): (
        "9d70e8c1346709c2",
        "294161029795ab8c",
        4321,
    ),
    ("monte-carlo", "GridMaze", "constant"): ("f267af11a410c2da", "eb95e4bb3cbdbe3b", 21229),
    ("monte-carlo", "GridMaze", "one_over_n"): ("c99422d79e9c62e5", "09f2b7703fe0bce8", 4321),
    ("monte-carlo", "FrozenLake", "constant"): ("9e50a2305bab7d92", "d8c9b682aae7ee45", 2235),
    ("monte-carlo", "FrozenLake", "one_over_n"): ("9c09edb4a809c13d", "e59dad1901970c63", 4321),
}


@pytest.mark.parametrize("backend", ["compiled", "generic"])
@pytest.mark.parametrize("key", sorted(PINNED), ids=lambda k: "-".join(k))
def test_learner_ends_with_the_pinned_tables_and_generator_states(key, backend):
    assert digests(*key, backend) == PINNED[key]
