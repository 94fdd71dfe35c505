"""Ten DQN seeds on CartPole-v1 in one command (``--seeds``) against one seed and against SBX.

What is measured is what a user waits for: the whole command
``markovrl train dqn --env CartPole-v1 --preset cartpole --seeds 0-9 --out DIR`` in a fresh
process (start-up, imports, JIT compilation, periodic and final evaluations, checkpoints
and metrics of every seed included), beside the whole command of one seed
(``--seed 0``, :func:`benchmarks.dqn_cartpole.run_markovrl`) and beside SBX training the
same seeds one after another at the RL Zoo settings with the same periodic evaluation
(``benchmarks.dqn_cartpole --libs sbx``: each seed's ``learn()`` alone, in its own process;
SBX's start-up is not counted, ours is). The three alternate round by round. Targets
(issue "Ten seeds at the price of one"): the batch in at most 2x one seed's wall time and at
least 5x faster than SBX's seeds in sequence.

Quality is each seed's delivered (``best/``) and final greedy evaluation, read back from the
batch's run folders by :mod:`markovrl.report` (IQM and mean with 95% stratified bootstrap
intervals), beside SBX's. Threads: XLA's default (both cores) for markovrl and SBX.

    .venv/bin/python -m benchmarks.seeds_cartpole [--seeds 0-9] [--steps 50000] [--rounds 3]
        [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, ratio_median, summary, write_results
from benchmarks.dqn_cartpole import SOLVED, run_markovrl

NAME = "seeds_cartpole"


def run_batch(seeds: str, steps: int, preset: str) -> dict[str, Any]:
    """The whole ``markovrl train dqn --seeds`` command, timed from outside; per-seed scores."""
    from markovrl.report import read_scores

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "batch"
        cmd = [sys.executable, "-m", "markovrl", "train", "dqn", "--env", "CartPole-v1"]
        cmd += ["--preset", preset, "--seeds", seeds, "--steps", str(steps)]
        cmd += ["--out", str(out), "--quiet"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"markovrl train --seeds failed: {proc.stderr[-2000:]}")
        scores = read_scores([out])
    return {
        "wall_seconds": wall,
        "per_seed": [
            {"seed": s.seed, "final": s.final, "delivered": s.best, "steps": s.steps}
            for s in scores
        ],
    }


def run_sbx(seeds: str, steps: int, name: str) -> dict[str, Any]:
    """SBX's seeds one after another (benchmarks.dqn_cartpole's peer runs, one process each)."""
    cmd = [sys.executable, "-m", "benchmarks.dqn_cartpole", "--libs", "sbx"]
    cmd += ["--seeds", seeds, "--steps", str(steps), "--name", name]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path.cwd()), *sys.path])}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"sbx failed: {proc.stderr[-2000:]}")
    rows = json.loads((Path(__file__).resolve().parent / "results" / f"{name}.json").read_text())
    per = rows["runs"]["sbx"]
    return {
        "wall_seconds": sum(r["wall_seconds"] for r in per),  # learn() alone, seed after seed
        "wall_seconds_with_processes": wall,
        "per_seed": [
            {"seed": r["seed"], "final": r["final"], "delivered": r["delivered"]} for r in per
        ],
    }


def _seeds(text: str) -> list[int]:
    from markovrl.batch_runs import parse_seeds

    return list(parse_seeds(text))


def _quality(per_seed: list[dict[str, Any]], key: str) -> tuple[str, str, str]:
    from markovrl.stats import aggregate

    xs = [r[key] for r in per_seed if r.get(key) is not None]
    if not xs:
        return "-", "-", "-"
    agg = aggregate(xs)
    return f"{sum(x >= SOLVED for x in xs)}/{len(xs)}", str(agg["iqm"]), str(agg["mean"])


def table(res: dict[str, Any], seeds: list[int], steps: int, preset: str) -> str:
    batch, one, sbx = res["batch"], res["one_seed"], res["sbx"]
    n = len(seeds)
    head = ["command", "wall s (median [min, max])", "per seed s"]
    rows = []
    for label, walls, k in (
        (f"markovrl train dqn --preset {preset} --seeds ({n} seeds, whole command)", batch, n),
        (
            f"markovrl train dqn --preset {preset} --seed {seeds[0]} (one seed, whole command)",
            one,
            1,
        ),
        (f"SBX DQN learn(), {n} seeds one after another", sbx, n),
    ):
        s = summary(walls)
        rows.append(
            [label, f"{s['median']:.1f} [{s['min']:.1f}, {s['max']:.1f}]", f"{s['median'] / k:.1f}"]
        )
    text = md_table(head, rows)
    vs_one = ratio_median(batch, one)
    vs_sbx = ratio_median(sbx, batch)
    text += (
        f"\n\n{n} seeds batched / one seed: median ratio {vs_one:.2f} (target <= 2: "
        f"{'met' if vs_one <= 2 else 'MISSED'}); SBX's {n} seeds in sequence / the batch: "
        f"{vs_sbx:.2f}x (target >= 5: {'met' if vs_sbx >= 5 else 'MISSED'}). Ratios are "
        "medians of round-by-round ratios.\n\n"
    )
    qhead = [
        "library",
        "delivered >= 475",
        "delivered IQM [95% CI]",
        "delivered mean [95% CI]",
        "final >= 475",
        "final IQM [95% CI]",
        "final mean [95% CI]",
        "per-seed delivered / final",
    ]
    qrows = []
    for lib, per in (
        ("markovrl --seeds (batched)", res["quality"]["markovrl"]),
        ("SBX", res["quality"]["sbx"]),
    ):
        d, f = _quality(per, "delivered"), _quality(per, "final")
        cells = ", ".join(f"{_n(r['delivered'])}/{_n(r['final'])}" for r in per)
        qrows.append([lib, *d, *f, cells])
    text += md_table(qhead, qrows)
    text += (
        f"\n\nCartPole-v1, {steps} steps per seed, seeds {seeds[0]}..{seeds[-1]}; greedy "
        "evaluation of 10 episodes every 5000 steps; delivered = best/ (the best evaluation's "
        "policy), final = the last. Quality from the first round.\n"
    )
    return text


def _n(x: float | None) -> str:
    return "-" if x is None else f"{x:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 0,3,5 (default: 0-9)")
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--preset", default="cartpole")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default: 3)")
    ap.add_argument("--quick", action="store_true", help="seeds 0-2 at 6000 steps, one round")
    args = ap.parse_args()
    seeds_text = "0-2" if args.quick else args.seeds
    steps = 6000 if args.quick else args.steps
    rounds = 1 if args.quick else args.rounds
    name = f"{NAME}_quick" if args.quick else NAME
    seeds = _seeds(seeds_text)
    walls: dict[str, list[float]] = {"batch": [], "one_seed": [], "sbx": []}
    quality: dict[str, Any] = {}
    runs: list[dict[str, Any]] = []
    for k in range(rounds):
        b = run_batch(seeds_text, steps, args.preset)
        o = run_markovrl(seeds[0], steps, args.preset)
        s = run_sbx(seeds_text, steps, f"{name}_sbx")
        walls["batch"].append(b["wall_seconds"])
        walls["one_seed"].append(o["wall_seconds"])
        walls["sbx"].append(s["wall_seconds"])
        if k == 0:
            quality = {"markovrl": b["per_seed"], "sbx": s["per_seed"]}
        runs.append(
            {
                "batch": b,
                "one_seed": {x: o[x] for x in ("wall_seconds", "final", "delivered")},
                "sbx": s,
            }
        )
        print(
            f"round {k}: batch {b['wall_seconds']:.1f} s, one seed {o['wall_seconds']:.1f} s, "
            f"sbx {s['wall_seconds']:.1f} s",
            flush=True,
        )
    text = table({**walls, "quality": quality}, seeds, steps, args.preset)
    data = {
        "benchmark": NAME,
        "settings": {
            "seeds": seeds,
            "steps": steps,
            "preset": args.preset,
            "rounds": rounds,
            "threads": {"markovrl": "XLA default", "sbx": "XLA default"},
        },
        "walls": {k: {"seconds": v, **summary(v)} for k, v in walls.items()},
        "ratios": {
            "batch_over_one_seed": ratio_median(walls["batch"], walls["one_seed"]),
            "sbx_sequence_over_batch": ratio_median(walls["sbx"], walls["batch"]),
        },
        "quality": quality,
        "runs": runs,
        "load_average": os.getloadavg(),
        "machine": machine(["jax", "flax", "optax", "gymnasium", "sbx-rl"]),
    }
    write_results(name, data, text)
    print(text)


if __name__ == "__main__":
    main()
