"""Run folders and budgets under the run engine: refusals, totals on resume, finished runs."""

from __future__ import annotations

import json

import pytest

from markovrl.cli import main
from markovrl.runs import read_metrics

FL = ["--env", "FrozenLake-v1", "--seed", "1", "--quiet"]


def _train(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_out_on_an_existing_run_is_refused_unless_force(tmp_path, capsys):
    run = tmp_path / "Q1"
    assert (
        _train(["train", "q-learning", *FL, "--episodes", "30", "--out", str(run)], capsys)[0] == 0
    )
    before = (run / "config.toml").read_text()
    code, _, err = _train(["train", "sarsa", *FL, "--episodes", "20", "--out", str(run)], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: ")
    assert "--force" in err and "already holds a markovrl q-learning run" in err
    assert f"markovrl train q-learning --resume {run}" in err  # its own algorithm, not sarsa
    assert (run / "config.toml").read_text() == before  # the q-learning run is untouched
    code, _, _ = _train(
        ["train", "sarsa", *FL, "--episodes", "20", "--out", str(run), "--force"], capsys
    )
    assert code == 0 and 'algo = "sarsa"' in (run / "config.toml").read_text()


def test_force_never_deletes_a_folder_that_is_not_a_run(tmp_path, capsys):
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "notes.txt").write_text("precious")
    code, _, err = _train(
        ["train", "sarsa", *FL, "--episodes", "5", "--out", str(keep), "--force"], capsys
    )
    assert code == 2 and "not a markovrl run folder" in err
    assert (keep / "notes.txt").read_text() == "precious"


def test_episodes_is_the_runs_total_on_resume_and_a_finished_run_is_not_retrained(tmp_path, capsys):
    run = tmp_path / "Q1"
    args = ["train", "q-learning", *FL, "--episodes", "200", "--out", str(run), "--json"]
    assert _train(args, capsys)[0] == 0
    rows_before = len(read_metrics(run))
    code, out, _ = _train(["train", "q-learning", "--resume", str(run), "--quiet"], capsys)
    assert code == 0 and "already finished" in out and "200 episodes" in out
    assert len(read_metrics(run)) == rows_before  # nothing trained, nothing logged
    code, out, _ = _train(
        ["train", "q-learning", "--resume", str(run), "--episodes", "300", "--quiet", "--json"],
        capsys,
    )
    s = json.loads(out)
    assert code == 0 and s["episodes"] == 100 and s["episodes_total"] == 300 and s["finished"]
    assert "episodes = 300" in (run / "config.toml").read_text()
    code, out, _ = _train(["train", "q-learning", "--resume", str(run), "--quiet"], capsys)
    assert code == 0 and "already finished" in out and "300 episodes" in out


@pytest.mark.parametrize("total", ["100", "200"])
def test_a_resume_total_at_or_below_what_is_done_says_so(total, tmp_path, capsys):
    run = tmp_path / "Q1"
    assert (
        _train(["train", "q-learning", *FL, "--episodes", "200", "--out", str(run)], capsys)[0] == 0
    )
    code, _, err = _train(
        ["train", "q-learning", "--resume", str(run), "--episodes", total], capsys
    )
    assert code == 2 and err.startswith("error: ") and f"--episodes {total}" in err
    assert "200 episodes" in err


@pytest.mark.parametrize(
    "extra,named",
    [
        (["--seed", "3"], "--seed"),
        (["--set", "alpha=0.2"], "--set"),
        (["--env", "CliffWalking-v1"], "--env"),
        (["--preset", "gridmaze"], "--preset"),
        (["--config", "x.toml"], "--config"),
        (["--alpha", "0.3"], "--alpha"),
        (["--out", "elsewhere"], "--out"),
    ],
)
def test_every_override_that_would_change_the_run_is_refused_on_resume(
    extra, named, tmp_path, capsys
):
    run = tmp_path / "Q1"
    assert (
        _train(["train", "q-learning", *FL, "--episodes", "20", "--out", str(run)], capsys)[0] == 0
    )
    code, _, err = _train(
        ["train", "q-learning", "--resume", str(run), "--episodes", "40", *extra], capsys
    )
    assert code == 2 and err.count("\n") == 1 and named in err


def test_resume_at_the_wrong_folder_or_algorithm_is_one_error_line(tmp_path, capsys):
    run = tmp_path / "Q1"
    assert (
        _train(["train", "q-learning", *FL, "--episodes", "20", "--out", str(run)], capsys)[0] == 0
    )
    code, _, err = _train(["train", "sarsa", "--resume", str(run)], capsys)
    assert code == 2 and "is a q-learning run, not sarsa" in err
    code, _, err = _train(["train", "q-learning", "--resume", str(tmp_path)], capsys)
    assert code == 2 and "not a markovrl run directory" in err and err.count("\n") == 1


def test_an_edited_config_toml_is_not_resumed_as_if_it_were_the_checkpoints(tmp_path, capsys):
    # a resume goes on with the checkpoint's settings: an edit of config.toml would be
    # ignored without a word, and an env named there that the checkpoint was not trained
    # on would be evaluated, or trained, on the wrong problem
    run = tmp_path / "Q1"
    assert (
        _train(["train", "q-learning", *FL, "--episodes", "20", "--out", str(run)], capsys)[0] == 0
    )
    toml = run / "config.toml"
    original = toml.read_text()
    before = (run / "metrics.csv").read_bytes()
    toml.write_text(original.replace("epsilon = 0.1\n", "epsilon = 0.3\n"))
    code, _, err = _train(["train", "q-learning", "--resume", str(run), "--episodes", "40"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "[agent] sets epsilon = 0.3, but its checkpoint was trained with epsilon = 0.1" in err
    assert f"markovrl train q-learning --config {run}/config.toml --out NEW_DIR" in err
    toml.write_text(original.replace("alpha = 0.1\n", "alpha = 7\n"))  # and out of range
    code, _, err = _train(["train", "q-learning", "--resume", str(run), "--episodes", "40"], capsys)
    assert code == 2 and "config.toml [agent]: alpha=7.0 is outside (0, 1]" in err
    # the env: FrozenLake8x8 has 64 states, CliffWalking's 48; the same 16 would be trained on
    for env in ("FrozenLake8x8-v1", "CliffWalking-v1"):
        toml.write_text(original.replace('env = "FrozenLake-v1"', f'env = "{env}"'))
        for argv in (
            ["eval", str(run)],
            ["train", "q-learning", "--resume", str(run), "--episodes", "40"],
        ):
            code, _, err = _train(argv, capsys)
            assert code == 2 and err.count("\n") == 1
            assert (
                f"config.toml names the env '{env}', but {run}/checkpoint was trained on 'FrozenLake-v1'"
                in err
            )
    assert (run / "metrics.csv").read_bytes() == before  # nothing was trained
    toml.write_text(original)  # the file as written: the resume goes on
    assert _train(["train", "q-learning", "--resume", str(run), "--episodes", "40"], capsys)[0] == 0


def test_a_config_file_without_a_table_for_the_algorithm_is_an_error(tmp_path, capsys):
    cfg = tmp_path / "ppo.toml"
    cfg.write_text("[ppo]\nlearning_rate = 0.001\n")
    code, _, err = _train(
        ["train", "q-learning", *FL, "--episodes", "5", "--config", str(cfg),
         "--out", str(tmp_path / "r")], capsys,
    )  # fmt: skip
    assert code == 2 and "no [q-learning] table" in err and "[ppo]" in err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("algo", ["q-learning", "monte-carlo", "dqn", "a2c", "ppo"])
def test_every_learner_follows_the_engines_contract(algo):
    import gymnasium as gym

    from markovrl.agent import Agent
    from markovrl.algorithms import get_algorithm
    from markovrl.runs import VOCABULARY

    cls = get_algorithm(algo).load()
    agent = cls(
        gym.make("FrozenLake-v1" if algo in ("q-learning", "monte-carlo") else "CartPole-v1")
    )
    assert isinstance(agent, Agent)
    assert (agent.steps_done, agent.episodes_done) == (0, 0)
    assert set(agent.metric_columns()) <= set(VOCABULARY)
    assert "train/episode_return" in agent.metric_columns()


@pytest.mark.parametrize("algo", ["q-learning", "dqn", "ppo"])
def test_every_learner_reads_its_budget_one_way(algo):
    """A budget is a whole number >= 1 for every family: ``learn(100.5)`` is one
    ConfigError naming it (DQN used to read it as 100, then blame learning_starts), and numpy's
    integers count as the numbers they are."""
    import gymnasium as gym
    import numpy as np

    from markovrl.algorithms import get_algorithm
    from markovrl.errors import ConfigError

    cls = get_algorithm(algo).load()
    tabular = algo == "q-learning"
    agent = cls(gym.make("FrozenLake-v1" if tabular else "CartPole-v1"))
    for bad, message in ((100.5, r"must be an integer; got 100\.5"), (0, "must be >= 1; got 0"),
                         ("lots", "must be an integer; got 'lots'")):  # fmt: skip
        with pytest.raises(ConfigError, match=f"total_steps {message}"):
            agent.learn(bad)
    if tabular:
        with pytest.raises(ConfigError, match=r"episodes must be an integer; got 2\.5"):
            agent.learn(episodes=2.5)
    agent = cls(gym.make("FrozenLake-v1" if tabular else "CartPole-v1"))
    agent.learn(np.int64(16) if tabular else np.int64(128))
    assert agent.steps_done == (16 if tabular else 128)


def test_a_run_being_trained_is_not_resumed_or_replaced_from_another_process(
    tmp_path, capsys, held_elsewhere
):
    """Two terminals on one run folder: the second ``--resume`` or ``--force`` is refused
    while the first process holds it, and works once that process is gone (even killed
    outright: the lock is the operating system's, so it never goes stale)."""
    run = tmp_path / "Q1"
    assert (
        _train(["train", "q-learning", *FL, "--episodes", "30", "--out", str(run)], capsys)[0] == 0
    )
    with held_elsewhere(run) as pid:
        before = sorted(p.name for p in run.iterdir())
        for argv in (
            ["train", "q-learning", "--resume", str(run), "--episodes", "60"],
            ["train", "sarsa", *FL, "--episodes", "20", "--out", str(run), "--force"],
        ):
            code, _, err = _train(argv, capsys)
            assert code == 2 and err.count("\n") == 1
            assert f"is in use by another markovrl process (pid {pid})" in err
        assert sorted(p.name for p in run.iterdir()) == before
    code, _, _ = _train(["train", "q-learning", "--resume", str(run), "--episodes", "60"], capsys)
    assert code == 0
    assert json.loads((run / "summary.json").read_text())["episodes_done"] == 60


@pytest.mark.parametrize("algo", ["q-learning", "dqn", "a2c", "ppo"])
def test_learn_trains_that_many_more_for_every_family(algo):
    """``learn(N)`` twice is 2N steps, as Stable-Baselines3's ``learn`` is: DQN and the
    actor-critics used to read N as a total and make the second call a silent no-op."""
    import gymnasium as gym

    from markovrl.algorithms import get_algorithm

    cls = get_algorithm(algo).load()
    tabular = algo == "q-learning"
    settings = {  # PPO: one whole rollout a call, 8 envs x 5 steps, as A2C's default
        "dqn": {"learning_starts": 50},
        "ppo": {"n_steps": 5, "batch_size": 40},
    }.get(algo, {})
    agent = cls(gym.make("FrozenLake-v1" if tabular else "CartPole-v1"), **settings)
    n = 40 if algo in ("a2c", "ppo") else 150
    agent.learn(n)
    assert agent.steps_done == n
    agent.learn(n)
    assert agent.steps_done == 2 * n
    if tabular:
        before = agent.episodes_done
        agent.learn(episodes=3)
        assert agent.episodes_done == before + 3
