"""A2C: learns the optimal action of a bandit and of a two-state MDP; RMSprop as PyTorch has it."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("jax")

from markovrl.cli import main
from markovrl.deep.a2c import A2C, A2CConfig


class TwoStates(gymnasium.Env[np.int64, np.int64]):
    """State 0: action 0 pays 1 and ends; action 1 pays 0 and leads to state 1, where
    action 0 pays 0 and action 1 pays 10, then the episode ends. With gamma 0.9 the optimal
    policy is 1 then 1 (0 + 0.9 * 10 = 9 > 1): greedy-now (action 0) is a trap."""

    def __init__(self) -> None:
        self.observation_space = spaces.Discrete(2)
        self.action_space = spaces.Discrete(2)
        self.s = 0

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.s = 0
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        a = int(action)
        if self.s == 0:
            if a == 0:
                return 0, 1.0, True, False, {}
            self.s = 1
            return 1, 0.0, False, False, {}
        return 1, 10.0 * a, True, False, {}


def test_a2c_learns_the_optimal_actions_of_a_two_state_mdp() -> None:
    cfg = A2CConfig(seed=0, n_envs=4, n_steps=4, gamma=0.9, net_arch=(16,), ent_coef=0.01)
    agent = A2C(TwoStates(), cfg)
    out = agent.learn(4_000)
    assert agent.act(0) == 1 and agent.act(1) == 1
    assert out["mean_return_100"] > 9.0
    assert agent.evaluate(episodes=3).mean_return == 10.0


def test_rmsprop_matches_pytorch_update_rule() -> None:
    # torch.optim.RMSprop(alpha=0.99, eps=1e-5): v = 0.99 v + 0.01 g^2; p -= lr g / (sqrt(v) + eps)
    cfg = A2CConfig()
    tx = A2C(gymnasium.make("CartPole-v1"), cfg).tx
    p = {"w": np.array([1.0, -2.0], np.float32)}
    state = tx.init(p)
    g = {"w": np.array([0.3, 0.1], np.float32)}  # global norm 0.32 < 0.5: not clipped
    u, state = tx.update(g, state, p)
    v = 0.01 * g["w"] ** 2
    np.testing.assert_allclose(np.asarray(u["w"]), g["w"] / (np.sqrt(v) + 1e-5), rtol=1e-5)


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--learning-rate", "-1"], "learning_rate"),
        (["--gae-lambda", "-0.1"], "gae_lambda"),
        (["--n-steps", "0"], "n_steps"),
    ],
)
def test_cli_refuses_bad_settings(
    flags: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["train", "a2c", "--env", "CartPole-v1", "--steps", "64", *flags])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err


def _logged(row: dict[str, Any], name: str) -> bool:
    """A metrics.csv cell that holds a number (rows of other kinds leave it empty: NaN)."""
    v = row.get(name)
    return isinstance(v, float) and not np.isnan(v)


def test_run_logs_returns_losses_rate_and_periodic_eval(tmp_path: Any) -> None:
    from markovrl.runs import Run, read_metrics

    cfg = A2CConfig(
        seed=0, n_envs=4, n_steps=4, gamma=0.9, net_arch=(16,), ent_coef=0.01,
        log_interval=400, eval_every=1000, periodic_eval_episodes=3,
    )  # fmt: skip
    agent = A2C(TwoStates(), cfg)
    run = Run.create("a2c", "two-states", out=tmp_path / "run")
    out = agent.learn(2_000, run=run)
    run.close()
    rows = read_metrics(tmp_path / "run")
    train_rows = [r for r in rows if _logged(r, "train/policy_loss")]
    eval_rows = [r for r in rows if _logged(r, "eval/mean_return")]
    assert [int(r["step"]) for r in eval_rows] == [1008, 2000]  # first update past 1000, 2000
    assert len(train_rows) == 5 and int(train_rows[-1]["step"]) == 2000
    for r in train_rows:
        # returns are 1 (one step), 0 or 10 (two steps): the mean length is 1..2
        assert 1.0 <= r["train/episode_length"] <= 2.0 and 0.0 <= r["train/episode_return"] <= 10.0
        assert 0.0 < r["train/entropy"] <= np.log(2) + 1e-6 and r["train/value_loss"] >= 0.0
        assert r["time/steps_per_second"] > 0.0
    # the greedy policy is deterministic and the env too: three equal episodes
    assert all(r["eval/std_return"] == 0.0 for r in eval_rows)
    assert eval_rows[-1]["eval/mean_return"] == out["last_eval"]["mean_return"] == 10.0


# --------------------------------------------------------------------------- exact resume
def _same_arrays(a: Any, b: Any) -> bool:
    import jax

    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


def _cartpole_a2c(**over: Any) -> A2C:
    from markovrl.envs.make import make_env

    cfg = A2CConfig(seed=4, n_envs=4, n_steps=5, net_arch=(32,), ent_coef=0.01, **over)
    return A2C(make_env("CartPole-v1"), cfg)


@pytest.mark.parametrize("over", [{}, {"optimizer": "adam", "lr_schedule": "linear"}])
def test_resume_is_identical_to_an_uninterrupted_run(tmp_path: Any, over: dict[str, Any]) -> None:
    """N steps, save, load, N more: bit for bit the weights of 2N steps in one go."""
    total, half = 800, 400  # 20 steps a rollout; CartPole episodes end all along
    whole = _cartpole_a2c(**over)
    whole.learn(total)
    first = _cartpole_a2c(**over)
    first.learn(total, callbacks=[lambda step, m: step < half])
    assert first.steps == half
    first.save(tmp_path / "ckpt")
    second = A2C.load(tmp_path / "ckpt")
    assert second._restore is not None
    second.learn(total - half)  # learn(N) trains N more steps
    assert second.steps == whole.steps == total and second.updates == whole.updates
    assert _same_arrays(second.params, whole.params)
    assert _same_arrays(second.opt_state, whole.opt_state)
    assert second._episodes_done == whole._episodes_done and second._recent == whole._recent


def test_sigterm_stops_between_rollouts_and_the_checkpoint_resumes_exactly(
    tmp_path: Any,
) -> None:
    import os
    import signal

    from markovrl.runs import Run

    whole = _cartpole_a2c()
    whole.learn(600)
    agent = _cartpole_a2c()
    run = Run(tmp_path / "run", tensorboard=False)

    def kill(step: int, _m: object) -> bool:
        if step == 300:
            os.kill(os.getpid(), signal.SIGTERM)  # mid-learn: the loop stops after this update
        return True

    from markovrl.engine import StopOnSignal

    with StopOnSignal(agent) as guard:
        agent.learn(600, run=run, callbacks=[kill])
    assert guard.received == [signal.SIGTERM]
    agent.save(run.path / "checkpoint")
    run.close()
    again = A2C.load(tmp_path / "run" / "checkpoint")
    assert again.steps == 300
    again.learn(300)  # the 300 steps left
    assert _same_arrays(again.params, whole.params)
    assert signal.getsignal(signal.SIGTERM) is not None
