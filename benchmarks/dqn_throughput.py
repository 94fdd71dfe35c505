"""DQN environment steps per second on CartPole-v1 at Stable-Baselines3's defaults: markovrl vs SB3 vs SBX.

Same work for all three: train_freq 4, batch 32, 1 gradient step, learning_starts 100,
buffer 1M, lr 1e-4, target update every 10,000 env steps, epsilon 1 -> 0.05 over 10% of
the run, MLP 64x64, one environment, one thread each. Each run: a first ``learn`` of
``--warm`` steps (includes JIT compilation: reported as "whole"), then a second ``learn``
of ``--steps`` more steps (the steady state). Runs alternate markovrl, SB3, SBX.

    .venv/bin/python -m benchmarks.dqn_throughput [--quick]
"""

from __future__ import annotations

import argparse
import time

from benchmarks._common import machine, md_table, ratio_median, set_threads, summary, write_results

THREADS = 1


def run_markovrl(seed: int, warm: int, steps: int) -> tuple[float, float]:
    from markovrl.deep.dqn import DQN, DQNConfig
    from markovrl.envs.make import make_env

    cfg = DQNConfig(
        seed=seed,
        learning_starts=100,
        batch_size=32,
        train_freq=4,
        gradient_steps=1,
        buffer_size=1_000_000,
        learning_rate=1e-4,
        target_update_interval=10_000,
        target_update_unit="env_steps",
        net_arch=(64, 64),
        max_grad_norm=10.0,
    )
    agent = DQN(make_env("CartPole-v1"), cfg)
    t0 = time.perf_counter()
    agent.learn(warm)
    t1 = time.perf_counter()
    agent.learn(steps)  # that many more
    t2 = time.perf_counter()
    return warm / (t1 - t0), steps / (t2 - t1)


def _sb3_like(cls, seed: int, warm: int, steps: int) -> tuple[float, float]:
    import gymnasium

    model = cls(
        "MlpPolicy",
        gymnasium.make("CartPole-v1"),
        learning_starts=100,
        batch_size=32,
        train_freq=4,
        gradient_steps=1,
        buffer_size=1_000_000,
        learning_rate=1e-4,
        target_update_interval=10_000,
        policy_kwargs={"net_arch": [64, 64]},
        seed=seed,
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(warm)
    t1 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    t2 = time.perf_counter()
    return warm / (t1 - t0), steps / (t2 - t1)


def run_sb3(seed: int, warm: int, steps: int) -> tuple[float, float]:
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(THREADS)
    return _sb3_like(lambda *a, **k: DQN(*a, device="cpu", **k), seed, warm, steps)


def run_sbx(seed: int, warm: int, steps: int) -> tuple[float, float]:
    from sbx import DQN

    return _sb3_like(DQN, seed, warm, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="2 pairs, shorter runs")
    ap.add_argument("--pairs", type=int, default=3)
    args = ap.parse_args()
    threads = set_threads(THREADS)
    pairs = 2 if args.quick else args.pairs
    warm, steps = (2_000, 5_000) if args.quick else (5_000, 20_000)
    libs = {"markovrl": run_markovrl, "sb3": run_sb3, "sbx": run_sbx}
    whole: dict[str, list[float]] = {k: [] for k in libs}
    steady: dict[str, list[float]] = {k: [] for k in libs}
    for p in range(pairs):
        for name, fn in libs.items():
            w, s = fn(p, warm, steps)
            whole[name].append(w)
            steady[name].append(s)
            print(
                f"pair {p} {name:8s}: first {warm} steps {w:,.0f}/s, next {steps} {s:,.0f}/s",
                flush=True,
            )
    r_sb3 = ratio_median(steady["markovrl"], steady["sb3"])
    r_sbx = ratio_median(steady["markovrl"], steady["sbx"])
    target = r_sb3 >= 3.0 and r_sbx > 1.0
    rows = [
        [
            name,
            summary(steady[name])["median"],
            summary(steady[name])["min"],
            summary(steady[name])["max"],
            summary(whole[name])["median"],
        ]
        for name in libs
    ]
    table = md_table(
        [
            "library",
            "steady steps/s (median)",
            "min",
            "max",
            f"first {warm} steps, incl. JIT (median)",
        ],
        rows,
    )
    table += (
        f"\n\nmarkovrl / SB3 = {r_sb3:.2f}x, markovrl / SBX = {r_sbx:.2f}x (median of pairwise ratios, "
        f"steady state). Target >= 3x SB3 and ahead of SBX: {'met' if target else 'MISSED'}. "
        f"CartPole-v1, SB3 defaults (train_freq 4, batch 32, 1 gradient step, learning_starts 100, "
        f"64x64), {pairs} alternating rounds, {THREADS} thread each.\n"
    )
    data = {
        "benchmark": "dqn_throughput",
        "settings": {
            "warm": warm,
            "steps": steps,
            "pairs": pairs,
            "threads": THREADS,
            "env": "CartPole-v1",
        },
        "steady_steps_per_s": steady,
        "whole_steps_per_s": whole,
        "ratio_vs_sb3": r_sb3,
        "ratio_vs_sbx": r_sbx,
        "target_met": target,
        "thread_env": threads,
        "machine": machine(
            ["jax", "flax", "optax", "gymnasium", "torch", "stable-baselines3", "sbx-rl"]
        ),
    }
    write_results("dqn_throughput", data, table)
    print(table)


if __name__ == "__main__":
    main()
