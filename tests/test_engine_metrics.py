"""metrics.csv under the engine: one vocabulary, columns fixed at the start, appended on resume."""

from __future__ import annotations

import pytest

from markovrl.cli import main
from markovrl.errors import CheckpointError
from markovrl.runs import VOCABULARY, MetricsLogger, read_metrics


def _header(run) -> list[str]:
    return (run / "metrics.csv").read_text().splitlines()[0].split(",")


def test_resume_appends_to_metrics_csv_and_never_rewrites_it(tmp_path):
    run = tmp_path / "Q1"
    argv = ["train", "q-learning", "--env", "FrozenLake-v1", "--episodes", "200", "--seed",
            "1", "--log-every", "50", "--out", str(run), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    before = (run / "metrics.csv").read_bytes()
    assert len(read_metrics(run)) == 4
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "400", "--quiet"]) == 0
    after = (run / "metrics.csv").read_bytes()
    assert after.startswith(before)  # the rows logged before the resume are kept as they were
    rows = read_metrics(run)
    assert [r["train/episodes"] for r in rows] == [50, 100, 150, 200, 250, 300, 350, 400]
    assert after.count(b"step,") == 1  # one header


def test_every_family_logs_the_one_vocabulary_and_shares_the_return_column(tmp_path):
    pytest.importorskip("jax")
    runs = {
        "q-learning": ["--episodes", "30"],
        "dqn": ["--steps", "300", "--set", "learning_starts=100"],
        "a2c": ["--steps", "200"],
    }
    for algo, budget in runs.items():
        out = tmp_path / algo
        argv = ["train", algo, "--env", "CartPole-v1" if algo != "q-learning" else
                "FrozenLake-v1", *budget, "--out", str(out), "--quiet", "--eval-episodes", "1"]  # fmt: skip
        assert main(argv) == 0
        cols = _header(out)
        assert cols[0] == "step" and set(cols[1:]) <= set(VOCABULARY), (algo, cols)
        assert "train/episode_return" in cols
        # however short (dqn logs every 1000 steps), a row and TensorBoard events exist
        assert len(read_metrics(out)) >= 1, algo
        assert any((out / "tensorboard").glob("events.out.tfevents.*")), algo
    assert main(["plot", str(tmp_path / "dqn"), str(tmp_path / "a2c"), "--out",
                 str(tmp_path / "figs")]) == 0  # fmt: skip


def test_columns_are_fixed_when_the_run_starts(tmp_path):
    log = MetricsLogger(tmp_path, tensorboard=False, columns=["train/loss"])
    assert (tmp_path / "metrics.csv").read_text() == "step,train/loss\n"  # written at once
    log.log(1, **{"train/loss": 0.5})
    with pytest.raises(ValueError, match="'train/epsilon' is not one of this run's columns"):
        log.log(2, **{"train/epsilon": 0.1})
    log.close()
    with pytest.raises(ValueError, match="outside the vocabulary: mean_return"):
        MetricsLogger(tmp_path / "x", tensorboard=False, columns=["mean_return"])
    with pytest.raises(CheckpointError, match="has the columns step, train/loss"):
        MetricsLogger(tmp_path, tensorboard=False, columns=["train/epsilon"])


def test_a_row_cut_short_by_a_kill_is_dropped_before_appending(tmp_path):
    log = MetricsLogger(tmp_path, tensorboard=False, columns=["train/loss"])
    log.log(1, **{"train/loss": 0.5})
    log.close()
    with open(tmp_path / "metrics.csv", "a") as fh:
        fh.write("2,0.2")  # no newline: the writer was killed mid-row
    log = MetricsLogger(tmp_path, tensorboard=False, columns=["train/loss"])
    assert log.rows == 1
    log.log(3, **{"train/loss": 0.1})
    log.close()
    assert (tmp_path / "metrics.csv").read_text() == "step,train/loss\n1,0.5\n3,0.1\n"


@pytest.mark.parametrize("upto", [None, 0])
def test_a_header_cut_before_its_newline_is_kept_whole(tmp_path, upto):
    # killed between the header and its newline: the header was dropped with the "row"
    # (the rows then went in under no header), and a resume from step 0 raised IndexError
    (tmp_path / "metrics.csv").write_text("step,train/loss")
    log = MetricsLogger(tmp_path, tensorboard=False, columns=["train/loss"], upto=upto)
    assert log.rows == 0
    log.log(3, **{"train/loss": 0.1})
    log.close()
    assert (tmp_path / "metrics.csv").read_text() == "step,train/loss\n3,0.1\n"


def test_a_resume_keeps_the_rows_up_to_its_checkpoint_byte_for_byte(tmp_path):
    (tmp_path / "metrics.csv").write_text("step,train/loss\n5,0.5\n10,0.25\n10,0.2\n15,0.1\n")
    log = MetricsLogger(tmp_path, tensorboard=False, columns=["train/loss"], upto=10)
    assert log.rows == 3
    log.close()
    assert (tmp_path / "metrics.csv").read_text() == "step,train/loss\n5,0.5\n10,0.25\n10,0.2\n"
