"""The Python surface: ``from markovrl import ...``, ``preset=``, ``predict``, ``save``/``load``."""

from __future__ import annotations

import dataclasses
import importlib.util
import subprocess
import sys

import numpy as np
import pytest

import markovrl
from markovrl.errors import CheckpointError, ConfigError, ValidationError


def test_import_is_light_and_core_only() -> None:
    code = (
        "import sys, markovrl\n"
        "from markovrl import QLearning, load, MarkovChain, TabularMDP, solve\n"
        "solve(TabularMDP.from_gymnasium('FrozenLake-v1', gamma=0.9))\n"
        "MarkovChain([[0.5, 0.5], [0.2, 0.8]]).stationary_distribution()\n"
        "print('jax' in sys.modules, 'flax' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_text_ladder_is_importable_from_the_package() -> None:
    # the chain, the MDP and its planner are the same objects as in their own modules
    from markovrl.markov import MarkovChain
    from markovrl.mdp import TabularMDP
    from markovrl.planning import solve

    assert (markovrl.MarkovChain, markovrl.TabularMDP, markovrl.solve) == (
        MarkovChain, TabularMDP, solve,
    )  # fmt: skip
    assert {"MarkovChain", "TabularMDP", "solve"} <= set(markovrl.__all__) & set(dir(markovrl))
    # an env id is taken where an env is: FrozenLake's model, V* of its start at gamma 0.9
    v = solve(TabularMDP.from_gymnasium("FrozenLake-v1", gamma=0.9), "policy-iteration").V[0]
    assert round(float(v), 4) == 0.0689


def test_unknown_attribute_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="nope"):
        _ = markovrl.nope  # type: ignore[attr-defined]


def test_q_learning_with_preset_finds_the_optimal_path_and_reloads(tmp_path) -> None:
    from markovrl import QLearning, load

    agent = QLearning("markovrl/GridMaze-v0", preset="gridmaze")
    # the preset's [q-learning] table, not the dataclass defaults
    assert (agent.config.alpha, agent.config.gamma, agent.config.epsilon) == (0.5, 0.9, 0.3)
    agent.learn(episodes=10_000)
    obs, _ = agent.env.reset(seed=0)
    action, state = agent.predict(obs, deterministic=True)
    assert state is None
    # exact dynamic programming on the same maze: the greedy action is optimal
    truth = agent.ground_truth()
    assert truth is not None
    q_star = truth.q_star
    assert q_star[obs, action] == pytest.approx(q_star[obs].max())
    # the optimal path's undiscounted return on the text's maze
    assert agent.evaluate(episodes=1).mean_return == pytest.approx(1007.0)
    agent.save(tmp_path / "maze")
    again = load(tmp_path / "maze")
    assert type(again) is QLearning
    states = np.arange(agent.n_states)
    acts, _ = again.predict(states, deterministic=True)
    np.testing.assert_array_equal(acts, agent.greedy_actions())


def test_preset_makes_its_environment_and_refuses_config_too() -> None:
    from markovrl import SARSA, MonteCarlo

    agent = SARSA(preset="gridmaze")
    assert agent.env.spec.id == "markovrl/GridMaze-v0"
    assert agent.config.epsilon_duration == 8_000
    with pytest.raises(ConfigError, match="not both"):
        MonteCarlo("markovrl/GridMaze-v0", MonteCarlo.Config(), preset="gridmaze")
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        SARSA(preset="nope")
    with pytest.raises(ConfigError, match="needs an environment"):
        SARSA()


def test_settings_as_keywords_override_the_defaults_a_config_or_a_preset() -> None:
    """``SARSA(env, alpha=0.3)``, as Stable-Baselines3 takes hyperparameters; an unknown
    keyword is one ConfigError with the closest names, a bad value one naming the field."""
    from markovrl import SARSA, QLearning

    assert SARSA("FrozenLake-v1", alpha=0.3).config.alpha == 0.3
    assert SARSA("FrozenLake-v1", SARSA.Config(gamma=0.5), alpha="0.25").config == SARSA.Config(
        gamma=0.5, alpha=0.25
    )
    agent = QLearning(preset="gridmaze", seed=9)  # the preset's table, then the keyword
    assert agent.config == dataclasses.replace(QLearning(preset="gridmaze").config, seed=9)
    assert agent.config.alpha == 0.5 != QLearning.Config().alpha  # the preset's own
    with pytest.raises(
        ConfigError, match=r"unknown config key 'gama' in SARSA\(\.\.\.\); did you mean gamma"
    ):
        SARSA("FrozenLake-v1", gama=0.9)
    with pytest.raises(ConfigError, match="alpha must be a number"):
        QLearning(preset="gridmaze", alpha="fast")


@pytest.mark.parametrize(
    "name", ["QLearning", "SARSA", "ExpectedSARSA", "DoubleQLearning", "MonteCarlo"]
)
def test_every_tabular_agent_takes_settings_as_keywords(name: str) -> None:
    cls = getattr(markovrl, name)
    agent = cls("FrozenLake-v1", seed=5, gamma=0.5)
    assert (agent.config.seed, agent.config.gamma) == (5, 0.5)


def test_deep_agents_take_settings_as_keywords() -> None:
    pytest.importorskip("jax")
    from markovrl import DQN, PPO

    assert PPO("CartPole-v1", n_steps=128).config.n_steps == 128  # the README's example
    assert DQN("CartPole-v1", buffer_size=5_000).config.buffer_size == 5_000
    with pytest.raises(ConfigError, match="did you mean n_envs"):
        PPO("CartPole-v1", n_env=2)
    # one name for the network's body in every config: a keyword setting, never mistaken
    # for DQN's network argument (a flax module of the user's own)
    assert DQN("CartPole-v1", torso="mlp").config.torso == PPO("CartPole-v1").config.torso


def test_load_finds_the_checkpoint_of_a_run_folder(tmp_path) -> None:
    from markovrl.training import resolve, train

    spec = resolve("sarsa", preset="gridmaze", episodes=300, seed=3)
    summary = train(spec, out=tmp_path / "run", eval_episodes=1)
    agent = markovrl.load(summary["run_dir"])
    assert type(agent).__name__ == "SARSA"
    assert agent.episodes_done == 300
    ckpt = markovrl.load(tmp_path / "run" / "checkpoint")
    np.testing.assert_array_equal(ckpt.q, agent.q)


def test_load_refuses_a_folder_that_is_neither(tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="neither a markovrl run directory"):
        markovrl.load(tmp_path / "empty")
    (tmp_path / "stopped").mkdir()
    (tmp_path / "stopped" / "config.toml").write_text("[run]\nalgo = 'sarsa'\n")
    with pytest.raises(CheckpointError, match="without a checkpoint"):
        markovrl.load(tmp_path / "stopped")
    with pytest.raises(CheckpointError, match="no such"):
        markovrl.load(tmp_path / "missing")


def test_presets_are_loadable_in_python() -> None:
    infos = {p.name: p for p in markovrl.presets()}
    assert infos["cartpole"].env == "CartPole-v1"
    assert infos["gridmaze-coords"].env_kwargs == {"obs": "coords"}
    assert "q-learning" in infos["gridmaze"].algorithms
    cfg = infos["gridmaze"].config("q-learning")
    assert (cfg.alpha, cfg.gamma) == (0.5, 0.9)
    assert "[env]" in markovrl.presets("nature").text()


def test_a_table_answers_only_for_its_states() -> None:
    """A tabular agent's state is a row of Q: an integer as Gymnasium's ``Discrete``
    holds one (Python's, numpy's, a 0-d array) gives ``argmax_a Q(s, a)``; a float, a
    string or ``None`` is refused by name, not rounded to some row."""
    from markovrl import QLearning
    from markovrl.errors import ValidationError

    agent = QLearning("markovrl/GridMaze-v0", preset="gridmaze")
    agent.q[3] = [0.0, 0.0, 5.0, 0.0]  # in state 3 the greedy action is 2
    for s in (3, np.int64(3), np.array(3, dtype=np.int32)):
        assert agent.predict(s, deterministic=True) == (2, None)
    assert agent.predict(np.array([3, 3]), deterministic=True)[0].tolist() == [2, 2]
    for bad in (2.5, 3.0, np.float32(3)):
        with pytest.raises(ValidationError, match=r"is not a state of this table: .* 0\.\.24"):
            agent.predict(bad, deterministic=True)
    for bad in ("3", None):
        with pytest.raises(ValidationError, match=r"is not numbers"):
            agent.predict(bad, deterministic=True)
    with pytest.raises(ValidationError, match=r"state 25 is not in 0\.\.24"):
        agent.predict(25, deterministic=True)


def test_dqn_predict_is_the_argmax_of_q_and_survives_save_load(tmp_path) -> None:
    from markovrl import DQN

    agent = DQN("CartPole-v1", preset="cartpole")
    assert agent.config.learning_rate == pytest.approx(2.3e-3)
    assert tuple(agent.config.net_arch) == (512,)
    agent.learn(1_500)  # past learning_starts (1000): some updates happened
    obs, _ = agent.env.reset(seed=0)
    action, _ = agent.predict(obs, deterministic=True)
    assert action == int(np.argmax(agent.q_values(obs)))
    batch, _ = agent.predict(np.stack([obs, obs]), deterministic=True)
    assert batch.tolist() == [action, action]
    # an observation of another shape, or not numbers, is refused naming the shapes
    from markovrl.errors import ValidationError

    for bad, needle in (
        (
            np.zeros(5),
            r"shape \(5,\) is neither one of .* shape \(4,\) nor a batch of them \(n, 4\)",
        ),
        (np.zeros((2, 5)), r"shape \(2, 5\)"),
        (np.zeros((1, 2, 4)), r"shape \(1, 2, 4\)"),
        ("x", r"observation 'x' is not numbers"),
        (None, r"observation None is not numbers"),
    ):
        with pytest.raises(ValidationError, match=needle):
            agent.predict(bad, deterministic=True)
    agent.save(tmp_path / "dqn")
    again = markovrl.load(tmp_path / "dqn")
    np.testing.assert_allclose(again.q_values(obs), agent.q_values(obs), rtol=1e-6)


def test_what_is_not_one_env_is_refused_by_what_it_is() -> None:
    import gymnasium as gym

    from markovrl import SARSA
    from markovrl.errors import EnvironmentMismatch

    vec = gym.make_vec("FrozenLake-v1", num_envs=2)
    with pytest.raises(
        EnvironmentMismatch, match="not a vector env of 2; it steps one: pass 'FrozenLake-v1'"
    ):
        SARSA(vec)
    for bad, shown in ((5, "int 5"), (gym.Env, "got Env")):
        with pytest.raises(EnvironmentMismatch, match=f"an id such as 'CartPole-v1'.*{shown}"):
            SARSA(bad)


def test_deep_agents_name_n_envs_for_a_vector_env_and_evaluations_check_their_counts() -> None:
    pytest.importorskip("jax")
    import gymnasium as gym

    from markovrl import PPO
    from markovrl.errors import EnvironmentMismatch, ValidationError

    with pytest.raises(EnvironmentMismatch, match="pass 'CartPole-v1' with n_envs=4"):
        PPO(gym.make_vec("CartPole-v1", num_envs=4))
    agent = PPO("Acrobot-v1", n_envs=2, n_steps=8, batch_size=16)
    for episodes, seed, needle in ((2.5, 0, "episodes must be an integer; got 2.5"),
                                   (2, -1, "seed must be an integer in"),
                                   (3, 2**32 - 2, "runs past the largest seed")):  # fmt: skip
        with pytest.raises(ValidationError, match=needle):
            agent.evaluate(episodes=episodes, seed=seed)  # it used to be gymnasium's or numpy's


def test_an_agent_class_loads_a_run_folder_and_finds_its_env(tmp_path) -> None:
    """``QLearning.load("runs/x")`` reads the run's checkpoint/ as ``markovrl.load`` does,
    on the env the run's config.toml names with its keyword arguments (it used to say the
    folder had no state.json, and a checkpoint alone needed env=)."""
    from markovrl import QLearning
    from markovrl.cli import main

    run = tmp_path / "big"
    argv = ["train", "q-learning", "--env", "FrozenLake-v1", "--env-kwargs",
            '{"map_name": "8x8"}', "--episodes", "30", "--out", str(run), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    want = markovrl.load(run)
    for path in (run, run / "checkpoint"):
        agent = QLearning.load(path)
        assert agent.n_states == 64 and agent.episodes_done == 30
        np.testing.assert_array_equal(agent.q, want.q)
    alone = tmp_path / "alone"
    want.save(alone)  # outside any run: the id the checkpoint recorded, FrozenLake's 4x4
    with pytest.raises(CheckpointError, match="was trained with 64 states"):
        QLearning.load(alone)


@pytest.mark.parametrize("name", ["DQN", "PPO", "A2C"])
def test_act_refuses_what_is_not_an_observation_of_the_env(name: str) -> None:
    # a CartPole observation of 3 numbers was read as a batch of three; a FrozenLake state
    # of -1 one-hot-encoded as state 15, 16 as no state at all
    pytest.importorskip("jax")
    cls = getattr(markovrl, name)
    cart = cls("CartPole-v1", seed=0, net_arch=[8])
    with pytest.raises(ValidationError, match=r"shape \(3,\) is neither .* \(4,\)"):
        cart.act(np.zeros(3))
    assert cart.act(np.zeros(4)) in (0, 1) and cart.act([0.0, 0.0, 0.0, 0.0]) in (0, 1)
    actions, _ = cart.predict(np.zeros((2, 4)), deterministic=True)
    assert actions.shape == (2,)
    # a NaN gave DQN its first action and PPO a NaN action; an infinity, text: refused
    for bad in ([0.0, np.nan, 0.0, 0.0], np.array([[0, 0, np.inf, 0], [0, 0, 0, 0]])):
        with pytest.raises(ValidationError, match="holds NaN or an infinity"):
            cart.predict(bad)
    with pytest.raises(ValidationError, match="is not numbers"):
        cart.predict(np.array(["a", "b", "c", "d"]))
    lake = cls("FrozenLake-v1", seed=0, net_arch=[8])
    for bad in (-1, 16, 3.0):
        with pytest.raises(ValidationError, match=r"is not a state of Discrete\(16\)"):
            lake.act(bad)
    assert lake.act(np.int64(3)) == lake.act(3)


def test_a_class_loading_another_algorithms_checkpoint_names_the_one_that_reads_it(tmp_path):
    # three families, three wordings ("a 'q-learning' checkpoint", "a q-learning learner")
    from markovrl.training import resolve, train

    train(resolve("q-learning", "FrozenLake-v1", episodes=20, seed=0), out=tmp_path / "r")
    names = ["SARSA", "MonteCarlo"]
    if importlib.util.find_spec("jax") is not None:
        names += ["DQN", "PPO"]
    for name in names:
        cls = getattr(markovrl, name)
        algo = markovrl.api.AGENT_NAMES[name]
        with pytest.raises(CheckpointError) as err:
            cls.load(tmp_path / "r")
        assert str(err.value) == (
            f"{tmp_path / 'r' / 'checkpoint'} holds a q-learning checkpoint, not {algo}; "
            "QLearning.load or markovrl.load reads it"
        )
    assert type(markovrl.load(tmp_path / "r")).__name__ == "QLearning"
