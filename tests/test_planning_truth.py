"""Ground truth for a learner: Q*, V* and the value of the learner's greedy policy."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np

from markovrl.mdp import TabularMDP
from markovrl.planning.truth import GroundTruth


def test_an_undiscounted_greedy_policy_that_never_ends_has_no_value_and_no_warning():
    # CliffWalking, gamma 1: from the start, "up" (action 0) forever never reaches the goal;
    # v^pi solves (I - P_pi) v = r_pi, singular for that loop
    mdp = TabularMDP.from_gymnasium(gym.make("CliffWalking-v1"), 1.0)
    truth = GroundTruth(mdp)
    q = np.zeros((mdp.n_states, mdp.n_actions))
    q[:, 0] = 1.0  # greedy: up, everywhere
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would fail here
        m = truth.measure(q)
    assert np.isnan(m["v_greedy_s0"]) and np.isnan(m["greedy_gap"])
    assert m["v_star_s0"] == -13.0  # the shortest path along the cliff: 13 steps of -1


def test_the_optimal_q_has_no_gap():
    mdp = TabularMDP.from_gymnasium(gym.make("CliffWalking-v1"), 1.0)
    truth = GroundTruth(mdp)
    m = truth.measure(truth.q_star)
    assert m["q_error_inf"] == 0.0 and m["greedy_gap"] == 0.0 and m["v_greedy_s0"] == -13.0
