"""A batch of seeds writes one ordinary run folder per seed (markovrl.batch_runs).

Seed s of a batch and a lone ``markovrl train`` with seed s write the same files in the
same format: the same config.toml, metrics.csv columns and steps, checkpoint and best/
holding the same arrays (to float32 reassociation) and the same counters and RNG states;
``markovrl eval``, ``plot`` and ``train --resume`` take the seed's folder as a lone run's.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

import markovrl
from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.errors import CheckpointError, ConfigError
from markovrl.training import resolve, train

OV = {"net_arch": (16,), "learning_starts": 100, "log_interval": 100, "buffer_size": 1000,
      "batch_size": 16, "eval_every": 200, "periodic_eval_episodes": 2}  # fmt: skip
STEPS = 600
RTOL, ATOL = 1e-4, 1e-5  # float32 reassociation of the batched update (tests/test_deep_seeds.py)


def _spec(seed=None, steps=STEPS):
    return resolve("dqn", "CartPole-v1", steps=steps, overrides=OV, seed=seed)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("seeds")
    batch = train(_spec(), out=root / "batch", seeds=[3, 1], eval_episodes=3)
    lone = train(_spec(seed=1), out=root / "lone", eval_episodes=3)
    return root, batch, lone


def _files(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if "tensorboard" not in p.parts}


def _metrics(d: Path):
    with open(d / "metrics.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _same_checkpoint(a: Path, b: Path) -> None:
    xa, sa = load_checkpoint(a)
    xb, sb = load_checkpoint(b)
    assert set(xa) == set(xb)
    for k in xa:
        if np.issubdtype(xa[k].dtype, np.floating):
            np.testing.assert_allclose(xa[k], xb[k], rtol=RTOL, atol=ATOL, err_msg=k)
        else:
            assert np.array_equal(xa[k], xb[k]), k  # replay actions, env episodes, keys
    loss_a, loss_b = sa.pop("last_loss", None), sb.pop("last_loss", None)  # DQN's
    assert loss_a == loss_b if loss_b is None else loss_a == pytest.approx(loss_b, rel=1e-3)
    assert sa == sb  # counters, config, every RNG state, episodes, evaluations


def test_each_seed_is_a_run_folder_in_a_lone_runs_layout(runs):
    root, batch, lone = runs
    seed1, lone_dir = root / "batch" / "seed-1", root / "lone"
    assert json.loads((root / "batch" / "seeds.json").read_text())["seeds"] == [3, 1]
    assert [r["run_dir"] for r in batch["runs"]] == [
        str(root / "batch" / f"seed-{s}") for s in (3, 1)
    ]
    assert _files(seed1) == _files(lone_dir)
    assert {"config.toml", "metrics.csv", "summary.json", "best.json"} <= _files(seed1)
    assert any((seed1 / "tensorboard").iterdir())
    assert (seed1 / "config.toml").read_text() == (lone_dir / "config.toml").read_text()
    m_b, m_l = _metrics(seed1), _metrics(lone_dir)
    assert list(m_b[0]) == list(m_l[0]) and [r["step"] for r in m_b] == [r["step"] for r in m_l]
    assert [r["eval/mean_return"] for r in m_b] == [r["eval/mean_return"] for r in m_l]
    _same_checkpoint(seed1 / "checkpoint", lone_dir / "checkpoint")
    _same_checkpoint(seed1 / "best", lone_dir / "best")
    s_b = json.loads((seed1 / "summary.json").read_text())
    s_l = json.loads((lone_dir / "summary.json").read_text())
    assert set(s_b) == set(s_l) and not s_b["interrupted"] and s_b["finished"]
    assert s_b["steps_done"] == STEPS and s_b["eval"] == s_l["eval"] == lone["eval"]
    assert s_b["best"]["mean_return"] == s_l["best"]["mean_return"]
    # seed 3 is another seed: its episodes are not seed 1's
    assert batch["runs"][0]["eval"]["returns"] != lone["eval"]["returns"] or (
        batch["runs"][0]["episodes"] != lone["episodes"]
    )


def test_eval_plot_and_resume_take_a_seed_folder_as_a_lone_run(runs, capsys, tmp_path):
    root, _, _ = runs
    seed1, lone_dir = root / "batch" / "seed-1", root / "lone"
    outs = []
    for d in (seed1, lone_dir):
        assert main(["eval", str(d), "--episodes", "3", "--final", "--json"]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0]["returns"] == outs[1]["returns"]
    # the batch's folder holds a policy per seed: eval and load name a seed to take
    assert main(["eval", str(root / "batch")]) == 2
    err = capsys.readouterr().err
    assert f"markovrl eval {root / 'batch' / 'seed-3'}" in err and "markovrl report" in err
    with pytest.raises(CheckpointError, match="batch of seeds"):
        markovrl.load(root / "batch")
    figs = tmp_path / "figs"
    assert main(["plot", str(root / "batch"), "--out", str(figs)]) == 0  # both seeds, one band
    assert (figs / "learning_curve.png").stat().st_size > 0
    for d in (seed1, lone_dir):  # a seed of the batch goes on alone, as the lone run does
        assert main(["train", "dqn", "--resume", str(d), "--steps", "800", "--quiet"]) == 0
    capsys.readouterr()
    assert json.loads((seed1 / "summary.json").read_text())["steps_done"] == 800
    _same_checkpoint(seed1 / "checkpoint", lone_dir / "checkpoint")


def test_a_batch_refuses_bad_seeds_and_an_occupied_folder(runs, tmp_path):
    root, _, _ = runs
    for seeds, needle in (([], "empty"), ([1, 1], "duplicates"), ([-1], "outside"),
                          (["a"], "integers")):  # fmt: skip
        with pytest.raises(ConfigError, match=needle):
            train(_spec(), out=tmp_path / "x", seeds=seeds)
    with pytest.raises(CheckpointError, match="--resume"):
        train(_spec(), out=root / "batch", seeds=[0])
    with pytest.raises(CheckpointError, match="not a markovrl batch"):
        train(_spec(), out=root / "lone", seeds=[0], force=True)
    with pytest.raises(ConfigError, match="q-learning has no batched path"):
        train(resolve("q-learning", "FrozenLake-v1", episodes=10), out=tmp_path / "q", seeds=[0])
    assert not (tmp_path / "q").exists()


def test_a_ppo_batch_writes_each_seed_as_a_lone_ppo_run(tmp_path, capsys):
    ov = {"net_arch": (16,), "n_envs": 2, "n_steps": 32, "batch_size": 32, "n_epochs": 2,
          "log_interval": 128, "eval_every": 1024, "periodic_eval_episodes": 2}  # fmt: skip
    argv = ["train", "ppo", "--env", "CartPole-v1", "--steps", "2048", "--quiet"]
    argv += [f"--set={k}={list(v) if isinstance(v, tuple) else v}" for k, v in ov.items()]
    assert main([*argv, "--seeds", "0-1", "--out", str(tmp_path / "batch")]) == 0
    assert main([*argv, "--seed", "1", "--out", str(tmp_path / "lone")]) == 0
    capsys.readouterr()
    seed1, lone = tmp_path / "batch" / "seed-1", tmp_path / "lone"
    assert _files(seed1) == _files(lone)
    _same_checkpoint(seed1 / "checkpoint", lone / "checkpoint")
    _same_checkpoint(seed1 / "best", lone / "best")
    s_b, s_l = (json.loads((d / "summary.json").read_text()) for d in (seed1, lone))
    assert s_b["eval"] == s_l["eval"] and s_b["steps_done"] == 2048
