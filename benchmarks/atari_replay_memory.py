"""Replay memory for Atari DQN: bytes per transition, markovrl's frame buffer against SB3's.

Each buffer is built for 84x84 uint8 frames in 4-frame stacks, filled with ``--capacity``
transitions of episodes of 100 steps (distinct random frames; the contents do not change
the memory), in a fresh process each, alternating markovrl / SB3 (optimize_memory_usage
False) / SB3 (True). Two figures per buffer: the bytes it allocates per transition
(arrays' ``nbytes`` / capacity), and the resident memory the process gained while filling,
per transition (what the machine really pays). SB3's ``optimize_memory_usage=True`` needs
``handle_timeout_termination=False``, so time-limit truncations are then treated as
terminations; markovrl's buffer keeps them apart at its size.

    .venv/bin/python -m benchmarks.atari_replay_memory [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from typing import Any

from benchmarks._common import machine, md_table, summary, write_results

FRAME = (84, 84)
STACK = 4
EPISODE = 100


def _rss() -> int:
    import psutil

    return int(psutil.Process().memory_info().rss)


def child(kind: str, capacity: int) -> dict[str, Any]:
    import numpy as np

    rng = np.random.default_rng(0)
    pool = rng.integers(0, 256, size=(257, *FRAME), dtype=np.uint8)  # frames to cycle through
    import gymnasium as gym
    from stable_baselines3.common.buffers import ReplayBuffer

    from markovrl.deep.frame_replay import FrameReplayBuffer

    before = _rss()  # after the imports: only the buffer's own memory counts
    if kind == "markovrl":
        buf = FrameReplayBuffer(capacity, FRAME, STACK)
        nbytes = buf.nbytes
    else:
        opt = kind == "sb3-optimized"
        sb = ReplayBuffer(
            capacity,
            gym.spaces.Box(0, 255, (STACK, *FRAME), np.uint8),
            gym.spaces.Discrete(4),
            device="cpu",
            optimize_memory_usage=opt,
            handle_timeout_termination=not opt,
        )
        nbytes = sum(
            a.nbytes
            for a in (
                sb.observations,
                sb.actions,
                sb.rewards,
                sb.dones,
                sb.timeouts,
                *(() if opt else (sb.next_observations,)),
            )
        )
    k = 0
    t = 0
    while t < capacity:
        frames = [pool[k % 257]] * STACK
        for step in range(EPISODE):
            k += 1
            nxt = [*frames[1:], pool[k % 257]]
            done = step == EPISODE - 1
            if kind == "markovrl":
                o = np.stack(frames, -1)[None]
                o2 = np.stack(nxt, -1)[None]
                buf.add(o, [0], [1.0], o2, [done], [False])
            else:
                sb.add(
                    np.stack(frames)[None],
                    np.stack(nxt)[None],
                    np.array([[0]]),
                    np.array([1.0]),
                    np.array([done]),
                    [{}],
                )
            frames = nxt
            t += 1
            if t >= capacity:
                break
    gained = _rss() - before
    return {
        "kind": kind,
        "capacity": capacity,
        "allocated_bytes_per_transition": nbytes / capacity,
        "resident_bytes_per_transition": gained / capacity,
        "projected_1M_GB": nbytes / capacity * 1e6 / 1e9,
    }


def run_child(kind: str, capacity: int) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.atari_replay_memory", "--child", kind, str(capacity)],
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="2,000 transitions, 1 round")
    ap.add_argument("--capacity", type=int, default=10_000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("KIND", "CAPACITY"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]))))
        return
    capacity = 2_000 if args.quick else args.capacity
    rounds = 1 if args.quick else args.rounds
    kinds = ["markovrl", "sb3", "sb3-optimized"]
    results: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    for _ in range(rounds):
        for k in kinds:
            results[k].append(run_child(k, capacity))
    rows = []
    names = {
        "markovrl": "markovrl FrameReplayBuffer",
        "sb3": "SB3 ReplayBuffer (optimize_memory_usage=False)",
        "sb3-optimized": "SB3 ReplayBuffer (optimize_memory_usage=True, no timeout handling)",
    }
    data: dict[str, Any] = {"capacity": capacity, "rounds": rounds, "buffers": {}}
    for k in kinds:
        alloc = results[k][0]["allocated_bytes_per_transition"]
        res = summary([r["resident_bytes_per_transition"] for r in results[k]])
        data["buffers"][k] = {"allocated_bytes_per_transition": alloc, "resident": res}
        rows.append(
            [
                names[k],
                f"{alloc:,.0f}",
                f"{res['median']:,.0f}",
                f"{alloc * 1e6 / 1e9:.1f}",
                f"{alloc / results['markovrl'][0]['allocated_bytes_per_transition']:.2f}x",
            ]
        )
    target = data["buffers"]["markovrl"]["allocated_bytes_per_transition"] <= 7200
    data["target_7200_bytes_met"] = target
    data["machine"] = machine(["stable-baselines3", "torch", "psutil"])
    table = (
        "### Atari replay memory (84x84 uint8 frames, 4-stacks)\n\n"
        + md_table(
            [
                "buffer",
                "allocated bytes / transition",
                f"resident bytes / transition (median of {rounds}, {capacity:,} filled)",
                "1M transitions (GB)",
                "vs markovrl",
            ],
            rows,
        )
        + f"\n\nTarget <= 7,200 bytes per transition (floor 7,056): "
        f"{'met' if target else 'MISSED'}.\n"
    )
    write_results("atari_replay_memory", data, table)
    print(table)


if __name__ == "__main__":
    main()
