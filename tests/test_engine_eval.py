"""Greedy evaluation is always capped, and truncated episodes are counted and reported."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest

from markovrl.agent import EVAL_MAX_STEPS, evaluate_policy_in_env, format_eval
from markovrl.cli import main
from markovrl.errors import ValidationError

# non-slippery FrozenLake 4x4: S F F F / F H F H / F F F H / H F F G; 0 left 1 down 2 right
PATH = {0: 2, 1: 2, 2: 1, 6: 1, 10: 1, 14: 2}


def test_the_cli_sarsa_run_on_cliffwalking_ends_and_reports_its_truncated_episodes(
    tmp_path, capsys
):
    # the command: its greedy policy cycles on an env without a time limit
    out = tmp_path / "C1"
    argv = ["train", "sarsa", "--env", "CliffWalking-v1", "--episodes", "500", "--alpha",
            "0.5", "--epsilon", "0.1", "--gamma", "1", "--seed", "4", "--out", str(out),
            "--quiet", "--json"]  # fmt: skip
    assert main(argv) == 0
    ev = json.loads(capsys.readouterr().out)["eval"]
    assert ev["max_episode_steps"] == EVAL_MAX_STEPS
    # every step costs -1 on CliffWalking away from the cliff: a cycle of 10,000 steps
    # returns exactly -10,000, and a return above it means the episode ended
    assert ev["truncated"] == sum(1 for r in ev["returns"] if r == -EVAL_MAX_STEPS)
    assert ev["truncated"] > 0
    assert main(["eval", str(out), "--episodes", "3"]) == 0
    line = capsys.readouterr().out
    assert f"truncated at {EVAL_MAX_STEPS} steps" in line


def test_the_envs_time_limit_caps_an_episode_and_counts_it_truncated():
    env = gym.make("FrozenLake-v1", is_slippery=False)  # TimeLimit 100
    res = evaluate_policy_in_env(env, lambda s: 0, episodes=4)  # LEFT: stays in state 0
    assert res.truncated == 4 and res.mean_length == 100 and res.mean_return == 0.0
    assert res.max_episode_steps == 100
    assert "4 of 4 episodes truncated at 100 steps" in format_eval(res)


def test_an_explicit_cap_applies_and_episodes_that_terminate_are_not_truncated():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    res = evaluate_policy_in_env(env, lambda s: 0, episodes=2, max_episode_steps=7)
    assert res.truncated == 2 and res.mean_length == 7
    res = evaluate_policy_in_env(env, lambda s: PATH[int(s)], episodes=3)
    assert res.truncated == 0 and res.mean_length == 6 and res.mean_return == 1.0
    assert "truncated" not in format_eval(res)
    with pytest.raises(ValidationError, match="max_episode_steps"):
        evaluate_policy_in_env(env, lambda s: 0, episodes=1, max_episode_steps=0)


def test_an_env_without_a_time_limit_is_capped_at_the_default():
    env = gym.make("FrozenLake-v1", is_slippery=False).unwrapped  # no TimeLimit at all
    res = evaluate_policy_in_env(env, lambda s: 0, episodes=1)
    assert res.truncated == 1 and res.mean_length == EVAL_MAX_STEPS
