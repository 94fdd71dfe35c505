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
- **generic, every method**: the same comparison for SARSA, expected SARSA, double Q and
  Monte Carlo control.
- **the floor**: a minimal hand-written numba Q-learning loop doing the same work on the
  same arrays (epsilon-greedy with random tie-breaking, as the learner's default), with no
  episode bookkeeping: how close the compiled path is to what the arithmetic allows.
- for scale, the fastest hand-written pure-Python 5x5 grid loop (lists, a
  ``random.Random`` instance, no gymnasium). These machines are shared: the load average
  before and after the run is recorded, and this figure (1.47M/s on a quiet machine)
  lets a reader normalise the others.

Every figure is a median of 3 (min and max in the JSON); ratios are medians of pairwise
ratios. The clock covers steady-state learning only: the compiled path is warmed up
(JIT compiled, cached) first, and env construction is outside every clock.

Run: ``python -m benchmarks.tabular [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import os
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
from numba import njit  # noqa: E402

import markovrl  # noqa: E402, F401  (registers markovrl/...)
from markovrl.tabular import (  # noqa: E402
    SARSA,
    DoubleQLearning,
    ExpectedSARSA,
    MonteCarloControl,
    QLearning,
    TabularConfig,
)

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


METHODS: dict[str, Any] = {
    c.name: c for c in (QLearning, SARSA, ExpectedSARSA, DoubleQLearning, MonteCarloControl)
}


def generic_rate(
    env_id: str, kwargs: dict[str, Any], steps: int, method: str = "q-learning"
) -> float:
    env = gymnasium.make(env_id, **kwargs)
    cls = METHODS[method]
    cfg = cls.Config(alpha=ALPHA, gamma=GAMMA, epsilon=EPS, backend="generic", log_every=10**9)
    agent = cls(env, cfg)
    agent.learn(total_steps=100)
    t0 = time.perf_counter()
    agent.learn(total_steps=steps)
    return steps / (time.perf_counter() - t0)


@njit(cache=True)
def _floor_loop(q, nxt, rew, done, start, limit, steps, rng):  # type: ignore[no-untyped-def]
    A = q.shape[1]
    s = start
    t = 0
    for _ in range(steps):
        if rng.random() < EPS:
            a = int(rng.random() * A)
        else:
            a = 0
            m = q[s, 0]
            n = 1
            for b in range(1, A):
                v = q[s, b]
                if v > m:
                    m, a, n = v, b, 1
                elif v == m:
                    n += 1
            if n > 1:
                k = int(rng.random() * n)
                for b in range(A):
                    if q[s, b] == m:
                        if k == 0:
                            a = b
                            break
                        k -= 1
        k = s * A + a
        s2 = nxt[k]
        m2 = q[s2, 0]
        for b in range(1, A):
            m2 = max(m2, q[s2, b])
        target = rew[k] if done[k] else rew[k] + GAMMA * m2
        q[s, a] += ALPHA * (target - q[s, a])
        t += 1
        if done[k] or t >= limit:
            s, t = start, 0
        else:
            s = s2
    return s


def floor_rate(env_id: str, kwargs: dict[str, Any], steps: int) -> float:
    """A minimal hand-written numba Q-learning loop on the learner's own model arrays."""
    env = gymnasium.make(env_id, **kwargs)
    agent = QLearning(env, TabularConfig(alpha=ALPHA, gamma=GAMMA, epsilon=EPS))
    m = agent.model
    assert m is not None and m.deterministic
    q = np.zeros_like(agent.q)
    rng = np.random.default_rng(0)
    _floor_loop(q, m.next_state, m.reward, m.done, m.start, agent.time_limit, 1000, rng)
    t0 = time.perf_counter()
    _floor_loop(q, m.next_state, m.reward, m.done, m.start, agent.time_limit, steps, rng)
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


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small step counts (CI)")
    args = ap.parse_args()
    n_fast = 300_000 if args.quick else 10_000_000
    n_slow = 10_000 if args.quick else 60_000
    pairs = 3
    load_before = _load()
    results: dict[str, Any] = {"machine": machine(["gymnasium"]), "threads": THREADS,
                               "settings": {"alpha": ALPHA, "gamma": GAMMA, "epsilon": EPS,
                                            "steps_compiled": n_fast, "steps_python": n_slow,
                                            "pairs": pairs, "quick": args.quick},
                               "load_average_1_5_15_min": {"before": load_before},
                               "envs": {}}  # fmt: skip
    rows = []
    gen_rows = []
    for label, (env_id, kw) in ENVS.items():
        comp: list[float] = []
        ref: list[float] = []
        flo: list[float] = []
        for _ in range(pairs):  # compiled, reference, floor, in turn
            comp.append(compiled_rate(env_id, kw, n_fast))
            ref.append(reference_rate(env_id, kw, n_slow))
            flo.append(floor_rate(env_id, kw, n_fast))
        speedup = ratio_median(comp, ref)
        of_floor = ratio_median(comp, flo)
        r: dict[str, Any] = {
            "compiled_updates_per_s": summary(comp),
            "reference_loop_updates_per_s": summary(ref),
            "floor_numba_loop_updates_per_s": summary(flo),
            "compiled_over_reference": speedup,
            "compiled_over_floor": of_floor,
            "meets_100x": speedup >= 100,
            "generic": {},
        }
        if label.startswith("GridMaze"):
            r["meets_20M_per_s"] = summary(comp)["median"] >= 20e6
        cells = []
        for method in METHODS:
            gen, envs = alternate(
                lambda e=env_id, k=kw, m=method: generic_rate(e, k, n_slow, m),
                lambda e=env_id, k=kw: env_step_rate(e, k, n_slow),
                pairs,
            )
            overhead = ratio_median(envs, gen)  # time per step: generic loop / env.step alone
            r["generic"][method] = {
                "generic_updates_per_s": summary(gen),
                "env_step_alone_per_s": summary(envs),
                "generic_cost_over_env_step": overhead,
                "meets_generic_1_5x": overhead <= 1.5,
            }
            cells.append(
                f"{overhead:.2f}x ({summary(gen)['median'] / 1e3:.0f}k / "
                f"{summary(envs)['median'] / 1e3:.0f}k)" + ("" if overhead <= 1.5 else " missed")
            )
        gen_rows.append([label, *cells])
        results["envs"][label] = r
        ql = r["generic"]["q-learning"]
        rows.append([
            label, f"{summary(comp)['median'] / 1e6:.1f}M", f"{summary(flo)['median'] / 1e6:.1f}M",
            f"{of_floor:.2f}", f"{summary(ref)['median'] / 1e3:.0f}k",
            f"{speedup:.0f}x" + ("" if speedup >= 100 else " (target 100x: missed)"),
            f"{ql['generic_updates_per_s']['median'] / 1e3:.0f}k",
            f"{ql['env_step_alone_per_s']['median'] / 1e3:.0f}k",
            f"{ql['generic_cost_over_env_step']:.2f}x"
            + ("" if ql["meets_generic_1_5x"] else " (target 1.5x: missed)"),
        ])  # fmt: skip
    pp = [pure_python_rate(n_slow * 10) for _ in range(pairs)]
    results["pure_python_5x5_lists_updates_per_s"] = summary(pp)
    load_after = _load()
    results["load_average_1_5_15_min"]["after"] = load_after
    header = ["env", "compiled (updates/s)", "floor: hand-written numba", "compiled / floor",
              "reference loop", "compiled / reference", "generic path", "env.step alone",
              "generic cost / env.step"]  # fmt: skip
    table = md_table(header, rows)
    table += "\n\nGeneric path, every method: time per step over `env.step` alone's (medians; " \
        "generic / env.step-alone updates per second in brackets; target 1.5x):\n\n"  # fmt: skip
    table += md_table(["env", *METHODS], gen_rows)
    g = results["envs"]["GridMaze (5x5)"]["compiled_updates_per_s"]["median"]
    loaded = max(load_before[0], load_after[0]) > 1.5
    table += (
        f"\n\nFor scale: the fastest hand-written pure-Python 5x5 maze loop (lists, no gymnasium) "
        f"does {summary(pp)['median'] / 1e6:.2f}M updates/s in this run (1.47M/s on a quiet "
        f"machine of this kind). Compiled on GridMaze: {g / 1e6:.1f}M updates/s on one core "
        f"(target 20M: {'met' if g >= 20e6 else 'missed'}). Medians of 3, alternating; "
        f"alpha {ALPHA}, gamma {GAMMA}, epsilon {EPS}, ties broken at random; "
        f"{results['machine']['cpu']}, {results['machine']['cores']} cores. "
        f"Load average (1/5/15 min) before {load_before}, after {load_after}"
        + (
            ": the machine was shared and loaded, so absolute rates are low; "
            "the ratios, measured side by side, hold.\n"
            if loaded
            else ".\n"
        )
    )
    write_results("tabular", results, table)
    print(table)


if __name__ == "__main__":
    main()
