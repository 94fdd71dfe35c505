"""PPO: the DP-optimal policy on the text's maze, the Gaussian policy, determinism, save/load, resume, CLI."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("jax")

import jax

from markovrl.cli import main
from markovrl.deep.losses import gaussian_entropy, gaussian_log_prob
from markovrl.deep.ppo import PPO, PPOConfig
from markovrl.envs.make import make_env


def small(**kw: object) -> PPOConfig:
    base = dict(n_envs=4, n_steps=32, batch_size=64, n_epochs=2, net_arch=(32,))
    base.update(kw)
    return PPOConfig(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_greedy_policy_on_the_text_maze_is_dp_optimal_with_the_preset(seed: int) -> None:
    """GridMaze-v0 (bombs end the episode at -100, the goal pays +1000, gamma 0.99):
    from the start, PPO's greedy action is optimal by Q* at every state it visits, and
    its discounted return is V*(start), the value iteration optimum."""
    from markovrl.planning.truth import GroundTruth
    from markovrl.training import resolve

    spec = resolve("ppo", preset="gridmaze", seed=seed)
    assert spec.env_id == "markovrl/GridMaze-v0"
    env = make_env(spec.env_id)
    truth = GroundTruth(env.unwrapped.mdp)  # type: ignore[attr-defined]
    gamma = truth.mdp.gamma
    assert spec.config.gamma == gamma  # PPO learns for the discount DP solves for
    agent = PPO(env, spec.config)
    agent.learn(spec.steps)
    q = truth.q_star
    e = make_env(spec.env_id)
    s, info = e.reset(seed=0)
    start, ret, discount, path = int(s), 0.0, 1.0, [int(s)]
    for _ in range(100):
        a = agent.act(s)
        assert q[s, a] >= q[s].max() - 1e-6, (
            f"seed {seed}: state {s} ({path}): PPO picks {a}, Q* = {q[s]}"
        )
        s, r, terminated, truncated, info = e.step(a)
        ret += discount * float(r)
        discount *= gamma
        path.append(int(s))
        if terminated or truncated:
            break
    assert info["is_success"], f"seed {seed}: the greedy path {path} does not reach the goal"
    assert ret == pytest.approx(truth.v_star[start], rel=1e-9)


def test_same_seed_same_weights_and_actions() -> None:
    a = PPO(make_env("CartPole-v1"), small(seed=3))
    b = PPO(make_env("CartPole-v1"), small(seed=3))
    a.learn(256)
    b.learn(256)
    for x, y in zip(
        jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(b.params), strict=False
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = PPO(make_env("CartPole-v1"), small(seed=4))
    leaves = zip(
        jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(c.params), strict=False
    )
    assert any(not np.array_equal(np.asarray(x), np.asarray(y)) for x, y in leaves)


def test_save_load_same_actions_and_resume_continues(tmp_path: Path) -> None:
    agent = PPO(make_env("CartPole-v1"), small(seed=1, normalize_obs=True))
    agent.learn(256)
    agent.save(tmp_path / "ckpt")
    loaded = PPO.load(tmp_path / "ckpt")
    assert loaded.steps == 256 and loaded.updates == agent.updates
    obs = np.random.default_rng(0).normal(size=(50, 4)).astype(np.float32)
    assert [agent.act(o) for o in obs] == [loaded.act(o) for o in obs]
    np.testing.assert_array_equal(loaded.obs_rms.mean, agent.obs_rms.mean)  # type: ignore[union-attr]
    before = [np.asarray(x).copy() for x in jax.tree_util.tree_leaves(loaded.params)]
    out = loaded.learn(256)  # 256 more: two more rollouts of 128 steps, to 512
    assert out["steps"] == 512 and loaded.updates == agent.updates + 2
    after = jax.tree_util.tree_leaves(loaded.params)
    assert any(not np.array_equal(x, np.asarray(y)) for x, y in zip(before, after, strict=False))


def test_gaussian_policy_on_pendulum_stays_in_the_box() -> None:
    mean, log_std = np.array([0.3, -1.0]), np.array([-0.5, 0.2])
    a = np.array([0.1, 0.4])
    sd = np.exp(log_std)
    want = np.sum(-0.5 * ((a - mean) / sd) ** 2 - np.log(sd) - 0.5 * np.log(2 * np.pi))
    assert float(gaussian_log_prob(mean, log_std, a)) == pytest.approx(want, rel=1e-5)
    assert float(gaussian_entropy(log_std)) == pytest.approx(
        np.sum(0.5 * np.log(2 * np.pi * np.e * sd**2)), rel=1e-5
    )
    agent = PPO(make_env("Pendulum-v1"), small(seed=0, log_std_init=1.0))
    out = agent.learn(128)
    assert out["steps"] == 128 and not agent.discrete
    acts = [agent.act(np.array([1.0, 0.0, 8.0]), explore=True) for _ in range(30)]
    assert all(-2.0 <= float(x[0]) <= 2.0 for x in acts)
    assert any(abs(float(x[0])) == 2.0 for x in acts)  # std e^1: some samples are clipped


def _train(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["train", "ppo", *argv])
    captured = capsys.readouterr()
    return code, captured.out + captured.err


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--learning-rate", "-0.1"], "learning_rate"),
        (["--learning-rate", "0"], "learning_rate"),
        (["--batch-size", "100"], "does not divide the rollout"),
        (["--clip-range", "0"], "clip_range"),
        (["--gae-lambda", "1.5"], "gae_lambda"),
        (["--reward-scale", "0"], "reward_scale"),
        (["--torso", "nature_cnn"], "nature_cnn needs image observations"),
    ],
)
def test_cli_refuses_bad_settings_before_training(
    flags: list[str], named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code, text = _train(
        ["--env", "CartPole-v1", "--steps", "64", "--out", str(out), *flags], capsys
    )
    assert code == 2 and "error:" in text and named in text
    assert "Traceback" not in text and not (out / "metrics.csv").exists()


def test_an_action_space_it_cannot_handle_is_refused_by_name() -> None:
    import gymnasium

    from markovrl.errors import EnvironmentMismatch

    env = make_env("CartPole-v1")
    env.action_space = gymnasium.spaces.MultiDiscrete([2, 2])
    with pytest.raises(EnvironmentMismatch, match="MultiDiscrete"):
        PPO(env, small())


def test_cli_train_preset_then_resume_then_eval(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    set_small = ["--n-envs", "4", "--n-steps", "32", "--batch-size", "64", "--n-epochs", "2"]
    code, text = _train(
        ["--preset", "cartpole", "--steps", "128", "--out", str(out), "--json", "--quiet",
         "--eval-episodes", "1", *set_small],
        capsys,
    )  # fmt: skip
    assert code == 0, text
    summary = json.loads(text.strip().splitlines()[-1])
    assert summary["steps"] == 128
    assert (out / "checkpoint" / "arrays.safetensors").exists()
    assert (out / "metrics.csv").read_text().startswith("step,")
    code, text = _train(
        ["--resume", str(out), "--steps", "256", "--json", "--quiet", "--eval-episodes", "1"],
        capsys,
    )
    assert code == 0, text
    assert json.loads(text.strip().splitlines()[-1])["steps"] == 256
    assert main(["eval", str(out), "--episodes", "2", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert ev["algo"] == "ppo" and ev["episodes"] == 2 and ev["mean_return"] >= 8


def _logged(row: dict[str, Any], name: str) -> bool:
    """A metrics.csv cell that holds a number (rows of other kinds leave it empty: NaN)."""
    v = row.get(name)
    return isinstance(v, float) and not np.isnan(v)


def test_run_logs_episodes_losses_kl_rate_and_periodic_eval(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from markovrl.runs import read_metrics

    ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    out = tmp_path / "run"
    code, text = _train(
        ["--env", "CartPole-v1", "--steps", "1024", "--out", str(out), "--quiet", "--json",
         "--n-envs", "4", "--n-steps", "32", "--batch-size", "64", "--n-epochs", "2",
         "--log-interval", "256", "--eval-every", "512", "--periodic-eval-episodes", "2",
         "--eval-episodes", "1"],
        capsys,
    )  # fmt: skip
    assert code == 0, text
    rows = read_metrics(out)
    train_rows = [r for r in rows if _logged(r, "train/policy_loss")]
    eval_rows = [r for r in rows if _logged(r, "eval/mean_return")]
    assert [int(r["step"]) for r in train_rows] == [256, 512, 768, 1024]
    assert [int(r["step"]) for r in eval_rows] == [512, 1024]
    for r in train_rows:
        # CartPole pays 1 per step: an episode's return is its length
        assert r["train/episode_return"] == pytest.approx(r["train/episode_length"])
        assert r["train/approx_kl"] >= 0.0  # (rho - 1) - log rho >= 0 for every sample
        assert 0.0 <= r["train/clip_fraction"] <= 1.0
        assert 0.0 < r["train/entropy"] <= np.log(2) + 1e-6  # two actions
        assert r["train/value_loss"] >= 0.0 and r["time/steps_per_second"] > 0.0
    for r in eval_rows:  # 2 greedy episodes of 1..500 steps, reward 1 each
        assert 1.0 <= r["eval/mean_return"] <= 500.0 and r["eval/std_return"] >= 0.0
    acc = ea.EventAccumulator(str(out / "tensorboard"), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    for tag in (
        "train/episode_return",
        "train/approx_kl",
        "eval/mean_return",
        "time/steps_per_second",
    ):
        want = [(int(r["step"]), r[tag]) for r in rows if _logged(r, tag)]
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        assert [s for s, _ in got] == [s for s, _ in want], tag
        np.testing.assert_allclose([v for _, v in got], [v for _, v in want], rtol=1e-6)


# --------------------------------------------------------------------------- exact resume
def _same_arrays(a: Any, b: Any) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


@pytest.mark.parametrize(
    ("env_id", "over"),
    [
        # CartPole: many autoresets, so episodes under way began from a generator state;
        # observation statistics and both linear schedules ride along
        (
            "CartPole-v1",
            {"normalize_obs": True, "lr_schedule": "linear", "clip_schedule": "linear"},
        ),
        # Pendulum: 200-step episodes, each under way from its seeded reset at the save
        ("Pendulum-v1", {"normalize_obs": True}),
    ],
)
def test_resume_is_identical_to_an_uninterrupted_run(
    tmp_path: Path, env_id: str, over: dict[str, Any]
) -> None:
    """N steps, save, load, N more: bit for bit the weights of 2N steps in one go."""
    total, half = 1024, 512  # 4 envs x 32 steps = 128 a rollout
    whole = PPO(make_env(env_id), small(seed=5, **over))
    whole.learn(total)
    first = PPO(make_env(env_id), small(seed=5, **over))
    first.learn(total, callbacks=[lambda step, m: step < half])  # the same schedules' target
    assert first.steps == half
    first.save(tmp_path / "ckpt")
    from markovrl.checkpoint import load_checkpoint

    arrays, _ = load_checkpoint(tmp_path / "ckpt")
    lengths = [len(arrays[f"env/{i}/actions"]) for i in range(4)]
    assert any(n > 0 for n in lengths)  # episodes were under way: the replay matters
    second = PPO.load(tmp_path / "ckpt")
    second.learn(total - half)  # learn(N) trains N more steps
    assert second.steps == whole.steps == total and second.updates == whole.updates
    assert _same_arrays(second.params, whole.params)
    assert _same_arrays(second.opt_state, whole.opt_state)
    np.testing.assert_array_equal(np.asarray(second._key), np.asarray(whole._key))
    assert second.obs_rms is not None and whole.obs_rms is not None
    np.testing.assert_array_equal(second.obs_rms.mean, whole.obs_rms.mean)
    np.testing.assert_array_equal(second.obs_rms.var, whole.obs_rms.var)
    assert second._episodes_done == whole._episodes_done
    assert second._recent == whole._recent
    # and the episodes under way at the end are the same ones, at the same step
    a, b = whole._collector, second._collector
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.obs, b.obs)  # type: ignore[arg-type]


def test_a_replay_that_misses_the_saved_observation_warns_and_starts_afresh(
    tmp_path: Path,
) -> None:
    agent = PPO(make_env("CartPole-v1"), small(seed=2))
    agent.learn(256)
    agent.save(tmp_path / "ckpt")
    loaded = PPO.load(tmp_path / "ckpt")
    assert loaded._restore is not None
    _, arrays = loaded._restore
    arrays["env/obs"] = arrays["env/obs"] + 1.0  # not where env 0..3 replay to
    with pytest.warns(RuntimeWarning, match="did not replay to its saved observation"):
        loaded.learn(128)
    assert loaded.steps == 384


def test_cli_resume_gives_the_weights_of_one_uninterrupted_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from markovrl.checkpoint import load_checkpoint

    flags = ["--env", "CartPole-v1", "--quiet", "--json", "--eval-episodes", "1",
             "--n-envs", "4", "--n-steps", "32", "--batch-size", "64", "--n-epochs", "2",
             "--seed", "3"]  # fmt: skip
    one, two = tmp_path / "one", tmp_path / "two"
    assert _train([*flags, "--steps", "512", "--out", str(one)], capsys)[0] == 0
    assert _train([*flags, "--steps", "256", "--out", str(two)], capsys)[0] == 0
    code, text = _train(["--resume", str(two), "--steps", "512", "--quiet", "--json"], capsys)
    assert code == 0, text
    assert json.loads(text.strip().splitlines()[-1])["steps"] == 512
    a, sa = load_checkpoint(one / "checkpoint")
    b, sb = load_checkpoint(two / "checkpoint")
    assert sa["steps"] == sb["steps"] == 512
    weights = [k for k in a if k.startswith(("params/", "opt/"))]
    assert weights and sorted(weights) == sorted(k for k in b if k.startswith(("params/", "opt/")))
    for k in weights:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("target_kl", [None, 1e-6])
def test_the_host_loop_update_equals_the_scanned_one(target_kl: float | None) -> None:
    """Pixel policies loop over epochs and minibatches in Python (a convolution's gradient
    is slow inside an XLA loop); the loop must make the same update as the scan: the same
    shuffles from the same key, the same steps, the same early stop, the same metrics."""
    agent = PPO(make_env("CartPole-v1"), small(seed=4, target_kl=target_kl, n_epochs=3))
    agent.learn(128)  # trained a little: the policy moves, the KL stop can bite
    rollout, _ = agent._ensure_collector().collect(agent.config.n_steps, agent._key)
    batch = agent._batch(rollout)
    args = (agent._theta, agent.opt_state, agent._key, batch, np.float32(1e-3))
    extra = {"clip_range": np.float32(0.2)}
    theta_s, opt_s, key_s, m_s = agent._train_step(*args, extra)
    theta_l, opt_l, key_l, m_l = agent._looped_train_step()(*args, extra)
    np.testing.assert_array_equal(np.asarray(key_s), np.asarray(key_l))
    np.testing.assert_allclose(np.asarray(theta_l), np.asarray(theta_s), rtol=1e-5, atol=1e-6)
    for a, b in zip(
        jax.tree_util.tree_leaves(opt_l), jax.tree_util.tree_leaves(opt_s), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    assert float(m_l["gradient_steps"]) == float(m_s["gradient_steps"])
    if target_kl is not None:
        assert float(m_s["gradient_steps"]) < 3 * 2  # the early stop cut this update short
    for k in m_s:
        np.testing.assert_allclose(float(m_l[k]), float(m_s[k]), rtol=1e-4, atol=1e-6)
    assert not np.array_equal(np.asarray(theta_s), np.asarray(agent._theta))
