"""Seeds of the MinAtar benchmark run apart merge into one results file, and again idempotently."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import benchmarks.minatar_breakout as mb
import pytest

ROOT = Path(__file__).resolve().parents[1]


def part(seed: int, env_median: float, load: str) -> dict:
    """A one-seed results file shaped as the benchmark writes it (the 5M run's, reseeded)."""
    d = copy.deepcopy(
        json.loads((ROOT / "benchmarks/results/minatar_breakout_5m.json").read_text())
    )
    d["runs"] = [{**d["runs"][0], "seed": seed}]
    d["settings"]["seeds"] = [seed]
    d["env_steps_per_second"]["markovrl"]["median"] = env_median
    d["load_average"] = load
    d.pop("parts", None)
    return d


def test_parts_merge_by_seed_and_merging_again_changes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(mb, "RESULTS", tmp_path)
    (tmp_path / "a.json").write_text(json.dumps(part(3, 100.0, "1.0")))
    (tmp_path / "b.json").write_text(json.dumps(part(1, 300.0, "2.0")))
    merged = mb.merge("all", ["a", "b"])
    assert merged["settings"]["seeds"] == [1, 3]
    assert [r["seed"] for r in merged["runs"]] == [1, 3]
    assert merged["env_steps_per_second"]["markovrl"]["median"] == 200.0  # of the parts' medians
    assert merged["load_average"] == "a: 1.0; b: 2.0"
    (tmp_path / "all.json").write_text(json.dumps(merged))
    assert mb.merge("all", ["a", "b"]) == merged  # the target's parts are not counted twice
    assert "seeds 1, 3" in mb.render(merged)

    (tmp_path / "c.json").write_text(json.dumps({**part(3, 1.0, "3.0"), "runs": [
        {**part(3, 1.0, "3.0")["runs"][0], "final_mean_return_100": -1.0}]}))  # fmt: skip
    with pytest.raises(SystemExit, match="seed 3 is in two different runs"):
        mb.merge("all", ["c"])
