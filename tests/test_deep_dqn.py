"""Deep Q-Learning (text section 5): learning to the DP optimum, mechanics, determinism, resume."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import flax.linen as nn
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from markovrl.bellman import bellman_optimality_q
from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.deep.fast.dqn import batches_per_slice
from markovrl.envs.make import make_env
from markovrl.errors import CheckpointError, ConfigError, EnvironmentMismatch, TrainingDiverged
from markovrl.runs import Run

SMALL = {"net_arch": (32,), "batch_size": 16, "buffer_size": 2000, "learning_starts": 50}


def leaves_equal(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


def q_star(mdp) -> np.ndarray:
    q = np.zeros((mdp.n_states, mdp.n_actions))
    for _ in range(400):
        q = bellman_optimality_q(mdp.r, mdp.gamma, mdp.P, q, mdp.terminal)
    return q


# --------------------------------------------------------------------------- learning
def test_one_hot_dqn_reaches_the_dp_optimal_policy_on_gridmaze() -> None:
    """Q(s, . ; theta) on one-hot states, greedy in every non-terminal state = argmax Q*."""
    env = make_env("markovrl/GridMaze-v0", gamma=0.9)
    mdp = env.unwrapped.mdp
    q = q_star(mdp)
    # a positive reward scale leaves the optimal policy unchanged and keeps Q near 10
    scaled = gymnasium.wrappers.TransformReward(env, lambda r: r / 100.0)
    cfg = DQNConfig(
        seed=1,
        gamma=0.9,
        learning_rate=3e-3,
        net_arch=(64,),
        batch_size=64,
        buffer_size=10_000,
        learning_starts=500,
        train_freq=4,
        gradient_steps=8,
        target_update_interval=100,
        exploration_fraction=0.5,
        exploration_final_eps=0.1,
        loss="squared",
    )
    agent = DQN(scaled, cfg)
    agent.learn(6000)
    states = np.flatnonzero(~mdp.terminal)
    greedy = agent.act(states)
    assert np.all(q[states, greedy] >= q.max(axis=1)[states] - 1e-9), (greedy, q[states].argmax(1))
    # and the greedy episode from the start reaches the goal
    assert agent.evaluate(episodes=1).returns[0] == pytest.approx(
        100 * 0 + sum([0.01] * 7) + 10.0, rel=1e-6
    )


# --------------------------------------------------------------------------- errors
def test_box_action_space_is_refused_by_name() -> None:
    with pytest.raises(EnvironmentMismatch) as err:
        DQN(make_env("Pendulum-v1"))
    assert (
        str(err.value)
        == "DQN needs a Discrete action space; Pendulum-v1 has Box(-2.0, 2.0, (1,), float32)"
    )


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"learning_rate": -1e-3}, "learning_rate"),
        ({"batch_size": 64, "buffer_size": 32}, "batch_size 64 is larger than buffer_size 32"),
        ({"tau": 0.0}, "tau"),
        ({"exploration_fraction": 0.0}, "exploration_fraction"),
    ],
)
def test_bad_config_is_refused(kwargs, needle) -> None:
    with pytest.raises(ConfigError, match=needle):
        DQNConfig(**kwargs)


def test_learning_starts_beyond_the_run_is_refused() -> None:
    agent = DQN(make_env("CartPole-v1"), DQNConfig(**{**SMALL, "learning_starts": 500}))
    with pytest.raises(ConfigError, match="learning_starts 500 is beyond the run of 300 steps"):
        agent.learn(300)
    assert agent.num_timesteps == 0


# --------------------------------------------------------------------------- rigged network
class RiggedQ(nn.Module):
    """argmax_a Q(s, a) is always 0, whatever the (trainable) weights."""

    n_actions: int = 2

    @nn.compact
    def __call__(self, x):
        x = x.reshape((x.shape[0], -1)).astype(jnp.float32)
        bias = jnp.zeros(self.n_actions).at[0].set(100.0)
        return 1e-3 * nn.Dense(self.n_actions)(x) + bias


def rigged(total: int, **over) -> DQN:
    env = make_env("CartPole-v1", max_episode_steps=25)
    cfg = DQNConfig(
        **{
            **SMALL,
            "batch_size": 8,
            "train_freq": 4,
            "gradient_steps": 2,
            "target_update_interval": 6,
            **over,
        }
    )
    agent = DQN(env, cfg, network=RiggedQ())
    if total:
        agent.learn(total)
    return agent


def test_rigged_learning_starts_epsilon_schedule_and_counts() -> None:
    T, ls = 400, 50
    agent = rigged(T, exploration_fraction=0.5, exploration_final_eps=0.0)
    eps = [agent.epsilon(t, T) for t in (0, 100, 150, 200, 300)]
    assert eps == [1.0, 0.5, 0.25, 0.0, 0.0]
    actions = agent.buffer.actions[:T, 0]
    assert actions[:ls].any()  # uniform random before learning starts
    assert not actions[200:].any()  # epsilon = 0: always the rigged argmax 0
    # between, a random action is 1 with probability eps/2
    expected = sum(agent.epsilon(t, T) / 2 for t in range(ls, 200))
    assert abs(actions[ls:200].sum() - expected) < 4 * np.sqrt(expected)
    # training phases every 4 steps once num_timesteps > learning_starts: t = 52, 56, ..., 400
    assert agent.n_updates == 2 * len(range(52, T + 1, 4))
    # buffer counts: every step stored once; ends split into terminated and truncated
    assert len(agent.buffer) == T and agent.buffer.pos == T
    term = agent.buffer.terminated[:T, 0]
    trunc = agent.buffer.truncated[:T, 0]
    assert term.sum() + trunc.sum() == agent.episodes
    assert trunc.sum() > 0 and term.sum() > 0
    s = agent.buffer.gather(np.arange(T))
    np.testing.assert_allclose(s.discounts[trunc], 0.99, rtol=1e-6)  # bootstraps
    np.testing.assert_array_equal(s.discounts[term], 0.0)


def test_rigged_target_network_is_copied_every_c_updates() -> None:
    flat = {"exploration_initial_eps": 0.3, "exploration_final_eps": 0.3}
    a = rigged(72, **flat)  # phases at 52..72: 6 phases, 12 updates = 2 C
    b = rigged(80, **flat)  # 16 updates: the last copy was at update 12
    assert a.n_updates == 12 and b.n_updates == 16
    assert leaves_equal(a.target_params, a.params)
    assert leaves_equal(b.target_params, a.params)
    assert not leaves_equal(b.target_params, b.params)


@pytest.mark.parametrize("tau", [1.0, 0.5])
def test_theta_minus_follows_theta_at_every_c_th_update_only(tau: float) -> None:
    """Counted in updates (MinAtar's DQN), theta- <- tau theta + (1 - tau) theta- at updates
    C, 2C, ... and stays put at every other one (C = 3, seven updates of plain SGD)."""
    import optax

    from markovrl.deep import losses
    from markovrl.deep.dqn import update_fn

    def loss_fn(params, target, b, q_next):  # type: ignore[no-untyped-def]
        err = params["w"] - b
        return jnp.sum(err**2), err

    one = jax.jit(
        update_fn(
            loss_fn, optax.sgd(0.1), lambda t, p: losses.polyak_update(t, p, tau), True, True, 3
        )
    )
    b = jnp.array([1.0, -2.0])
    params, target = {"w": jnp.zeros(2)}, {"w": jnp.array([5.0, 5.0])}
    state = (params, target, optax.sgd(0.1).init(params), jnp.int32(0))
    for n in range(1, 8):
        before = np.asarray(state[1]["w"])
        state, _ = one(state, (b, None))
        theta, theta_minus = np.asarray(state[0]["w"]), np.asarray(state[1]["w"])
        if n % 3 == 0:
            np.testing.assert_array_equal(theta_minus, tau * theta + (1 - tau) * before)
        else:
            np.testing.assert_array_equal(theta_minus, before)
    assert int(state[3]) == 7


def test_without_target_network_the_target_is_theta() -> None:
    flat = {"exploration_initial_eps": 0.3, "exploration_final_eps": 0.3, "target_network": False}
    a = rigged(80, **flat)
    untrained = rigged(0, **flat)  # the same seed before any update: theta-minus at init
    assert a.n_updates > 0 and untrained.n_updates == 0
    assert leaves_equal(a.target_params, untrained.params)  # theta-minus never copied
    assert not leaves_equal(a.target_params, a.params)


# --------------------------------------------------------------------------- determinism, save, resume
def cartpole_agent(**over) -> DQN:
    cfg = DQNConfig(
        **{
            **SMALL,
            "train_freq": 4,
            "gradient_steps": 2,
            "target_update_interval": 20,
            "seed": 7,
            **over,
        }
    )
    return DQN(make_env("CartPole-v1"), cfg)


@pytest.mark.parametrize("double_q", [False, True])
def test_a_phase_with_its_targets_computed_at_once_makes_the_same_updates(double_q: bool) -> None:
    """theta- is fixed within a phase (copied at env steps): Q(s', . ; theta-) for all of the
    phase's minibatches at once gives the updates of computing it minibatch by minibatch."""
    from markovrl.deep.dqn_update import functions as _functions

    agent = cartpole_agent(
        target_update_unit="env_steps", gradient_steps=24, batch_size=48, double_q=double_q
    )
    agent.learn(300)
    cfg = agent.config
    args = (agent.net, agent.one_hot, cfg.loss, double_q, True)
    rest = (float(cfg.tau), cfg.optimizer, float(cfg.learning_rate), float(cfg.max_grad_norm))
    at_once = _functions(*args, False, cfg.target_update_interval, *rest)["train_phase"]
    one_by_one = _functions(*args, True, 10**9, *rest)["train_phase"]  # never copied
    batch = agent.buffer.sample(np.random.default_rng(0), 48, n_batches=24)
    agent.target_params = jax.tree.map(lambda x: x * 0.9, agent.params)  # theta- != theta
    state = agent._device_state()
    (p1, t1, _, _), (l1, d1) = at_once(state, batch)
    (p2, t2, _, _), (l2, d2) = one_by_one(state, batch)
    assert leaves_equal(t1, state[1]) and leaves_equal(t2, state[1])
    np.testing.assert_allclose(np.asarray(l1), np.asarray(l2), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(np.asarray(d1), np.asarray(d2), rtol=1e-4, atol=1e-5)
    for a, b in zip(jax.tree.leaves(p1), jax.tree.leaves(p2), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    assert not leaves_equal(p1, state[0])  # it did learn


@pytest.mark.parametrize(
    ("g", "rows", "want"), [(128, 64, 16), (1, 64, 1), (3, 64, 3), (7, 300, 1), (6, 2000, 1)]
)
def test_target_slices_divide_the_phase(g: int, rows: int, want: int) -> None:
    per = batches_per_slice(g, rows)
    assert per == want and g % per == 0


def test_same_seed_same_actions_and_weights() -> None:
    a, b = cartpole_agent(), cartpole_agent()
    a.learn(600)
    b.learn(600)
    np.testing.assert_array_equal(a.buffer.actions, b.buffer.actions)
    assert leaves_equal(a.params, b.params) and leaves_equal(a.opt_state, b.opt_state)
    c = cartpole_agent(seed=8)
    c.learn(600)
    assert not np.array_equal(a.buffer.actions, c.buffer.actions)


@pytest.mark.parametrize("dueling", [False, True])
def test_the_greedy_action_taken_on_the_host_is_argmax_of_the_network(dueling: bool) -> None:
    """Acting reads theta on the host (compiled for a few rows); Q(s, .; theta) is the device's."""
    a = cartpole_agent(dueling=dueling)
    a.learn(600)
    obs = np.random.default_rng(1).normal(size=(40, 4)).astype(np.float32)
    want = a.q_values(obs).argmax(axis=1)
    np.testing.assert_array_equal(a.act(obs), want)
    assert [a.act(o) for o in obs] == want.tolist()  # one observation at a time
    assert len(set(want.tolist())) == 2  # both actions occur: the check can tell them apart


def test_save_load_same_greedy_actions_and_training_continues(tmp_path: Path) -> None:
    a = cartpole_agent()
    a.learn(600)
    path = a.save(tmp_path / "ckpt")
    b = DQN.load(path, env=make_env("CartPole-v1"))
    obs = np.random.default_rng(0).normal(size=(64, 4)).astype(np.float32)
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))
    assert b.num_timesteps == 600 and b.n_updates == a.n_updates
    b.learn(300)  # 300 more, as Stable-Baselines3's learn trains
    assert b.num_timesteps == 900 and b.n_updates > a.n_updates
    assert not leaves_equal(a.params, b.params)


@pytest.mark.parametrize(
    "over", [{}, {"double_q": True, "n_step": 3, "prioritized": True, "dueling": True}]
)
def test_resume_is_identical_to_an_uninterrupted_run(tmp_path: Path, over) -> None:
    """N steps, save, load, N more steps: the same weights as 2N steps in one go."""
    total, half = 800, 400
    whole = cartpole_agent(**over)
    whole.learn(total)
    first = cartpole_agent(**over)
    first.learn(total, callbacks=[lambda step, m: step < half])
    assert first.num_timesteps == half
    path = first.save(tmp_path / "ckpt")
    second = DQN.load(path, env=make_env("CartPole-v1"))
    second.learn(total - half)  # learn(N) trains N more steps
    assert second.num_timesteps == total
    assert leaves_equal(whole.params, second.params)
    assert leaves_equal(whole.target_params, second.target_params)
    assert leaves_equal(whole.opt_state, second.opt_state)
    np.testing.assert_array_equal(whole.buffer.actions, second.buffer.actions)
    assert whole.episodes == second.episodes


def test_sigterm_checkpoints_then_stops(tmp_path: Path) -> None:
    agent = cartpole_agent()
    run = Run(tmp_path / "run", tensorboard=False)

    def kill(step: int, _m: dict) -> bool:
        if step == 300:
            os.kill(os.getpid(), signal.SIGTERM)
        return True

    from markovrl.engine import Budget, run_learner

    summary = run_learner(agent, run, Budget(steps=1000), eval_episodes=2, callbacks=[kill])
    assert summary["interrupted"] and summary["signal"] == "SIGTERM" and summary["eval"] is None
    again = DQN.load(tmp_path / "run" / "checkpoint", env=make_env("CartPole-v1"))
    assert again.num_timesteps == 300
    assert signal.getsignal(signal.SIGTERM) is not None


def test_corrupted_checkpoint_is_refused(tmp_path: Path) -> None:
    a = cartpole_agent()
    a.learn(200)
    path = a.save(tmp_path / "ckpt")
    f = path / "arrays.safetensors"
    f.write_bytes(f.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="truncated"):
        DQN.load(path, env=make_env("CartPole-v1"))


def test_divergence_stops_with_the_step_named(tmp_path: Path) -> None:
    agent = cartpole_agent(learning_rate=1e30, max_grad_norm=0.0, loss="squared", log_interval=100)
    run = Run(tmp_path / "run", tensorboard=False)
    with pytest.raises(
        TrainingDiverged,
        match=r"loss became (inf|nan) at step \d+ \(update \d+\); the last finite loss was",
    ):
        agent.learn(2000, run=run)
