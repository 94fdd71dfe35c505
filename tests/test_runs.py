"""Run directories keep config, metrics and summary together; a killed writer loses only its last line."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from markovrl.runs import Run, read_metrics


def test_run_directory_layout(tmp_path):
    run = Run.create("q-learning", "markovrl/GridMaze-v0", base=tmp_path, tensorboard=False)
    assert run.path.parent == tmp_path
    assert run.path.name.startswith("q-learning-markovrl_GridMaze-v0-")
    run.write_config({"run": {"algo": "q-learning", "steps": None}, "agent": {"alpha": 0.5}})
    run.log(0, episode_return=1.0)
    run.log(10, episode_return=2.0, q_error=np.float64(0.5))
    run.write_summary({"eval": {"mean_return": np.float32(3.0)}})
    run.close()
    again = Run.open(run.path)
    assert again.read_config()["agent"]["alpha"] == 0.5
    rows = read_metrics(run.path)
    assert [r["step"] for r in rows] == [0.0, 10.0]
    assert np.isnan(rows[0]["q_error"]) and rows[1]["q_error"] == 0.5
    assert again.read_summary()["eval"]["mean_return"] == 3.0


def test_half_written_metrics_still_read(tmp_path):
    run = Run(tmp_path / "r", tensorboard=False)
    for t in range(3):
        run.log(t, loss=float(t))
    run.close()
    p = tmp_path / "r" / "metrics.csv"
    p.write_text(p.read_text() + "3,")
    assert [r["loss"] for r in read_metrics(p)] == [0.0, 1.0, 2.0]


def test_a_run_folder_that_cannot_be_made_is_one_clear_error(tmp_path):
    """A folder under ``/proc`` (which takes no new entries) or under a file: the error
    names the folder and the reason, and nothing is left behind."""
    import pytest

    from markovrl.errors import ConfigError

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(ConfigError, match=r"cannot create the run folder .*a-file/run: "):
        Run(blocker / "run", tensorboard=False)
    assert blocker.read_text() == "not a folder"
    proc = Path("/proc/markovrl-run")
    if Path("/proc/self").exists():
        with pytest.raises(ConfigError, match=r"cannot create the run folder /proc/markovrl-run: "):
            Run(proc, tensorboard=False)
