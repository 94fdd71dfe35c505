"""A fixed-length Breakout DQN training on a GPU: steps/s, GPU memory and the evaluation score.

Prepared for whoever has a GPU machine for a few minutes: it trains markovrl's DQN on
``ALE/Breakout-v5`` (Nature preprocessing, sticky actions 0.25, frame replay) for
``--minutes`` of wall clock (8 by default), then evaluates with the Nature protocol
(whole games, epsilon 0.05, 30 no-op starts) and writes
``benchmarks/results/gpu_breakout_<device>.json`` and ``.md``. Settings: the ``nature``
preset (RMSprop 2.5e-4, Huber, batch 32, train every 4 steps, target every 10k steps),
except a shorter warm-up and exploration that fit a few minutes: learning from step
``--learning-starts`` (20k), epsilon 1 to 0.1 over 250k steps, a 1M-frame buffer. The
score after 8 minutes is a smoke figure, not a learning result (the paper trains for 50M
frames). It also runs on a CPU as a smoke test:

    .venv/bin/python -m benchmarks.gpu_breakout                       # GPU, 8 minutes
    .venv/bin/python -m benchmarks.gpu_breakout --device cpu --minutes 1
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from benchmarks import _common
from benchmarks._common import machine, md_table, write_results


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", choices=["gpu", "cpu"], default="gpu")
    ap.add_argument("--minutes", type=float, default=8.0, help="training wall clock")
    ap.add_argument("--steps", type=int, default=None, help="also stop after this many steps")
    ap.add_argument("--learning-starts", type=int, default=20_000)
    ap.add_argument("--buffer-size", type=int, default=1_000_000)
    ap.add_argument("--eval-episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="= --device cpu --minutes 1")
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    args = ap.parse_args(argv)
    if args.quick:
        args.device, args.minutes = "cpu", 1.0
    from markovrl.errors import ConfigError
    from markovrl.training import set_device

    try:
        set_device(args.device)  # JAX_PLATFORMS=cuda or cpu, before JAX starts
    except ConfigError as exc:
        raise SystemExit(f"error: {exc}") from None
    import jax

    dev = jax.devices()[0]
    if args.device == "gpu" and dev.platform != "gpu":
        raise SystemExit(f"--device gpu, but JAX sees {dev}; install jax[cuda12]")

    from markovrl.deep.dqn import DQN
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    budget = args.steps if args.steps is not None else 50_000_000
    spec = resolve(
        "dqn",
        preset="nature",
        steps=budget,
        overrides={
            "learning_starts": args.learning_starts,
            "exploration_steps": 250_000,
            "buffer_size": args.buffer_size,
            "seed": args.seed,
            "log_interval": 10**9,
        },
    )
    t_start = time.perf_counter()
    agent = DQN(make_env(spec.env_id), spec.config)
    memory = agent.buffer.memory()
    marks: dict[str, Any] = {}

    def clock(step: int, _m: dict[str, Any]) -> bool:
        now = time.perf_counter()
        if step == args.learning_starts + 1000:  # past the first compile
            marks["learning_t"], marks["learning_step"] = now, step
        return now < deadline

    t_learn = time.perf_counter()
    deadline = t_learn + 60.0 * args.minutes  # the clock starts with training
    out = agent.learn(budget, callbacks=[clock])
    t_end = time.perf_counter()
    steps = agent.num_timesteps
    after = None
    if "learning_t" in marks and t_end > marks["learning_t"]:
        after = (steps - marks["learning_step"]) / (t_end - marks["learning_t"])
    mem = None
    stats = getattr(dev, "memory_stats", None)
    if stats is not None:
        try:
            s = stats() or {}
            mem = {k: s.get(k) for k in ("bytes_in_use", "peak_bytes_in_use", "bytes_limit")}
        except Exception:  # not every backend reports memory
            mem = None
    t_eval = time.perf_counter()
    ev = agent.evaluate(episodes=args.eval_episodes, seed=10_000)
    eval_seconds = time.perf_counter() - t_eval
    data: dict[str, Any] = {
        "device": str(dev),
        "platform": dev.platform,
        "minutes": args.minutes,
        "steps": steps,
        "updates": agent.n_updates,
        "episodes": agent.episodes,
        "train_seconds": t_end - t_learn,
        "setup_seconds": t_learn - t_start,
        "steps_per_second_overall": steps / (t_end - t_learn),
        "steps_per_second_after_learning_starts": after,
        "learning_starts": args.learning_starts,
        "mean_training_return_last_100_lives": out.get("mean_return_last_100"),
        "eval": {**ev.as_dict(), "epsilon": 0.05, "seconds": eval_seconds},
        "gpu_memory": mem,
        "replay_memory": memory,
        "config": {k: v for k, v in vars(spec.config).items()},
        "machine": machine(["jax", "jaxlib", "flax", "optax", "gymnasium", "ale-py"]),
    }
    peak = mem.get("peak_bytes_in_use") if mem else None
    table = (
        f"### DQN Breakout, {args.minutes:g} minutes on {dev.platform} ({dev})\n\n"
        + md_table(
            [
                "env steps",
                "steps/s (overall)",
                "steps/s after learning starts",
                "updates",
                "device memory peak",
                f"eval score (eps 0.05, {args.eval_episodes} games)",
            ],
            [
                [
                    steps,
                    f"{data['steps_per_second_overall']:.0f}",
                    f"{after:.0f}" if after else "n/a",
                    agent.n_updates,
                    f"{peak / 2**20:.0f} MiB" if peak else "n/a",
                    f"{ev.mean_return:.1f} ± {ev.std_return:.1f}",
                ]
            ],
        )
        + "\n\nA few minutes of training: a smoke figure for speed, not a learning result.\n"
    )
    name = f"gpu_breakout_{args.device}"
    if args.out:
        _common.RESULTS = Path(args.out)
    write_results(name, data, table)
    print(table)
    return data


if __name__ == "__main__":
    main()
