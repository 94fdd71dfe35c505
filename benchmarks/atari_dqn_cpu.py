"""DQN on Breakout from pixels on the CPU: markovrl against SB3's CnnPolicy DQN, same settings.

Both agents learn ``ALE/Breakout-v5`` (frameskip 1 underneath, sticky actions 0.25) with
the Nature preprocessing (30 no-op starts, frame skip 4 with max, 84x84 gray, 4-stack,
life-loss episodes, clipped rewards; markovrl's :func:`~markovrl.deep.atari.make_atari`,
SB3's ``AtariWrapper`` + ``VecFrameStack``), the Nature CNN, RMSprop (lr 2.5e-4, decay
0.95, eps 0.01, centred), Huber loss, gradient norm clipped at 10 (SB3's default), batch
32, one gradient step every 4 env steps, target copy every 10,000 steps, a 10,000
transition buffer, learning from step 1,000, epsilon 1 to 0.1 over the first 2% of the
run (so the network picks most actions, as in most of a real run). The clock covers env
steps ``warmup`` to ``warmup + measure`` after learning starts (JIT compilation and
torch's first steps are in the warm-up; the whole command's time is reported too). Each
run is a fresh process with the thread count set for XLA, torch and BLAS; markovrl and
SB3 alternate, three pairs per thread count.

    .venv/bin/python -m benchmarks.atari_dqn_cpu [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

from benchmarks._common import machine, md_table, ratio_median, set_threads, summary, write_results

BUFFER = 10_000
LEARNING_STARTS = 1_000
TARGET = 10_000


def child(kind: str, threads: int, warmup: int, measure: int) -> dict[str, Any]:
    set_threads(threads)
    import os

    os.environ["JAX_PLATFORMS"] = "cpu"
    t_cmd = time.perf_counter()
    start_at = LEARNING_STARTS + warmup
    total = start_at + measure
    marks: dict[str, float] = {}
    if kind == "markovrl":
        from markovrl.deep.dqn import DQN, DQNConfig
        from markovrl.envs.make import make_env

        cfg = DQNConfig(
            torso="nature_cnn",
            optimizer="rmsprop",
            learning_rate=2.5e-4,
            buffer_size=BUFFER,
            learning_starts=LEARNING_STARTS,
            batch_size=32,
            gamma=0.99,
            train_freq=4,
            gradient_steps=1,
            target_update_interval=TARGET,
            target_update_unit="env_steps",
            loss="huber",
            max_grad_norm=10.0,
            exploration_initial_eps=1.0,
            exploration_final_eps=0.1,
            exploration_fraction=0.02,
            seed=0,
        )
        agent = DQN(make_env("ALE/Breakout-v5"), cfg)

        def mark(step: int, _m: dict[str, Any]) -> bool:
            if step == start_at:
                marks["start"] = time.perf_counter()
            return True

        agent.learn(total, callbacks=[mark])
        marks["end"] = time.perf_counter()
        version = "markovrl"
    else:
        import torch
        from stable_baselines3 import DQN as SB3DQN
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.env_util import make_atari_env
        from stable_baselines3.common.vec_env import VecFrameStack

        from markovrl.envs.make import register_ale

        torch.set_num_threads(threads)
        register_ale()
        venv = make_atari_env("ALE/Breakout-v5", n_envs=1, seed=0, env_kwargs={"frameskip": 1})
        venv = VecFrameStack(venv, 4)
        model = SB3DQN(
            "CnnPolicy",
            venv,
            learning_rate=2.5e-4,
            buffer_size=BUFFER,
            learning_starts=LEARNING_STARTS,
            batch_size=32,
            gamma=0.99,
            train_freq=4,
            gradient_steps=1,
            target_update_interval=TARGET,
            exploration_fraction=0.02,
            exploration_initial_eps=1.0,
            exploration_final_eps=0.1,
            max_grad_norm=10.0,
            optimize_memory_usage=False,
            policy_kwargs={
                "optimizer_class": torch.optim.RMSprop,
                "optimizer_kwargs": {"alpha": 0.95, "eps": 0.01, "centered": True},
            },
            device="cpu",
            seed=0,
            verbose=0,
        )

        class Mark(BaseCallback):
            def _on_step(self) -> bool:
                if self.num_timesteps == start_at:
                    marks["start"] = time.perf_counter()
                return True

        model.learn(total, callback=Mark())
        marks["end"] = time.perf_counter()
        version = "stable-baselines3"
    return {
        "kind": kind,
        "threads": threads,
        "steps_per_second": measure / (marks["end"] - marks["start"]),
        "command_seconds": time.perf_counter() - t_cmd,
        "impl": version,
    }


def run_child(kind: str, threads: int, warmup: int, measure: int) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "benchmarks.atari_dqn_cpu", "--child", kind]
    cmd += [str(threads), str(warmup), str(measure)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{kind} run failed:\n{out.stderr[-3000:]}")
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="1 thread, 1 pair, 300 measured steps")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--measure", type=int, default=1_500)
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        k, th, w, m = args.child
        print(json.dumps(child(k, int(th), int(w), int(m))))
        return
    if args.quick:
        args.pairs, args.threads, args.warmup, args.measure = 1, [1], 200, 300
    data: dict[str, Any] = {
        "settings": {
            "env": "ALE/Breakout-v5 (frameskip 1 + Nature preprocessing, sticky 0.25)",
            "buffer_size": BUFFER,
            "learning_starts": LEARNING_STARTS,
            "target_update_interval": TARGET,
            "warmup_steps_after_learning_starts": args.warmup,
            "measured_steps": args.measure,
            "pairs": args.pairs,
        },
        "by_threads": {},
    }
    rows = []
    for th in args.threads:
        ours: list[dict[str, Any]] = []
        peer: list[dict[str, Any]] = []
        for _ in range(args.pairs):
            ours.append(run_child("markovrl", th, args.warmup, args.measure))
            peer.append(run_child("sb3", th, args.warmup, args.measure))
        a = [r["steps_per_second"] for r in ours]
        b = [r["steps_per_second"] for r in peer]
        ratio = ratio_median(a, b)
        data["by_threads"][str(th)] = {
            "markovrl": summary(a),
            "sb3": summary(b),
            "ratio_median": ratio,
            "markovrl_command_seconds": summary([r["command_seconds"] for r in ours]),
            "sb3_command_seconds": summary([r["command_seconds"] for r in peer]),
            "runs": {"markovrl": ours, "sb3": peer},
        }
        sa, sb = summary(a), summary(b)
        rows.append(
            [
                th,
                f"{sa['median']:.1f} ({sa['min']:.1f}-{sa['max']:.1f})",
                f"{sb['median']:.1f} ({sb['min']:.1f}-{sb['max']:.1f})",
                f"{ratio:.2f}x",
                "met" if ratio >= 1.5 else "MISSED",
            ]
        )
    data["machine"] = machine(
        ["jax", "jaxlib", "flax", "optax", "stable-baselines3", "torch", "gymnasium", "ale-py"]
    )
    table = (
        "### DQN Breakout from pixels, CPU: env steps/s after learning starts\n\n"
        + md_table(
            [
                "threads",
                f"markovrl (median, min-max of {args.pairs})",
                "SB3 CnnPolicy DQN",
                "ratio (median of pairs)",
                "target >= 1.5x",
            ],
            rows,
        )
        + f"\n\nSame settings both sides (see benchmarks/atari_dqn_cpu.py); clock over "
        f"{args.measure} steps after a {args.warmup}-step warm-up past learning starts.\n"
    )
    write_results("atari_dqn_cpu", data, table)
    print(table)


if __name__ == "__main__":
    main()
