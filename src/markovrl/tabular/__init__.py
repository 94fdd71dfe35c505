"""Model-free tabular control (text sections 3.4 and 4): Monte Carlo, SARSA, Q-learning and kin.

Each learner keeps a Q-table ``Q(s, a)``, acts epsilon-greedily (4.1) and follows the
text's algorithm flow (4.2); :meth:`~markovrl.tabular.base.TabularLearner.policy`
extracts the greedy policy at any time. Where the environment's exact model is known the
episodes run compiled (numba) and the run is measured against ``Q*``.
"""

from __future__ import annotations

from markovrl.tabular.base import TabularLearner, check_discrete_env
from markovrl.tabular.config import MonteCarloConfig, TabularConfig
from markovrl.tabular.learners import (
    SARSA,
    DoubleQLearning,
    ExpectedSARSA,
    MonteCarloControl,
    QLearning,
    TDUpdate,
)

__all__ = [
    "SARSA",
    "DoubleQLearning",
    "ExpectedSARSA",
    "MonteCarloConfig",
    "MonteCarloControl",
    "QLearning",
    "TDUpdate",
    "TabularConfig",
    "TabularLearner",
    "check_discrete_env",
]
