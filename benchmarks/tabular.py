"""Q-learning updates per second: markovrl's compiled and generic paths against plain loops.

Side by side in one run, on one core (numba and BLAS pinned to one thread):

- **compiled vs reference**, alternating, on GridMaze and on a 100x100 ``markovrl/Grid-v0``:
  markovrl's compiled path (``QLearning(...).learn``, numba, whole episodes per call)
  against a plain-Python loop written the way a learner would write it (ndarray
  Q-table, epsilon-greedy with ``np.random.Generator``, the env made with
  ``gymnasium.make`` and stepped through ``env.step``). Target: >= 100x, and >= 20M
  updates/s on GridMaze.
- **generic vs env.step alone**, alternating: markovrl's generic path
  (``backend="generic"``) against a loop that only steps the same env with pre-drawn
  random actions. Target: the generic loop costs at most 1.5x the env's own ``step``.
- for scale, the fastest hand-written pure-Python 5x5 grid loop (lists, a
  ``random.Random`` instance, no gymnasium).

Every figure is a median of 3 (min and max in the JSON); ratios are medians of pairwise
ratios. The clock covers steady-state learning only: the compiled path is warmed up
(JIT compiled, cached) first, and env construction is outside every clock.

Run: ``python -m benchmarks.tabular [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import random
import time
from typing import Any

from benchmarks._common import (
    alternate,
    machine,
    md_table,
    ratio_median,
    set_threads,
    summary,
    write_results,
)

THREADS = set_threads(1)

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

import markovrl  # noqa: E402, F401  (registers markovrl/...)
from markovrl.tabular import QLearning, TabularConfig  # noqa: E402

ALPHA, GAMMA, EPS = 0.1, 0.9, 0.1
ENVS: dict[str, tuple[str, dict[str, Any]]] = {
    "GridMaze (5x5)": ("markovrl/GridMaze-v0", {}),
    "Grid 100x100": ("markovrl/Grid-v0", {"size": 100}),
}


def compiled_rate(env_id: str, kwargs: dict[str, Any], steps: int) -> float:
    env = gymnasium.make(env_id, **kwargs)
    cfg = TabularConfig(alpha=ALPHA, gamma=GAMMA, epsilon=EPS, backend="compiled", log_every=10**9)
    agent = QLearning(env, cfg)
    agent.learn(total_steps=1000)  # first reset, JIT (cached) outside the clock
    t0 = time.perf_counter()
    agent.learn(total_steps=steps)
    return steps / (time.perf_counter() - t0)


def generic_rate(env_id: str, kwargs: dict[str, Any], steps: int) -> float:
    env = gymnasium.make(env_id, **kwargs)
    cfg = TabularConfig(alpha=ALPHA, gamma=GAMMA, epsilon=EPS, backend="generic", log_every=10**9)
    agent = QLearning(env, cfg)
    agent.learn(total_steps=100)
    t0 = time.perf_counter()
    agent.learn(total_steps=steps)
    return steps / (time.perf_counter() - t0)


def reference_rate(env_id: str, kwargs: dict[str, Any], steps: int) -> float:
    """A learner's plain loop: ndarray Q, Generator epsilon-greedy, gymnasium env.step."""
    env = gymnasium.make(env_id, **kwargs)
    S, A = int(env.observation_space.n), int(env.action_space.n)
    q = np.zeros((S, A))
    rng = np.random.default_rng(0)
    s, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        if rng.random() < EPS:
            a = int(rng.integers(A))
        else:
            a = int(np.argmax(q[s]))
        s2, r, term, trunc, _ = env.step(a)
        target = r + (0.0 if term else GAMMA * np.max(q[s2]))
        q[s, a] += ALPHA * (target - q[s, a])
        s = s2
        if term or trunc:
            s, _ = env.reset()
    return steps / (time.perf_counter() - t0)


def env_step_rate(env_id: str, kwargs: dict[str, Any], steps: int) -> float:
    """The env's own cost: env.step with pre-drawn random actions, and its resets."""
    env = gymnasium.make(env_id, **kwargs)
    A = int(env.action_space.n)
    actions = np.random.default_rng(0).integers(A, size=steps).tolist()
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def pure_python_rate(steps: int) -> float:
    """The fastest plain 5x5 maze loop: lists, precomputed moves, a random.Random instance."""
    W = 5
    bombs = {6, 8, 16, 19, 22}
    goal = 24
    moves = ((-1, 0), (1, 0), (0, -1), (0, 1))
    nxt: list[list[int]] = []
    rew: list[list[float]] = []
    for s in range(25):
        r0, c0 = divmod(s, W)
        row_n, row_r = [], []
        for dr, dc in moves:
            r1, c1 = r0 + dr, c0 + dc
            if 0 <= r1 < W and 0 <= c1 < W:
                s2 = r1 * W + c1
                row_n.append(s2)
                row_r.append(-100.0 if s2 in bombs else (1000.0 if s2 == goal else 1.0))
            else:
                row_n.append(s)
                row_r.append(-1.0)
        nxt.append(row_n)
        rew.append(row_r)
    done = [s in bombs or s == goal for s in range(25)]
    q = [[0.0] * 4 for _ in range(25)]
    rnd = random.Random(0)
    rand = rnd.random
    s, t = 0, 0
    t0 = time.perf_counter()
    for _ in range(steps):
        qs = q[s]
        if rand() < EPS:
            a = int(rand() * 4)
        else:
            m = max(qs)
            a = qs.index(m)
        s2 = nxt[s][a]
        r = rew[s][a]
        t += 1
        target = r if done[s2] else r + GAMMA * max(q[s2])
        qs[a] += ALPHA * (target - qs[a])
        if done[s2] or t >= 100:
            s, t = 0, 0
        else:
            s = s2
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small step counts (CI)")
    args = ap.parse_args()
    n_fast = 300_000 if args.quick else 10_000_000
    n_slow = 10_000 if args.quick else 60_000
    pairs = 3
    results: dict[str, Any] = {"machine": machine(["gymnasium"]), "threads": THREADS,
                               "settings": {"alpha": ALPHA, "gamma": GAMMA, "epsilon": EPS,
                                            "steps_compiled": n_fast, "steps_python": n_slow,
                                            "pairs": pairs, "quick": args.quick},
                               "envs": {}}  # fmt: skip
    rows = []
    for label, (env_id, kw) in ENVS.items():
        comp, ref = alternate(
            lambda e=env_id, k=kw: compiled_rate(e, k, n_fast),
            lambda e=env_id, k=kw: reference_rate(e, k, n_slow),
            pairs,
        )
        gen, envs = alternate(
            lambda e=env_id, k=kw: generic_rate(e, k, n_slow),
            lambda e=env_id, k=kw: env_step_rate(e, k, n_slow),
            pairs,
        )
        speedup = ratio_median(comp, ref)
        overhead = ratio_median(envs, gen)  # time per step of the generic loop / env.step alone
        r = {
            "compiled_updates_per_s": summary(comp),
            "reference_loop_updates_per_s": summary(ref),
            "generic_updates_per_s": summary(gen),
            "env_step_alone_per_s": summary(envs),
            "compiled_over_reference": speedup,
            "generic_cost_over_env_step": overhead,
            "meets_100x": speedup >= 100,
            "meets_generic_1_5x": overhead <= 1.5,
        }
        if label.startswith("GridMaze"):
            r["meets_20M_per_s"] = summary(comp)["median"] >= 20e6
        results["envs"][label] = r
        rows.append([
            label, f"{summary(comp)['median'] / 1e6:.1f}M", f"{summary(ref)['median'] / 1e3:.0f}k",
            f"{speedup:.0f}x" + ("" if speedup >= 100 else " (target 100x: missed)"),
            f"{summary(gen)['median'] / 1e3:.0f}k", f"{summary(envs)['median'] / 1e3:.0f}k",
            f"{overhead:.2f}x" + ("" if overhead <= 1.5 else " (target 1.5x: missed)"),
        ])  # fmt: skip
    pp = [pure_python_rate(n_slow * 10) for _ in range(pairs)]
    results["pure_python_5x5_lists_updates_per_s"] = summary(pp)
    header = ["env", "compiled (updates/s)", "reference loop", "compiled / reference",
              "generic path", "env.step alone", "generic cost / env.step"]  # fmt: skip
    table = md_table(header, rows)
    g = results["envs"]["GridMaze (5x5)"]["compiled_updates_per_s"]["median"]
    table += (
        f"\n\nFor scale: the fastest hand-written pure-Python 5x5 maze loop (lists, no gymnasium) "
        f"does {summary(pp)['median'] / 1e6:.2f}M updates/s here. Compiled on GridMaze: "
        f"{g / 1e6:.1f}M updates/s on one core (target 20M: "
        f"{'met' if g >= 20e6 else 'missed'}). Medians of 3, alternating; "
        f"alpha {ALPHA}, gamma {GAMMA}, epsilon {EPS}; {results['machine']['cpu']}.\n"
    )
    write_results("tabular", results, table)
    print(table)


if __name__ == "__main__":
    main()
