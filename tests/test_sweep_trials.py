"""Trial functions for the sweep tests: real, importable functions that workers can run.

Not tests themselves. ``closed_form_trial`` scores a trial with the discounted return of a
constant reward, whose value is known exactly; ``crash_trial`` raises for one setting, as a
trial with a bug would; ``flaky_trial`` fails on its first attempt only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def discounted_constant(reward: float, gamma: float, horizon: int) -> float:
    """G_0 = sum_{k<H} gamma^k r, summed step by step (the closed form is checked in the tests)."""
    g = 0.0
    for k in range(horizon):
        g += gamma**k * reward
    return g


def closed_form_trial(trial: dict[str, Any]) -> dict[str, Any]:
    cfg = trial["config"]
    # the seed shifts the reward, so seeds differ and the interval has width
    reward = float(cfg.get("reward", 1.0)) + 0.1 * trial["seed"]
    g = discounted_constant(reward, float(cfg["gamma"]), int(cfg.get("horizon", 10)))
    run_dir = Path(trial["run_dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "summary.json").write_text('{"ok": true}\n')
    return {"eval": {"mean_return": g, "success_rate": 1.0}}


def crash_trial(trial: dict[str, Any]) -> dict[str, Any]:
    if trial["params"].get("gamma") == 0.5:
        raise RuntimeError(f"simulated crash in {trial['id']}")
    return closed_form_trial(trial)


def flaky_trial(trial: dict[str, Any]) -> dict[str, Any]:
    marker = Path(trial["run_dir"]).parent / f".{trial['id']}.tried"
    if not marker.exists():
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text("1")
        raise OSError(f"transient failure in {trial['id']}")
    return closed_form_trial(trial)
