"""Tabular control: the compiled path equals the generic one, kernels equal markovrl.bellman,
the text's 4.3 numbers, settings validation, environment checks, and checkpoints."""

from __future__ import annotations

import re

import numpy as np
import pytest

from markovrl.bellman import (
    double_q_learning_target,
    expected_sarsa_target,
    q_learning_target,
    sarsa_target,
)
from markovrl.envs.make import make_env
from markovrl.errors import CheckpointError, ConfigError, EnvironmentMismatch, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.policies import Schedule, epsilon_greedy
from markovrl.tabular import (
    SARSA,
    DoubleQLearning,
    ExpectedSARSA,
    MonteCarloConfig,
    MonteCarloControl,
    QLearning,
    TabularConfig,
    kernels,
)
from markovrl.tabular.base import Uniforms, epsilon_greedy_action
from markovrl.tabular.learners import (
    double_q_value,
    expected_sarsa_value,
    q_learning_value,
    sarsa_value,
)
from markovrl.tabular.steppable import steppable_model

LEARNERS = [QLearning, SARSA, ExpectedSARSA, DoubleQLearning, MonteCarloControl]
ENVS = [
    ("markovrl/GridMaze-v0", {}),
    ("markovrl/Grid-v0", {"size": 6, "slippery": 0.2}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}),
    ("CliffWalking-v1", {}),
    ("Taxi-v4", {}),
]


def _train(cls, env_id, kwargs, backend, **cfg_kw):
    env = make_env(env_id, **kwargs)
    base = {"seed": 7, "epsilon": 0.3, "alpha": 0.2, "max_episode_steps": 300}
    base.update(cfg_kw)
    agent = cls(env, cls.Config(backend=backend, **base))
    summary = agent.learn(episodes=60)
    return agent, summary


@pytest.mark.parametrize("cls", LEARNERS, ids=lambda c: c.name)
@pytest.mark.parametrize("env_id,kwargs", ENVS, ids=[e[0] for e in ENVS])
def test_compiled_and_generic_paths_give_the_same_q_table(cls, env_id, kwargs):
    """Tianshou-style: the numba kernel and the slow Python loop, same seed, same Q-table."""
    fast, s_fast = _train(cls, env_id, kwargs, "compiled")
    slow, s_slow = _train(cls, env_id, kwargs, "generic")
    assert s_fast["backend"] == "compiled" and s_slow["backend"] == "generic"
    assert fast.steps_done == slow.steps_done
    np.testing.assert_array_equal(fast.q, slow.q)
    np.testing.assert_array_equal(fast.counts, slow.counts)
    assert fast.rng.random() == slow.rng.random()  # both consumed exactly the same draws


@pytest.mark.parametrize("cls", LEARNERS, ids=lambda c: c.name)
def test_paths_agree_with_schedules_step_budgets_and_one_over_n(cls):
    """A step budget runs the generic path in several calls; double Q's acting table
    ``Q_A + Q_B`` must follow both tables across them."""
    kw = dict(
        epsilon=1.0,
        epsilon_schedule="exponential",
        epsilon_decay=0.97,
        epsilon_end=0.05,
        alpha_schedule="1/N",
    )
    env_id, kwargs = "FrozenLake-v1", {"is_slippery": True}
    out = []
    for backend in ("compiled", "generic"):
        agent = cls(make_env(env_id, **kwargs), cls.Config(seed=3, backend=backend, **kw))
        agent.learn(total_steps=777)  # stops mid-episode
        agent.learn(episodes=20)  # and carries on from a fresh episode
        out.append(agent)
    assert out[0].steps_done == out[1].steps_done
    assert out[0].episodes_done == out[1].episodes_done
    np.testing.assert_array_equal(out[0].q, out[1].q)


def test_auto_backend_picks_compiled_for_known_models_and_generic_otherwise():
    from gymnasium.wrappers import TransformReward

    assert QLearning(make_env("markovrl/GridMaze-v0")).backend == "compiled"
    assert QLearning(make_env("CliffWalking-v1")).backend == "compiled"
    assert QLearning(make_env("Taxi-v4")).backend == "compiled"
    assert QLearning(make_env("Taxi-v4", fickle_passenger=True)).backend == "generic"
    wrapped = TransformReward(make_env("FrozenLake-v1"), lambda r: 2 * r)
    assert QLearning(wrapped).backend == "generic"
    with pytest.raises(ConfigError, match="exact model"):
        QLearning(wrapped, TabularConfig(backend="compiled"))


VALUES = [  # (python v(s'), compiled v(s')) of each TD method
    (q_learning_value, kernels.q_learning_value),
    (sarsa_value, kernels.sarsa_value),
    (expected_sarsa_value, kernels.expected_sarsa_value),
    (double_q_value, kernels.double_q_value),
]


def _values(row_a, row_b, a2, eps, coin):
    """Each method's (v(s'), table) from the generic path and from the compiled one."""
    tables = [[list(row_a)], [list(row_b)]]
    q, qb = np.array([row_a], dtype=float), np.array([row_b], dtype=float)
    m, g, _n = kernels.row_best(q, 0, q.shape[1])
    out = []
    for py, nb in VALUES:
        got_py = py(tables, 0, a2, eps, lambda: coin)
        got_nb = nb(q, qb, 0, a2, m, g, eps, coin)
        assert got_py == tuple(got_nb)
        out.append(got_py)
    return out


def test_each_td_method_is_its_v_next_hand_computed():
    # Q(s', .) = [1, 3, 3, -2], epsilon = 0.4: pi(.|s') = [0.1, 0.7, 0.1, 0.1] (the greedy
    # mass on the first maximum); a' = 3. Double Q: Q_A(s', .) = [0, 5, 1, 0] and
    # Q_B(s', .) = [7, 2, 1, 0]; a coin below 0.5 updates Q_A, selecting with it.
    q_l, sarsa, expected, _ = _values([1.0, 3.0, 3.0, -2.0], [1.0, 3.0, 3.0, -2.0], 3, 0.4, 0.9)
    assert q_l == (3.0, 0) and sarsa == (-2.0, 0)
    assert expected[1] == 0 and expected[0] == pytest.approx(0.1 + 2.1 + 0.3 - 0.2)
    assert _values([0.0, 5.0, 1.0, 0.0], [7.0, 2.0, 1.0, 0.0], 0, 0.4, 0.25)[3] == (2.0, 0)
    assert _values([0.0, 5.0, 1.0, 0.0], [7.0, 2.0, 1.0, 0.0], 0, 0.4, 0.75)[3] == (0.0, 1)


def test_v_next_equals_markovrl_bellman_named_targets():
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b = rng.normal(size=(2, 4)) * 10.0 ** rng.integers(-3, 3)
        a[0] = a[2] = a.max()  # a tie for the maximum
        eps = float(rng.random())
        pi = epsilon_greedy(a[None, :], eps)[0]
        got = _values(a.tolist(), b.tolist(), 2, eps, 0.25)
        assert got[0][0] == q_learning_target(0.0, 1.0, a)
        assert got[1][0] == sarsa_target(0.0, 1.0, a, 2)
        assert got[2][0] == expected_sarsa_target(0.0, 1.0, a, pi)
        assert got[3][0] == double_q_learning_target(0.0, 1.0, b, a)
        m, g, n = kernels.row_best(a[None, :], 0, 4)
        assert (m, g, n) == (a.max(), int(np.argmax(a)), int(np.sum(a == a.max())))


def test_epsilon_greedy_draws_follow_the_protocol_the_kernels_restate():
    """One ``u``; below epsilon the action ``int(u' * A)``; else the greedy action, a tie
    among ``k`` maxima broken by ``int(u' * k)`` (the order the compiled loops draw in)."""
    row = [1.0, 3.0, 0.0, 3.0]  # ties between actions 1 and 3
    for seed in range(50):
        for eps, tie in ((0.0, True), (0.5, True), (0.5, False), (1.0, True)):
            r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
            a = epsilon_greedy_action(row, eps, r1.random, tie)
            if r2.random() < eps:
                want = int(r2.random() * 4)
            else:
                want = (1, 3)[int(r2.random() * 2)] if tie else 1
            assert a == want
            assert r1.random() == r2.random()
            assert a in ((1, 3) if eps == 0.0 else range(4))
    # every action tied: the draw indexes the actions themselves
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    assert epsilon_greedy_action([2.0] * 4, 0.0, r1.random, True) == int(r2.random() * 4)


def test_kernel_transition_draw_matches_tabular_mdp_step():
    P = np.zeros((2, 1, 2))
    P[0, 0] = [0.3, 0.7]
    P[1, 0] = [0.0, 1.0]
    mdp = TabularMDP(P, np.zeros((2, 1)), 0.9)
    cum = np.cumsum(mdp.P.data)
    cum[2:] = mdp.P.data[2:]
    for seed in range(20):
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        s2, _, _ = mdp.step(0, 0, r1)
        k = kernels.draw_entry(cum, 0, 2, r2, 0)
        assert mdp.P.indices[k] == s2
        assert r1.random() == r2.random()


def test_block_drawn_uniforms_are_the_generators_own_stream_and_rewind_exactly():
    for used in (0, 1, 7, 8, 9, 20):  # within a block, at its end, across blocks
        rng, ref = np.random.default_rng(5), np.random.default_rng(5)
        u = Uniforms(rng, block=8)
        got = [u.next() for _ in range(used)]
        u.close()
        assert got == [ref.random() for _ in range(used)]
        assert rng.random() == ref.random()  # as if each number had been drawn alone


def test_deterministic_models_step_without_draws_as_the_grid_does():
    maze = steppable_model(make_env("markovrl/GridMaze-v0"))[0]
    slip = steppable_model(make_env("markovrl/Grid-v0", size=6, slippery=0.2))[0]
    cliff = steppable_model(make_env("CliffWalking-v1"))[0]
    assert maze is not None and slip is not None and cliff is not None
    assert maze.deterministic and not slip.deterministic
    assert not cliff.deterministic  # toy-text draws for every step, one-entry rows too
    S, A = maze.n_states, maze.n_actions
    np.testing.assert_array_equal(maze.indptr, np.arange(S * A + 1))  # entry s*A+a is the step


def test_toy_text_model_is_the_raw_transition_list():
    env = make_env("FrozenLake-v1", is_slippery=True)
    m, why = steppable_model(env)
    assert m is not None, why
    assert m.rule == 1 and m.reset_draws and m.time_limit == 100
    u = env.unwrapped
    assert m.indptr[-1] == sum(len(u.P[s][a]) for s in range(16) for a in range(4))


# ---------------------------------------------------------------- the text's example (4.3)
def test_the_texts_three_numbers_from_the_real_update():
    env = make_env("markovrl/GridMaze-v0")
    agent = QLearning(env, TabularConfig(alpha=0.5, gamma=0.9, epsilon=0.0))
    assert np.all(agent.q == 0.0) and agent.q.shape == (25, 4)  # R^{25 x 4}, zeros
    env.reset(seed=0)
    s2, r, term, _, _ = env.step(3)  # right
    assert (s2, r, term) == (1, 1.0, False)
    u1 = agent.update(0, 3, r, s2, term)
    assert (u1.target, u1.error, u1.value) == (1.0, 1.0, 0.5)
    s3, r, term, _, _ = env.step(1)  # down, into the bomb
    assert (s3, r, term) == (6, -100.0, True)
    assert agent.update(1, 1, r, s3, term).value == -50.0
    env.reset()
    assert agent.act(0) == 3  # greedy: argmax [0, 0, 0, 0.5] is right
    s2, r, term, _, _ = env.step(3)
    assert agent.update(0, 3, r, s2, term).value == 0.75


def test_policy_extraction_and_q_table_persist_across_learn_calls():
    agent = QLearning(make_env("markovrl/GridMaze-v0"), TabularConfig(seed=1))
    agent.learn(episodes=50)
    q1 = agent.q.copy()
    pi = agent.policy()
    assert pi.shape == (25, 4) and np.allclose(pi.sum(axis=1), 1.0)
    np.testing.assert_array_equal(pi.argmax(axis=1), agent.greedy_actions())
    agent.learn(episodes=1)
    assert agent.episodes_done == 51
    assert np.count_nonzero(agent.q != q1) <= 100  # one episode changes at most its own pairs


def test_epsilon_schedules_follow_policies_schedule():
    cfg = TabularConfig(
        epsilon=1.0, epsilon_schedule="linear", epsilon_end=0.1, epsilon_duration=10
    )
    agent = QLearning(make_env("markovrl/GridMaze-v0"), cfg)
    sched = Schedule("linear", 1.0, 0.1, duration=10)
    assert [agent.epsilon_at(e) for e in range(12)] == [sched(e) for e in range(12)]
    assert agent.epsilon_at(100) == pytest.approx(0.1)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kw,match",
    [
        ({"alpha": 0.0}, "alpha=0.0 is outside \\(0, 1\\]"),
        ({"alpha": 1.5}, "alpha=1.5"),
        ({"epsilon": -0.1}, "epsilon=-0.1 is outside \\[0, 1\\]"),
        ({"gamma": 1.2}, "gamma=1.2"),
        ({"epsilon_schedule": "cosine"}, "epsilon_schedule"),
        ({"alpha_schedule": "1/t"}, "alpha_schedule"),
        ({"backend": "gpu"}, "backend"),
    ],
)
def test_bad_settings_are_refused_by_name(kw, match):
    with pytest.raises(ConfigError, match=match):
        TabularConfig(**kw)


def test_monte_carlo_config_defaults_to_sample_averages():
    cfg = MonteCarloConfig()
    assert cfg.alpha_schedule == "1/N" and cfg.visit == "first"
    with pytest.raises(ConfigError, match="visit"):
        MonteCarloConfig(visit="sometimes")


def test_non_discrete_spaces_are_refused_with_a_pointer_to_dqn():
    with pytest.raises(EnvironmentMismatch, match=r"Box.*dqn"):
        QLearning(make_env("CartPole-v1"))
    with pytest.raises(EnvironmentMismatch, match="action space"):
        SARSA(make_env("Pendulum-v1"))


def test_non_positive_budgets_are_refused():
    agent = QLearning(make_env("markovrl/GridMaze-v0"))
    for kw in ({"episodes": 0}, {"total_steps": -5}, {}):
        with pytest.raises(ValidationError):
            agent.learn(**kw)


# ---------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("cls", LEARNERS, ids=lambda c: c.name)
def test_save_and_load_give_the_same_greedy_actions(cls, tmp_path):
    env = make_env("FrozenLake-v1", is_slippery=True)
    agent = cls(env, cls.Config(seed=2, epsilon=0.5))
    agent.learn(episodes=300)
    path = agent.save(tmp_path / "ckpt")
    back = cls.load(path, env=make_env("FrozenLake-v1", is_slippery=True))
    np.testing.assert_array_equal(back.q, agent.q)
    np.testing.assert_array_equal(back.greedy_actions(), agent.greedy_actions())
    assert [back.act(s) for s in range(16)] == [agent.act(s) for s in range(16)]
    assert back.episodes_done == agent.episodes_done and back.config == agent.config
    assert back.rng.random() == agent.rng.random()
    back.learn(episodes=5)  # and it trains on


def test_loading_into_the_wrong_environment_is_refused(tmp_path):
    agent = QLearning(make_env("FrozenLake-v1"))
    path = agent.save(tmp_path / "ckpt")
    with pytest.raises(CheckpointError, match="16 states"):
        QLearning.load(path, env=make_env("markovrl/GridMaze-v0"))
    with pytest.raises(CheckpointError, match="q-learning"):
        SARSA.load(path, env=make_env("FrozenLake-v1"))


def test_learn_logs_distance_to_q_star_that_shrinks(tmp_path):
    from markovrl.runs import Run, read_metrics

    run = Run.create("q-learning", "GridMaze", out=tmp_path / "run", tensorboard=False)
    agent = QLearning(
        make_env("markovrl/GridMaze-v0"), TabularConfig(alpha=0.5, epsilon=0.3, gamma=0.9)
    )
    summary = agent.learn(episodes=10_000, run=run)
    run.close()
    rows = read_metrics(tmp_path / "run")
    assert len(rows) == 100
    assert {"truth/q_error_inf", "truth/v_greedy_s0", "truth/v_star_s0"} <= set(rows[0])
    assert rows[-1]["truth/q_error_inf"] < rows[0]["truth/q_error_inf"]
    # the text's optimum: V*(0) at gamma 0.9, and the learned greedy policy attains it
    assert summary["v_greedy_s0"] == pytest.approx(summary["v_star_s0"], abs=1e-6)


def test_periodic_evaluation_logs_without_touching_training_streams(tmp_path):
    """eval_every adds eval/mean_return rows, and the learned Q-table is the one training alone gives."""
    from markovrl.envs.make import make_env
    from markovrl.runs import Run, read_metrics
    from markovrl.tabular import QLearning
    from markovrl.tabular.config import TabularConfig

    def learn(eval_every: int) -> tuple[np.ndarray, list[dict]]:
        agent = QLearning(
            make_env("markovrl/GridMaze-v0"), TabularConfig(seed=3, eval_every=eval_every)
        )
        run = Run(tmp_path / f"r{eval_every}", tensorboard=False)
        agent.learn(episodes=600, run=run)
        run.close()
        return agent.q, read_metrics(run.path)

    q_plain, _ = learn(0)
    q_eval, rows = learn(200)
    np.testing.assert_array_equal(q_plain, q_eval)
    evals = [r["eval/mean_return"] for r in rows if not np.isnan(r.get("eval/mean_return", np.nan))]
    assert len(evals) == 3
    sps = "time/steps_per_second"
    train_rows = [r for r in rows if not np.isnan(r.get("train/episodes", np.nan))]
    assert len(train_rows) == 100  # every 6 episodes; an evaluation between has a row of its own
    assert all(np.isfinite(r[sps]) and r[sps] > 0 for r in train_rows)
    assert all(np.isfinite(r["train/mean_q"]) for r in train_rows)


def test_a_short_compiled_run_takes_a_few_kernel_calls_and_their_sizes_change_nothing():
    # calls are sized from the time the last one took (numba cannot be interrupted, so a
    # call must stay well under a second); a run of 300k steps on the maze takes
    # milliseconds, and doubling from 16 episodes spent it in a dozen calls. However the
    # episodes are cut into calls, the tables and counters are those of one call.
    sizes: list[int] = []

    def learner() -> QLearning:
        agent = QLearning(make_env("markovrl/GridMaze-v0"), TabularConfig(alpha=0.1, gamma=0.9,
                          epsilon=0.1, backend="compiled", log_every=10**9, seed=3))  # fmt: skip
        return agent

    a = learner()
    chunk = a._compiled_chunk

    def counted(n: int, max_steps: int):  # type: ignore[no-untyped-def]
        sizes.append(n)
        return chunk(n, max_steps)

    a._compiled_chunk = counted  # type: ignore[method-assign]
    a.learn(total_steps=300_000)
    assert len(sizes) <= 4, sizes
    b = learner()
    b._call_episodes = 7  # another cut into calls, the same episodes
    b.learn(total_steps=300_000)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.counts, b.counts)
    assert (a.episodes_done, a.steps_done) == (b.episodes_done, b.steps_done)


@pytest.mark.parametrize("cls", [QLearning, SARSA, ExpectedSARSA, DoubleQLearning])
def test_update_refuses_what_would_index_or_poison_the_table(cls):
    # a negative state or action indexes the table from its end, a NaN reward spreads
    # through every later target: each is refused by name, and the table is untouched
    agent = cls("FrozenLake-v1", seed=0)
    before = agent.q.copy()
    for args, needle in [
        ((-1, 0, 1.0, 1, False), "state -1 is not in 0..15"),
        ((0, 4, 1.0, 1, False), "action 4 is not in 0..3"),
        ((0, -1, 1.0, 1, False), "action -1 is not in 0..3"),
        ((0, 0, 1.0, 16, False), "state 16 is not in 0..15"),
        ((0, 0, float("nan"), 1, False), "a reward is a finite number"),
        ((0, True, 1.0, 1, False), "action True is not an action"),
    ]:
        with pytest.raises(ValidationError, match=re.escape(needle)):
            agent.update(*args)
    assert np.array_equal(agent.q, before)
    agent.update(np.int64(0), np.int32(1), np.float32(-1.0), np.int64(4), False, alpha=0.5)
    changed = np.argwhere(agent.q != before)  # numpy's integers are states and actions too
    assert changed.tolist() == [[0, 1]] and agent.q[0, 1] < 0


@pytest.mark.parametrize("cls", [QLearning, DoubleQLearning, MonteCarloControl])
def test_a_q_table_set_by_hand_is_the_learners_shape_and_finite(cls):
    agent = cls("FrozenLake-v1", seed=0)
    with pytest.raises(ValidationError, match=r"shape \(16, 4\).*got \(25, 4\)"):
        agent.q = np.zeros((25, 4))
    with pytest.raises(ValidationError, match=r"Q\(2, 3\) is inf"):
        agent.q = np.where(np.arange(64).reshape(16, 4) == 11, np.inf, 0.0)
    table = np.arange(64.0).reshape(16, 4)
    agent.q = table
    table[0, 0] = -7.0  # the learner holds a copy
    assert agent.q[0, 0] == 0.0 and agent.greedy_actions()[0] == 3


def test_a_monte_carlo_episode_is_states_actions_and_rewards_alike():
    agent = MonteCarloControl("FrozenLake-v1", seed=0)
    with pytest.raises(ValidationError, match="got 2, 1 and 2"):
        agent.update_episode([0, 1], [0], [1.0, 2.0])
    with pytest.raises(ValidationError, match=re.escape("action -1 is not in 0..3")):
        agent.update_episode([0], [-1], [1.0])
    assert not agent.q.any()
