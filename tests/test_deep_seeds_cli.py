"""``markovrl train dqn --seeds LIST``: bad lists refused in one line; a real signal stops
every seed of the batch after the same training phase with its checkpoint, and ``--resume``
of the batch carries every seed on to the end of a lone uninterrupted run."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.training import resolve, train

SET = {"learning_starts": 100, "net_arch": [16], "log_interval": 100, "buffer_size": 5000,
       "batch_size": 16}  # fmt: skip
ARGV = ["--env", "CartPole-v1", "--steps", "2000", "--quiet"]
for _k, _v in SET.items():
    ARGV += ["--set", f"{_k}={_v}"]


@pytest.mark.parametrize(
    ("seeds", "needle"),
    [
        ("0-x", "'0-x' is not a seed or a range"),
        ("5-2", "'5-2' ends below its start"),
        ("1,2,1", "duplicates: [1]"),
        ("0-5000", "more than 1024"),
        ("", "'' is not a seed"),
    ],
)
def test_a_bad_seed_list_is_one_error_line(seeds, needle, capsys, tmp_path):
    out = tmp_path / "r"
    assert main(["train", "dqn", *ARGV, "--seeds", seeds, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0]
    assert not out.exists()


def test_the_python_seeds_are_integers_numpys_too_and_never_a_string():
    from markovrl.batch_runs import check_seeds
    from markovrl.errors import ConfigError

    assert check_seeds(np.arange(3)) == (0, 1, 2) == check_seeds(range(3))
    with pytest.raises(ConfigError, match="got the string '0-3'"):
        check_seeds("0-3")  # it was read a character at a time: "got '0'"
    with pytest.raises(ConfigError, match=r"seeds must be integers; got 1\.0"):
        check_seeds([0, 1.0])


def test_seed_and_seeds_together_and_seeds_on_resume_are_refused(capsys, tmp_path):
    assert main(["train", "dqn", *ARGV, "--seeds", "0-1", "--seed", "3"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["train", "dqn", "--resume", str(tmp_path), "--seeds", "0-1"]) == 2
    assert "--seeds would change the run" in capsys.readouterr().err


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


@pytest.mark.slow
def test_a_signal_stops_every_seed_at_one_step_and_resume_finishes_the_batch(tmp_path):
    out = tmp_path / "batch"
    cmd = [sys.executable, "-m", "markovrl", "train", "dqn", *ARGV, "--seeds", "0,1,2",
           "--seed-updates", "vmap", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ)
    try:
        deadline = time.time() + 120
        while _rows(out / "seed-0" / "metrics.csv") < 3:  # past learning_starts: updating
            assert proc.poll() is None, proc.communicate()
            assert time.time() < deadline, "training never logged"
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    summaries = [json.loads((out / f"seed-{s}" / "summary.json").read_text()) for s in (0, 1, 2)]
    for s in summaries:
        assert s["interrupted"] and s["signal"] == "SIGTERM" and not s["finished"]
        assert s["eval"] is None
    steps = {s["steps_done"] for s in summaries}
    assert len(steps) == 1 and 300 <= steps.pop() < 2000  # one step for the whole batch
    for s in summaries:
        _, state = load_checkpoint(Path(s["checkpoint"]))
        assert state["counters"]["num_timesteps"] == s["steps_done"]

    assert main(["train", "dqn", "--resume", str(out), "--quiet", "--seed-updates", "vmap"]) == 0
    lone = train(resolve("dqn", "CartPole-v1", steps=2000, overrides=SET, seed=1),
                 out=tmp_path / "lone", eval_episodes=10)  # fmt: skip
    for s in (0, 1, 2):
        summary = json.loads((out / f"seed-{s}" / "summary.json").read_text())
        assert summary["finished"] and not summary["interrupted"] and summary["steps_done"] == 2000
        with open(out / f"seed-{s}" / "metrics.csv", newline="") as f:
            steps_logged = [int(r["step"]) for r in csv.DictReader(f)]
        assert steps_logged == list(range(100, 2001, 100))  # appended on resume, no gap
    # the interrupted and resumed seed 1 ends where the lone uninterrupted seed 1 ends (to
    # float32 reassociation: the vmap-ed update)
    xa, sa = load_checkpoint(out / "seed-1" / "checkpoint")
    xb, sb = load_checkpoint(tmp_path / "lone" / "checkpoint")
    for k in xb:
        if k.startswith(("params/", "target/")):
            np.testing.assert_allclose(xa[k], xb[k], rtol=1e-4, atol=1e-5, err_msg=k)
    assert sa["rng"] == sb["rng"] and sa["counters"] == sb["counters"]
    assert json.loads((out / "seed-1" / "summary.json").read_text())["eval"] == lone["eval"]
