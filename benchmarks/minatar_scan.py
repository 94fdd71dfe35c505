"""DQN env steps per second on MinAtar Breakout: the compiled loop against the Python loop.

Same work for both: the ``minatar`` preset (Young & Tian 2019's DQN: one update per step,
batch 32, replay 100k, target copy every 1,000 updates, RMSProp), sticky actions 0.1, the
full six actions, ``--steps`` env steps from seed 0, one thread each. The Python loop is
the command a user types, ``markovrl train dqn --env markovrl/MinAtar-Breakout-v0 --preset
minatar --steps N`` (its summary's ``steps_per_second``: training time, JIT compilation
included, start-up and the final evaluation excluded); the compiled loop is
:func:`markovrl.deep.fast.minatar_scan.train` on the JAX env (reported twice: the whole
training call, compilation included, and the steady state after the first chunk). Runs
alternate Python, compiled; one run of each without updates follows (the compiled loop
with ``learning_starts`` beyond the run, and the numpy env stepped by uniform actions).

    .venv/bin/python -m benchmarks.minatar_scan [--quick]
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

from benchmarks._common import machine, md_table, ratio_median, set_threads, summary, write_results

THREADS = 1
ID = "markovrl/MinAtar-Breakout-v0"


def run_python_loop(steps: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "markovrl", "train", "dqn", "--env", ID]
        cmd += ["--preset", "minatar", "--steps", str(steps)]
        subprocess.run(cmd, cwd=tmp, check=True, env=os.environ.copy(), capture_output=True)
        (summary_path,) = Path(tmp).glob("runs/*/summary.json")
        return float(json.loads(summary_path.read_text())["steps_per_second"])


def run_compiled(steps: int) -> tuple[float, float]:
    from markovrl.config import config_from_mapping, load_preset
    from markovrl.deep.dqn import DQNConfig
    from markovrl.deep.fast.minatar_scan import train

    d = load_preset("dqn", "minatar")
    d.pop("__env__", None)
    d.pop("__run__", None)
    cfg = config_from_mapping(DQNConfig, d)
    t0 = time.perf_counter()
    res = train(cfg, steps, chunk=1000, sticky_action_prob=0.1)
    whole = steps / (time.perf_counter() - t0)
    return whole, res.steps_per_s


def run_collection_only(steps: int) -> tuple[float, float]:
    """Steps/s without updates: the compiled loop acting (its Q forward included), storing
    and stepping the JAX env; and the numpy env stepped by uniform actions in Python."""

    import jax
    import numpy as np

    from markovrl.deep.dqn import DQNConfig
    from markovrl.deep.fast.minatar_scan import ScanDQN
    from markovrl.envs.minatar import MinAtarBreakoutEnv

    cfg = DQNConfig(torso="minatar_cnn", buffer_size=100_000, learning_starts=10**9)
    algo = ScanDQN(cfg, steps, chunk=1000)
    carry = algo.init()
    carry, _ = algo.run_chunk(carry)
    jax.block_until_ready(carry)
    t0 = time.perf_counter()
    for _ in range(steps // 1000 - 1):
        carry, _ = algo.run_chunk(carry)
    jax.block_until_ready(carry)
    compiled = (steps // 1000 - 1) * 1000 / (time.perf_counter() - t0)
    env = MinAtarBreakoutEnv()
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(6, size=steps).tolist()
    t0 = time.perf_counter()
    for a in actions:
        if env.step(a)[2]:
            env.reset()
    return compiled, steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="8,000 steps, one pair")
    args = parser.parse_args()
    steps, pairs = (8_000, 1) if args.quick else (args.steps, args.pairs)
    threads = set_threads(THREADS)
    py: list[float] = []
    whole: list[float] = []
    steady: list[float] = []
    for _ in range(pairs):
        py.append(run_python_loop(steps))
        w, s = run_compiled(steps)
        whole.append(w)
        steady.append(s)
        print(f"python {py[-1]:.1f}  compiled whole {w:.1f}  steady {s:.1f} steps/s", flush=True)
    collect, numpy_env = run_collection_only(steps)
    r_whole, r_steady = ratio_median(whole, py), ratio_median(steady, py)
    cpu = machine(["jax", "jaxlib", "flax", "optax", "gymnasium"])
    data: dict[str, Any] = {
        "steps": steps,
        "pairs": pairs,
        "threads": threads,
        "machine": cpu,
        "python_loop_steps_per_s": py,
        "compiled_whole_steps_per_s": whole,
        "compiled_steady_steps_per_s": steady,
        "ratio_whole_median": r_whole,
        "ratio_steady_median": r_steady,
        "compiled_collection_only_steps_per_s": collect,
        "numpy_env_random_actions_steps_per_s": numpy_env,
        "target_ratio": 10.0,
    }
    rows = [
        ["Python loop (markovrl train dqn)", *summary(py).values()],
        ["compiled loop, whole training call", *summary(whole).values()],
        ["compiled loop, steady state", *summary(steady).values()],
        ["compiled loop without updates (acting, storing, env)", collect, "", "", 1],
        ["numpy env alone, uniform actions, Python loop", numpy_env, "", "", 1],
    ]
    table = md_table(["DQN, MinAtar Breakout, minatar preset", "median", "min", "max", "n"], rows)
    met = "met" if r_whole >= 10 else "missed"
    table += (
        f"\n\nCompiled / Python, median of pairwise ratios: {r_whole:.2f}x "
        f"(whole), {r_steady:.2f}x (steady); target 10x: {met}. "
        f"{steps} steps, {THREADS} thread, {cpu['cpu']}. Both loops take the same gradient "
        "step on every env step, which is most of a step's time on this CPU (compare the "
        "rows without updates).\n"
    )
    write_results("minatar_scan_quick" if args.quick else "minatar_scan", data, table)
    print(table)


if __name__ == "__main__":
    main()
