"""markovrl: from the Markov property to Deep Q-Learning and beyond.

The package follows the reference text's ladder, bottom up: Markov chains
(:mod:`markovrl.markov`), the MDP (:mod:`markovrl.mdp`), the Bellman equations
(:mod:`markovrl.bellman`), dynamic programming (:mod:`markovrl.planning`), model-free
tabular control (:mod:`markovrl.tabular`) and function approximation
(:mod:`markovrl.deep`, which needs the ``deep`` extra). Importing the package registers
markovrl's Gymnasium environments (``markovrl/GridMaze-v0``, ``markovrl/Grid-v0``).
"""

from __future__ import annotations

__version__ = "0.1.0"

from markovrl import envs as _envs

_envs.register_envs()

__all__ = ["__version__"]
