"""TensorBoard event files, read back with tensorboard's own reader, equal metrics.csv."""

from __future__ import annotations

import math

import pytest

from markovrl.runs import Run, read_metrics

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def test_events_equal_csv(tmp_path):
    run = Run(tmp_path / "run", tensorboard=True)
    for step in range(0, 500, 50):
        run.log(step, episode_return=step / 10.0, epsilon=max(0.05, 1 - step / 300))
    run.log(500, episode_return=50.0, epsilon=0.05, eval_return=42.5)
    run.close()
    acc = event_accumulator.EventAccumulator(str(tmp_path / "run" / "tensorboard"))
    acc.Reload()
    rows = read_metrics(tmp_path / "run")
    for tag in ("episode_return", "epsilon", "eval_return"):
        events = acc.Scalars(tag)
        csv_pairs = [(int(r["step"]), r[tag]) for r in rows if not math.isnan(r[tag])]
        assert [(e.step, pytest.approx(e.value, rel=1e-6)) for e in events] == csv_pairs
