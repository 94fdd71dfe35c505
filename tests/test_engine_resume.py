"""Resume is bit-identical: a run split by its budget or by a stop request (what SIGINT and
SIGTERM set) ends exactly as the unbroken run, checkpoint and metrics rows alike."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from markovrl.checkpoint import load_checkpoint
from markovrl.runs import TIMING_COLUMNS, read_metrics
from markovrl.training import resolve, resume, train

FEW = settings(
    max_examples=3, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _same_runs(a, b) -> None:
    arrays_a, state_a = load_checkpoint(a / "checkpoint")
    arrays_b, state_b = load_checkpoint(b / "checkpoint")
    assert sorted(arrays_a) == sorted(arrays_b)
    for k in arrays_a:
        assert arrays_a[k].dtype == arrays_b[k].dtype, k
        assert arrays_a[k].tobytes() == arrays_b[k].tobytes(), k
    assert state_a == state_b
    rows_a, rows_b = read_metrics(a), read_metrics(b)
    strip = [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows_a]
    assert len(rows_a) == len(rows_b)
    for want, got in zip(strip, rows_b, strict=True):
        got = {k: v for k, v in got.items() if k not in TIMING_COLUMNS}
        assert want.keys() == got.keys()
        for k in want:
            assert want[k] == got[k] or (np.isnan(want[k]) and np.isnan(got[k])), (k, want, got)


def _stop_at(agent, step: int):
    """A callback that requests a stop at ``step`` exactly as the SIGINT/SIGTERM handler does."""

    def cb(s: int, _m: object) -> bool:
        if s >= step:
            agent._stop = True
        return True

    return cb


TABULAR = [
    ("q-learning", {"backend": "compiled"}),
    ("sarsa", {"backend": "generic"}),
    ("double-q-learning", {"backend": "compiled"}),
    ("monte-carlo", {"backend": "generic"}),
]


@pytest.mark.parametrize("algo,overrides", TABULAR)
@FEW
@given(split=st.integers(40, 299))  # (a first budget under log_every logs a row of its own)
def test_tabular_split_by_budget_is_bit_identical(algo, overrides, split, tmp_path_factory):
    root = tmp_path_factory.mktemp(algo)
    # (300 is off the grid of 40: the end adds the row at 300; a first budget ending
    # before the run's horizon adds none)
    kw = dict(overrides, log_every=40, eval_every=70, periodic_eval_episodes=3, horizon=300)
    spec = resolve(algo, "FrozenLake-v1", episodes=300, seed=5, overrides=kw)
    train(spec, out=root / "whole", eval_episodes=0)
    part = resolve(algo, "FrozenLake-v1", episodes=split, seed=5, overrides=kw)
    train(part, out=root / "split", eval_episodes=0)
    resume(root / "split", episodes=300, eval_episodes=0)
    _same_runs(root / "whole", root / "split")
    assert [r["train/episodes"] for r in read_metrics(root / "split")][-1] == 300
    assert (root / "whole" / "best").exists() == (root / "split" / "best").exists()


def _stop_then_resume(algo, steps, overrides, stop, root):
    from markovrl.engine import Budget, run_learner
    from markovrl.runs import Run

    spec = resolve(algo, "CartPole-v1", steps=steps, seed=3, overrides=overrides)
    train(spec, out=root / "whole", eval_episodes=0)
    # the same run, stopped at a consistent point as SIGINT/SIGTERM stops it, then resumed
    from markovrl.engine import new_run
    from markovrl.envs.make import make_env

    run = new_run(algo, "CartPole-v1", out=root / "split")
    run.write_config((Run.open(root / "whole")).read_config())
    agent = spec.agent_cls(make_env("CartPole-v1"), spec.config)
    run_learner(agent, run, Budget(steps=steps), eval_episodes=0, callbacks=[_stop_at(agent, stop)])
    resume(root / "split", eval_episodes=0)
    _same_runs(root / "whole", root / "split")


@pytest.mark.slow
@FEW
@given(stop=st.integers(1, 599))
def test_dqn_split_by_a_stop_is_bit_identical(stop, tmp_path_factory):
    pytest.importorskip("jax")
    overrides = {"net_arch": (16,), "learning_starts": 100, "log_interval": 100,
                 "eval_every": 250, "periodic_eval_episodes": 2, "buffer_size": 1000,
                 "batch_size": 16}  # fmt: skip
    _stop_then_resume("dqn", 600, overrides, stop, tmp_path_factory.mktemp("dqn"))


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["a2c", "ppo"])
@FEW
@given(stop=st.integers(1, 640))
def test_actor_critic_split_by_a_stop_is_bit_identical(algo, stop, tmp_path_factory):
    pytest.importorskip("jax")
    overrides = {"net_arch": (16,), "n_envs": 2, "n_steps": 32, "log_interval": 128,
                 "eval_every": 256, "periodic_eval_episodes": 2}  # fmt: skip
    if algo == "ppo":
        overrides.update(batch_size=32, n_epochs=2)
    _stop_then_resume(algo, 640, overrides, stop, tmp_path_factory.mktemp(algo))


# deep learners: schedules (epsilon, step size, clip range) span the run's horizon,
# ``schedule_steps``, fixed when the run is created; so a run created for N steps with a
# first budget of k, resumed to N, is the run trained to N at once
DQN_SMALL = {"net_arch": (16,), "learning_starts": 100, "log_interval": 100, "eval_every": 250,
             "periodic_eval_episodes": 2, "buffer_size": 1000, "batch_size": 16,
             "exploration_fraction": 0.5}  # fmt: skip
PPO_SMALL = {"net_arch": (16,), "n_envs": 2, "n_steps": 32, "batch_size": 32, "n_epochs": 2,
             "log_interval": 128, "eval_every": 256, "periodic_eval_episodes": 2,
             "lr_schedule": "linear", "clip_schedule": "linear"}  # fmt: skip


def _split_by_budget(algo, horizon, first, overrides, root):
    whole = resolve(algo, "CartPole-v1", steps=horizon, seed=3, overrides=overrides)
    train(whole, out=root / "whole", eval_episodes=0)
    part = resolve(algo, "CartPole-v1", steps=first, seed=3,
                   overrides={**overrides, "schedule_steps": horizon})  # fmt: skip
    train(part, out=root / "split", eval_episodes=0)
    resume(root / "split", steps=horizon, eval_episodes=0)
    _same_runs(root / "whole", root / "split")


@FEW
@given(first=st.integers(100, 599))  # (a first budget under log_interval logs a row of its own)
def test_dqn_split_by_budget_is_bit_identical(first, tmp_path_factory):
    pytest.importorskip("jax")
    _split_by_budget("dqn", 600, first, DQN_SMALL, tmp_path_factory.mktemp("dqn"))


@FEW
@given(rollouts=st.integers(2, 9))  # a budget of whole rollouts (64 steps), 2 for a first row
def test_ppo_split_by_budget_is_bit_identical(rollouts, tmp_path_factory):
    pytest.importorskip("jax")
    _split_by_budget("ppo", 640, 64 * rollouts, PPO_SMALL, tmp_path_factory.mktemp("ppo"))


def test_a_fresh_deep_run_fixes_its_horizon_at_its_budget(tmp_path):
    pytest.importorskip("jax")
    from markovrl.runs import Run

    spec = resolve("ppo", "CartPole-v1", steps=256, seed=3, overrides=PPO_SMALL)
    train(spec, out=tmp_path / "r", eval_episodes=0)
    assert Run.open(tmp_path / "r").read_config()["agent"]["schedule_steps"] == 256
    _, state = load_checkpoint(tmp_path / "r" / "checkpoint")
    assert state["config"]["schedule_steps"] == 256  # and a resume keeps it


def test_an_on_policy_first_budget_inside_a_rollout_is_noted_and_does_not_retrace(tmp_path, capsys):
    # PPO_SMALL's rollout is 2 envs x 32 steps = 64: a first budget of 150 ends with a short
    # rollout the run trained to 640 at once never takes, and `train` says so beforehand
    pytest.importorskip("jax")
    from markovrl.cli import main

    sets = [f"{k}={v}" for k, v in {**PPO_SMALL, "net_arch": [16]}.items()]
    flags = ["--env", "CartPole-v1", "--seed", "3", "--quiet", "--eval-episodes", "0"]
    for s in [*sets, "schedule_steps=640"]:
        flags += ["--set", s]
    whole = resolve("ppo", "CartPole-v1", steps=640, seed=3, overrides=PPO_SMALL)
    train(whole, out=tmp_path / "whole", eval_episodes=0)
    assert main(["train", "ppo", *flags, "--steps", "150", "--out", str(tmp_path / "off")]) == 0
    err = capsys.readouterr().err
    assert "note: --steps 150 ends inside a rollout (n_envs x n_steps = 64 steps)" in err
    assert "(128 or 192 would)" in err
    assert main(["train", "ppo", *flags, "--steps", "192", "--out", str(tmp_path / "on")]) == 0
    assert "note:" not in capsys.readouterr().err
    for leg in ("off", "on"):
        assert main(["train", "ppo", "--resume", str(tmp_path / leg), "--steps", "640", "--quiet",
                     "--eval-episodes", "0"]) == 0  # fmt: skip
    _same_runs(tmp_path / "whole", tmp_path / "on")
    with pytest.raises(AssertionError):
        _same_runs(tmp_path / "whole", tmp_path / "off")


# a run killed outright (SIGKILL, a crash) between two checkpoints: the rows its last
# session logged past the checkpoint are logged again by the resumed run, and dropped
class _Killed(BaseException):
    pass


def _killed_at(call: int):
    """A callback that kills the run at its ``call``-th call: nothing after it runs, not
    even the engine's final save (the cadence checkpoint of the call before stands)."""
    calls = [0]

    def cb(_s: int, _m: object) -> bool:
        calls[0] += 1
        if calls[0] == call:
            raise _Killed
        return True

    return cb


def _tensorboard_scalars(run_dir):
    pytest.importorskip("tensorboard")  # (the deep extra's; markovrl writes its own files)
    from tensorboard.backend.event_processing import event_accumulator as ea
    from tensorboard.backend.event_processing import plugin_event_accumulator as pea

    out = []
    for module in (ea, pea):
        acc = module.EventAccumulator(str(run_dir / "tensorboard"))
        acc.Reload()
        tags = acc.Tags()["scalars" if module is ea else "tensors"]
        got = {}
        for tag in sorted(t for t in tags if t not in TIMING_COLUMNS):
            if module is ea:
                got[tag] = [(e.step, e.value) for e in acc.Scalars(tag)]
            else:
                got[tag] = [(e.step, float(e.tensor_proto.float_val[0])) for e in acc.Tensors(tag)]
        out.append(got)
    return out


KILLED = [
    (
        "q-learning",
        "FrozenLake-v1",
        {
            "backend": "compiled",
            "log_every": 20,
            "eval_every": 50,
            "periodic_eval_episodes": 2,
            "horizon": 200,
        },
        200,
        4,
    ),
    ("sarsa", "FrozenLake-v1", {"backend": "generic", "log_every": 20, "horizon": 200}, 200, 7),
    ("dqn", "CartPole-v1", DQN_SMALL, 600, 300),  # a callback every step: the row at 300
    ("ppo", "CartPole-v1", PPO_SMALL, 640, 4),  # a callback every rollout: rows at 256
]


@pytest.mark.parametrize("algo,env_id,overrides,budget,call", KILLED)
def test_a_run_killed_between_checkpoints_resumes_without_repeated_rows(
    algo, env_id, overrides, budget, call, tmp_path
):
    from markovrl.engine import Budget, counters, new_run, run_learner
    from markovrl.envs.make import make_env
    from markovrl.runs import Run

    if algo in ("dqn", "ppo"):
        pytest.importorskip("jax")
    tabular = env_id == "FrozenLake-v1"
    size = {"episodes": budget} if tabular else {"steps": budget}
    spec = resolve(algo, env_id, seed=3, overrides=overrides, **size)
    train(spec, out=tmp_path / "whole", eval_episodes=0)
    run = new_run(algo, env_id, out=tmp_path / "split")
    run.write_config(Run.open(tmp_path / "whole").read_config())
    agent = spec.agent_cls(make_env(env_id), spec.config)
    with pytest.raises(_Killed):  # every callback saves the checkpoint, the last one aside
        run_learner(agent, run, Budget(**size), eval_episodes=0, checkpoint_seconds=0.0,
                    callbacks=[_killed_at(call)])  # fmt: skip
    run.close()
    logged = read_metrics(tmp_path / "split")
    held = counters(spec.agent_cls.load(tmp_path / "split" / "checkpoint", env=make_env(env_id)))
    assert logged[-1]["step"] > held["steps"]  # the killed session logged past its checkpoint
    resume(tmp_path / "split", eval_episodes=0)
    _same_runs(tmp_path / "whole", tmp_path / "split")
    steps = [r["step"] for r in read_metrics(tmp_path / "split")]
    assert steps == sorted(steps)
    assert len(list((tmp_path / "split" / "tensorboard").iterdir())) == 2  # two sessions
    assert _tensorboard_scalars(tmp_path / "split") == _tensorboard_scalars(tmp_path / "whole")


@pytest.mark.parametrize("algo,env_id,overrides,budget,call", [KILLED[0], KILLED[2]])
def test_a_run_killed_before_its_first_checkpoint_resumes_from_its_config(
    algo, env_id, overrides, budget, call, tmp_path
):
    from markovrl.engine import Budget, new_run, run_learner
    from markovrl.envs.make import make_env
    from markovrl.runs import Run

    if algo == "dqn":
        pytest.importorskip("jax")
    size = {"episodes": budget} if env_id == "FrozenLake-v1" else {"steps": budget}
    spec = resolve(algo, env_id, seed=3, overrides=overrides, **size)
    train(spec, out=tmp_path / "whole", eval_episodes=0)
    run = new_run(algo, env_id, out=tmp_path / "split")
    run.write_config(Run.open(tmp_path / "whole").read_config())
    agent = spec.agent_cls(make_env(env_id), spec.config)
    with pytest.raises(_Killed):  # no cadence checkpoint before the kill
        run_learner(agent, run, Budget(**size), eval_episodes=0, checkpoint_seconds=1e9,
                    callbacks=[_killed_at(call)])  # fmt: skip
    run.close()
    assert not (tmp_path / "split" / "checkpoint").exists()
    assert read_metrics(tmp_path / "split")  # rows that the run logs again
    with pytest.warns(RuntimeWarning, match="before its first"):
        resume(tmp_path / "split", eval_episodes=0)
    _same_runs(tmp_path / "whole", tmp_path / "split")
    assert _tensorboard_scalars(tmp_path / "split") == _tensorboard_scalars(tmp_path / "whole")


def test_a_finished_run_whose_checkpoint_was_removed_is_not_trained_again(tmp_path):
    import shutil

    from markovrl.errors import CheckpointError

    spec = resolve("q-learning", "FrozenLake-v1", episodes=50, seed=3)
    train(spec, out=tmp_path / "r", eval_episodes=0)
    shutil.rmtree(tmp_path / "r" / "checkpoint")
    rows = (tmp_path / "r" / "metrics.csv").read_bytes()
    with pytest.raises(CheckpointError, match="no checkpoint"):
        resume(tmp_path / "r", episodes=100, eval_episodes=0)
    assert (tmp_path / "r" / "metrics.csv").read_bytes() == rows
