"""markovrl: from the Markov property to Deep Q-Learning and beyond.

The package follows the reference text's ladder, bottom up: Markov chains
(:mod:`markovrl.markov`), the MDP (:mod:`markovrl.mdp`), the Bellman equations
(:mod:`markovrl.bellman`), dynamic programming (:mod:`markovrl.planning`), model-free
tabular control (:mod:`markovrl.tabular`) and function approximation
(:mod:`markovrl.deep`, which needs the ``deep`` extra). Importing the package registers
markovrl's Gymnasium environments (``markovrl/GridMaze-v0``, ``markovrl/Grid-v0``).

The agents are importable from here (``from markovrl import DQN, QLearning, load``, see
:mod:`markovrl.api`), and so are the chain, the MDP and its planner (``MarkovChain``,
``TabularMDP``, ``solve``); each is imported on first use, so ``import markovrl`` stays
light and needs no JAX.
"""

from __future__ import annotations

import os as _os
import sys as _sys

# ``python -m markovrl`` puts the current directory first on sys.path and imports this
# package while sys.argv[0] is still "-m": take the directory off before any import, so
# that a numpy.py (or any .py) shipped in a downloaded run folder is never imported in
# place of a library when ``python -m markovrl eval .`` runs inside it.
if (
    _sys.argv[:1] == ["-m"]
    and _sys.path
    and not _sys.flags.safe_path
    and _sys.path[0] in ("", _os.getcwd())
):
    del _sys.path[0]

from typing import Any

__version__ = "0.1.0"

from markovrl import envs as _envs

_envs.register_envs()

# the chain, the MDP and its planner (text 1-2): light, no JAX
_CORE = {
    "MarkovChain": "markovrl.markov",
    "TabularMDP": "markovrl.mdp",
    "solve": "markovrl.planning",
}

_LAZY = (
    *_CORE,
    "QLearning",
    "SARSA",
    "ExpectedSARSA",
    "DoubleQLearning",
    "MonteCarlo",
    "DQN",
    "A2C",
    "PPO",
    "load",
    "presets",
)

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _CORE:
        import importlib

        return getattr(importlib.import_module(_CORE[name]), name)
    if name in ("load", "presets"):
        from markovrl import api

        return getattr(api, name)
    if name in _LAZY:
        from markovrl.api import agent_class

        return agent_class(name)
    raise AttributeError(f"module 'markovrl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
