"""Where the whole ``markovrl train dqn --preset cartpole`` command spends its time.

The command a user types is sampled from outside by py-spy (200 samples a second,
idle time included, so a wait counts as wall time), once with an empty JAX compilation
cache (the first run on a machine) and once with the cache it left (every later run).
Each sample's Python stack is put in the first category whose frames it holds:

- imports: anything under an ``import`` (markovrl, JAX, flax, optax, Gymnasium);
- JAX tracing and compilation: under jit's cache miss, lowering or XLA compilation;
- periodic and final evaluation: under the greedy evaluation;
- checkpoints: under a checkpoint save; metrics and TensorBoard: under a metrics log;
- training phases: a phase dispatched, or acting waiting for its parameters (the update
  loop runs on XLA's threads while the main thread waits for it);
- env stepping: under Gymnasium's ``step``/``reset``;
- acting and replay: the rest of the learner's loop (epsilon-greedy, the host forward,
  storing transitions, counters);
- start-up and the rest: argument parsing, config, run folder, interpreter exit.

The interpreter alone and the imports alone are also timed, each in a fresh process.

    .venv/bin/python -m benchmarks.dqn_cartpole_profile [--seed 0] [--preset cartpole]
    .venv/bin/python -m benchmarks.dqn_cartpole --profile   # the same, from dqn_cartpole.py
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, write_results

#: (category, frame substrings) in priority order: a sample goes to the first that matches
CATEGORIES: list[tuple[str, tuple[str, ...]]] = [
    ("imports", ("_find_and_load",)),
    (
        "JAX tracing and compilation",
        ("cache_miss", "_trace_for_jit", "backend_compile", "compile_or_get_cached", "lowering"),
    ),
    ("periodic and final evaluation", ("evaluate", "_periodic_eval")),
    ("checkpoints", ("checkpoint.py", ".save (")),
    ("metrics and TensorBoard", ("Metrics.log", "Run.log", "events.py")),
    ("training phases", ("._train (", "host_greedy", "train_phase")),
    ("env stepping", ("gymnasium/",)),
    ("acting and replay", ("deep/",)),
]
OTHER = "start-up and the rest"


def categorise(stack: str) -> str:
    frames = stack.split(";")
    for name, needles in CATEGORIES:
        if any(n in f for f in frames for n in needles):
            return name
    return OTHER


def profile_command(seed: int, preset: str, steps: int, cache: Path) -> dict[str, Any]:
    """Sample one whole command with py-spy; seconds per category, and the wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "samples.txt"
        cmd = [sys.executable, "-m", "markovrl", "train", "dqn", "--env", "CartPole-v1"]
        cmd += ["--preset", preset, "--seed", str(seed), "--steps", str(steps)]
        cmd += ["--out", str(Path(tmp) / "run"), "--quiet"]
        spy = [str(Path(sys.executable).with_name("py-spy")), "record", "-r", "200", "--idle"]
        spy += ["--nonblocking", "-f", "raw", "-o", str(raw), "--"]
        env = {**os.environ, "MARKOVRL_JAX_CACHE": str(cache)}
        t0 = time.perf_counter()
        proc = subprocess.run(spy + cmd, capture_output=True, text=True, env=env, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0 or not raw.exists():
            raise RuntimeError(f"profiled command failed: {proc.stderr[-2000:]}")
        counts: collections.Counter[str] = collections.Counter()
        for line in raw.read_text().splitlines():
            stack, _, n = line.rpartition(" ")
            if stack and n.isdigit():
                counts[categorise(stack)] += int(n)
        summary = json.loads((Path(tmp) / "run" / "summary.json").read_text())
    total = sum(counts.values())
    share = {k: v / total for k, v in counts.items()}
    return {
        "wall_seconds": wall,
        "samples": total,
        "seconds": {k: share[k] * wall for k in share},
        "train_seconds": summary.get("train_seconds"),
    }


def fresh_process(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return time.perf_counter() - t0


def table(cold: dict[str, Any], warm: dict[str, Any], bare: float, imports: float) -> str:
    names = [n for n, _ in CATEGORIES] + [OTHER]
    body = [
        [n, f"{cold['seconds'].get(n, 0.0):.2f}", f"{warm['seconds'].get(n, 0.0):.2f}"]
        for n in names
    ]
    body.append(["**whole command**", f"{cold['wall_seconds']:.2f}", f"{warm['wall_seconds']:.2f}"])
    text = md_table(["where the time goes", "cold JAX cache (s)", "warm JAX cache (s)"], body)
    text += (
        f"\n\nSampled by py-spy at 200 Hz, idle time included (the wall time split in the "
        f"samples' proportions). In fresh processes: the interpreter alone {bare:.2f} s; "
        f"importing markovrl's CLI, its DQN, JAX, flax, optax and Gymnasium {imports:.2f} s "
        "more.\n"
    )
    return text


def run(seed: int, preset: str, steps: int, name: str = "dqn_cartpole_profile") -> str:
    """Profile the command cold and warm; write ``results/<name>.{json,md}``; return the table."""
    bare = fresh_process("pass")
    imports = (
        fresh_process("import markovrl.cli, markovrl.deep.dqn, jax, flax.linen, optax, gymnasium")
        - bare
    )
    with tempfile.TemporaryDirectory() as cache_dir:
        cache = Path(cache_dir)
        cold = profile_command(seed, preset, steps, cache)
        warm = profile_command(seed, preset, steps, cache)
    text = table(cold, warm, bare, imports)
    data = {
        "benchmark": "dqn_cartpole_profile",
        "settings": {"seed": seed, "preset": preset, "steps": steps},
        "interpreter_seconds": bare,
        "import_seconds": imports,
        "cold": cold,
        "warm": warm,
        "load_average": os.getloadavg(),
        "machine": machine(["jax", "flax", "optax", "gymnasium"]),
    }
    write_results(name, data, text)
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="cartpole")
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--name", default="dqn_cartpole_profile")
    args = ap.parse_args()
    print(run(args.seed, args.preset, args.steps, args.name))


if __name__ == "__main__":
    main()
