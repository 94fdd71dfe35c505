"""What one core can do for MinAtar DQN: the arithmetic of a frame against the core's speed.

The paper's DQN (``--preset minatar``) takes one gradient step per frame, so a run of 5M
frames is 5M updates, whatever loop drives them. XLA's own cost analysis counts the
floating-point operations of one update (the online network's forward and backward pass
on a minibatch of 32, the target network's forward pass on the next states, RMSProp) and
of one greedy action; the update is timed alone (compiled, steady state, one thread, 100
updates a call carried through ``lax.scan`` as the compiled loop carries them), and so is
a float32 matrix product of 1024x1024 matrices (XLA, one thread): the fastest this core
runs XLA's arithmetic. The three are timed in turn, round by round. From these, the
minutes 5M frames take at the update's measured rate (the median round and the best)
and, at the very best, at the matrix product's rate, beside the target of 45 minutes a
seed (1,852 frames a second). Threads: one, as a MinAtar seed runs on one core.

    .venv/bin/python -m benchmarks.minatar_roofline [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from benchmarks._common import machine, md_table, set_threads, write_results

THREADS = set_threads(1)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

NAME = "minatar_roofline"
FRAMES = 5_000_000
TARGET_MINUTES = 45.0
MATMUL = 1024
SCAN = 100  # updates per timed call, carried through lax.scan as the compiled loop does


def _flops(compiled: Any) -> float:
    """XLA's count of the floating-point operations of one call of ``compiled``."""
    cost = compiled.cost_analysis()
    if isinstance(cost, list):  # older jax: one dict per computation
        cost = cost[0]
    return float(cost["flops"])


def _seconds_per_call(fn: Any, args: tuple[Any, ...], calls: int) -> float:
    """The mean seconds of one call of ``fn`` over ``calls`` calls (after one to warm up)."""
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    for _ in range(calls):
        r = fn(*args)
    jax.block_until_ready(r)
    return (time.perf_counter() - t0) / calls


def measured(calls: int, rounds: int) -> dict[str, Any]:
    """FLOPs of one update and one greedy action of the minatar preset and of a matrix
    product, and their seconds, the three timed in turn round by round (so that every
    round sees the machine alike)."""
    from markovrl.config import config_from_mapping, load_preset
    from markovrl.deep.dqn import DQNConfig
    from markovrl.deep.fast.minatar_scan import Replay, ScanDQN

    preset = {k: v for k, v in load_preset("dqn", "minatar").items() if not k.startswith("__")}
    cfg = config_from_mapping(DQNConfig, {**preset, "seed": 0})
    algo = ScanDQN(cfg, total_steps=FRAMES, chunk=1)
    carry = algo.init()
    rng = np.random.default_rng(0)
    n = cfg.batch_size
    frames = (n, 10, 10, 4)
    batch = Replay(
        obs=jnp.asarray(rng.random(frames) < 0.1, dtype=jnp.uint8),
        actions=jnp.asarray(rng.integers(0, algo.n_actions, n), dtype=jnp.int32),
        rewards=jnp.asarray(rng.random(n) < 0.1, dtype=jnp.float32),
        next_obs=jnp.asarray(rng.random(frames) < 0.1, dtype=jnp.uint8),
        terminated=jnp.asarray(rng.random(n) < 0.01),
    )
    learner = (carry.params, carry.target, carry.opt_state, carry.updates)

    def updates(lr: Any, b: Replay) -> Any:  # SCAN updates in one call, the learner carried
        return jax.lax.scan(lambda x, _: (algo.update(x, b)[0], None), lr, None, length=SCAN)[0]

    many = jax.jit(updates)
    act = jax.jit(lambda p, o: jnp.argmax(algo.q_values(p, o[None])[0]))
    obs = batch.obs[0]
    mat = jnp.asarray(np.random.default_rng(1).random((MATMUL, MATMUL)), dtype=jnp.float32)
    mm = jax.jit(lambda x, y: x @ y)
    out: dict[str, Any] = {
        "update_flops": _flops(jax.jit(algo.update).lower(learner, batch).compile()),
        "action_flops": _flops(act.lower(carry.params, obs).compile()),
        "matmul_flops": _flops(mm.lower(mat, mat).compile()),
        "update_seconds_rounds": [],
        "action_seconds_rounds": [],
        "matmul_seconds_rounds": [],
    }
    for _ in range(rounds):
        out["update_seconds_rounds"].append(
            _seconds_per_call(many, (learner, batch), max(calls // SCAN, 2)) / SCAN
        )
        out["action_seconds_rounds"].append(_seconds_per_call(act, (carry.params, obs), calls))
        out["matmul_seconds_rounds"].append(_seconds_per_call(mm, (mat, mat), 10))
    for key in ("update", "action", "matmul"):
        xs = out[f"{key}_seconds_rounds"]
        out[f"{key}_seconds"] = statistics.median(xs)
        out[f"{key}_seconds_best"] = min(xs)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer timed calls (CI)")
    args = ap.parse_args()
    calls, rounds = (50, 3) if args.quick else (500, 7)
    m = measured(calls, rounds)
    per_frame = m["update_flops"] + m["action_flops"]

    def gflops(flops: float, seconds: float) -> float:
        return flops / seconds / 1e9

    def minutes(update_s: float, action_s: float) -> float:
        return FRAMES * (update_s + action_s) / 60

    peak = gflops(m["matmul_flops"], m["matmul_seconds_best"])
    needed = FRAMES / (TARGET_MINUTES * 60)
    data = {
        "benchmark": NAME,
        "machine": machine(["jax", "jaxlib", "flax", "optax"]),
        "threads": THREADS,
        "quick": args.quick,
        "rounds": rounds,
        "frames": FRAMES,
        "target_minutes": TARGET_MINUTES,
        **m,
        "update_gflops": gflops(m["update_flops"], m["update_seconds"]),
        "update_gflops_best": gflops(m["update_flops"], m["update_seconds_best"]),
        "matmul_gflops": gflops(m["matmul_flops"], m["matmul_seconds"]),
        "matmul_gflops_best": peak,
        "flops_per_frame": per_frame,
        "minutes_at_update_rate": minutes(m["update_seconds"], m["action_seconds"]),
        "minutes_at_best_update_rate": minutes(m["update_seconds_best"], m["action_seconds_best"]),
        "minutes_at_matmul_rate": FRAMES * per_frame / (peak * 1e9) / 60,
        "frames_per_second_needed": needed,
        "gflops_needed": needed * per_frame / 1e9,
    }
    d = data
    rows = [
        ["floating-point operations of one update (XLA's count)", f"{m['update_flops'] / 1e6:.1f}M", ""],
        ["... of one greedy action", f"{m['action_flops'] / 1e6:.2f}M", ""],
        ["one update, compiled, one thread (in a scan of 100)", f"{m['update_seconds'] * 1e3:.3f} ms ({d['update_gflops']:.1f} GFLOP/s)", f"{m['update_seconds_best'] * 1e3:.3f} ms ({d['update_gflops_best']:.1f} GFLOP/s)"],
        ["one greedy action", f"{m['action_seconds'] * 1e3:.3f} ms", f"{m['action_seconds_best'] * 1e3:.3f} ms"],
        [f"XLA float32 {MATMUL}x{MATMUL} matrix product, one thread", f"{d['matmul_gflops']:.1f} GFLOP/s", f"{peak:.1f} GFLOP/s"],
        ["5M frames at the update's rate (updates and actions only)", f"{d['minutes_at_update_rate']:.0f} min", f"{d['minutes_at_best_update_rate']:.0f} min"],
        ["5M frames at the best matrix product's rate (a floor for any loop)", "", f"{d['minutes_at_matmul_rate']:.0f} min"],
        [f"the target: {TARGET_MINUTES:.0f} min a seed", f"{needed:,.0f} frames/s, {d['gflops_needed']:.1f} GFLOP/s", ""],
    ]  # fmt: skip
    table = md_table(["", f"median of {rounds} rounds", "best round"], rows)
    notes = (
        "\n\nOne gradient step per frame makes a frame cost one update's arithmetic whatever "
        "loop drives it, so the compiled loop's gain over the Python loop is bounded by the "
        "share of a frame spent outside the update, and the minutes of a 5M-frame seed "
        "cannot fall below the matrix product's line on this core. Each round times the "
        "update, the action and the matrix product in turn; the machine is shared, and the "
        "gap between the median and the best round is its noise."
        + (" (`--quick`: fewer timed calls.)" if args.quick else "")
    )
    write_results(
        NAME, data, "### MinAtar DQN: one frame's arithmetic on one core\n\n" + table + notes
    )
    print(table)


if __name__ == "__main__":
    main()
