"""DQN on CartPole-v1 at the RL Zoo settings, 50k steps: markovrl vs Stable-Baselines3 vs SBX.

Same work for all three: lr 2.3e-3, batch 64, buffer 100k, learning_starts 1000, gamma
0.99, target update every 10 env steps (SB3's unit; markovrl's preset uses
``target_update_unit = "env_steps"``), train_freq 256, gradient_steps 128, epsilon 1 ->
0.04 over 16% of the run, MLP 256x256, one thread each. Every 5k steps a greedy
evaluation of 10 episodes (seeds 10000..10009) runs through the same function
(:func:`markovrl.agent.evaluate_policy_in_env`) with each library's greedy action; its
time is measured and reported apart. Reported per run: wall seconds of ``learn`` with and
without the evaluations, seconds (training only) and steps to the first evaluation with
mean >= 475, and the final evaluation. Runs alternate markovrl, SB3, SBX, seed by seed.

    .venv/bin/python -m benchmarks.dqn_cartpole [--quick] [--seeds N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from benchmarks._common import machine, md_table, ratio_median, set_threads, write_results

THREADS = 1
ZOO: dict[str, Any] = {
    "learning_rate": 2.3e-3,
    "batch_size": 64,
    "buffer_size": 100_000,
    "learning_starts": 1000,
    "gamma": 0.99,
    "target_update_interval": 10,
    "train_freq": 256,
    "gradient_steps": 128,
    "exploration_fraction": 0.16,
    "exploration_final_eps": 0.04,
}


class Clock:
    """Evaluate every ``every`` steps; keep evaluation time apart from training time."""

    def __init__(self, every: int, episodes: int) -> None:
        import gymnasium

        self.env = gymnasium.make("CartPole-v1")
        self.every, self.episodes = every, episodes
        self.eval_seconds = 0.0
        self.eval_cpu = 0.0
        self.t0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self.evals: list[dict[str, float]] = []

    def maybe(self, step: int, act: Any) -> None:
        if step % self.every:
            return
        from markovrl.agent import evaluate_policy_in_env

        t, c = time.perf_counter(), time.process_time()
        res = evaluate_policy_in_env(self.env, act, episodes=self.episodes, seed=10_000)
        self.eval_seconds += time.perf_counter() - t
        self.eval_cpu += time.process_time() - c
        self.evals.append(
            {
                "step": step,
                "mean_return": res.mean_return,
                "train_seconds": t - self.t0 - (self.eval_seconds - (time.perf_counter() - t)),
            }
        )

    def result(self, wall: float) -> dict[str, Any]:
        cpu = time.process_time() - self.cpu0
        first = next((e for e in self.evals if e["mean_return"] >= 475), None)
        return {
            "wall_seconds": wall,
            "train_seconds": wall - self.eval_seconds,
            "eval_seconds": self.eval_seconds,
            "train_cpu_seconds": cpu - self.eval_cpu,
            "first_475_step": first["step"] if first else None,
            "first_475_train_seconds": first["train_seconds"] if first else None,
            "final_eval": self.evals[-1]["mean_return"] if self.evals else None,
            "evals": self.evals,
        }


def run_markovrl(seed: int, steps: int, every: int, episodes: int) -> dict[str, Any]:
    import numpy as np

    from markovrl.deep.dqn import DQN, DQNConfig
    from markovrl.envs.make import make_env

    cfg = DQNConfig(seed=seed, net_arch=(256, 256), target_update_unit="env_steps", **ZOO)
    agent = DQN(make_env("CartPole-v1"), cfg)
    clock = Clock(every, episodes)

    def act(o: Any) -> int:
        return int(agent.act(np.asarray(o, np.float32)))

    def cb(step: int, _m: Any) -> bool:
        clock.maybe(step, act)
        return True

    t0 = clock.t0 = time.perf_counter()
    clock.cpu0 = time.process_time()
    agent.learn(steps, callbacks=[cb])
    return clock.result(time.perf_counter() - t0)


def _sb3_like(cls: Any, seed: int, steps: int, every: int, episodes: int) -> dict[str, Any]:
    import gymnasium
    from stable_baselines3.common.callbacks import BaseCallback

    model = cls(
        "MlpPolicy",
        gymnasium.make("CartPole-v1"),
        policy_kwargs={"net_arch": [256, 256]},
        seed=seed,
        verbose=0,
        **ZOO,
    )
    clock = Clock(every, episodes)

    def act(o: Any) -> int:
        return int(model.predict(o, deterministic=True)[0])

    class CB(BaseCallback):
        def _on_step(self) -> bool:
            clock.maybe(self.num_timesteps, act)
            return True

    t0 = clock.t0 = time.perf_counter()
    clock.cpu0 = time.process_time()
    model.learn(steps, callback=CB())
    return clock.result(time.perf_counter() - t0)


def run_sb3(seed: int, steps: int, every: int, episodes: int) -> dict[str, Any]:
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(THREADS)

    def make(*a: Any, **k: Any) -> Any:
        return DQN(*a, device="cpu", **k)  # type: ignore[misc]

    return _sb3_like(make, seed, steps, every, episodes)


def run_sbx(seed: int, steps: int, every: int, episodes: int) -> dict[str, Any]:
    from sbx import DQN

    return _sb3_like(DQN, seed, steps, every, episodes)


def phase_costs(pairs: int) -> dict[str, Any]:
    """Wall and CPU seconds of one training phase (128 updates of batch 64), markovrl and SBX.

    Both buffers are filled by a short ``learn``; then one phase of each library runs in
    turn, ``pairs`` times (after one untimed phase each, which compiles). Wall time is
    what a run waits for; CPU time (``time.process_time``, all threads) is the work done,
    the second core's share included.
    """
    import gymnasium
    import jax
    import numpy as np
    from sbx import DQN as SbxDQN

    from markovrl.deep.dqn import DQN, DQNConfig
    from markovrl.envs.make import make_env

    G, B = int(ZOO["gradient_steps"]), int(ZOO["batch_size"])
    cfg = DQNConfig(seed=0, net_arch=(256, 256), target_update_unit="env_steps", **ZOO)
    ours = DQN(make_env("CartPole-v1"), cfg)
    ours.learn(1300)
    train_phase = ours._fns["train_phase"]
    rng = np.random.default_rng(0)
    state = ours._device_state()
    peer = SbxDQN(
        "MlpPolicy",
        gymnasium.make("CartPole-v1"),
        policy_kwargs={"net_arch": [256, 256]},
        seed=0,
        verbose=0,
        **ZOO,
    )
    peer.learn(1300)

    def run_ours() -> None:
        nonlocal state
        state, _ = train_phase(state, ours.buffer.sample(rng, B, n_batches=G))
        jax.block_until_ready(state)

    def run_sbx() -> None:
        peer.train(B, G)
        jax.block_until_ready(peer.policy.qf_state.params)

    cpu: dict[str, list[float]] = {"markovrl": [], "sbx": []}
    wall: dict[str, list[float]] = {"markovrl": [], "sbx": []}
    run_ours()
    run_sbx()
    for _ in range(pairs):
        for name, fn in (("markovrl", run_ours), ("sbx", run_sbx)):
            c, w = time.process_time(), time.perf_counter()
            fn()
            cpu[name].append(time.process_time() - c)
            wall[name].append(time.perf_counter() - w)
    return {
        "gradient_steps": G,
        "batch_size": B,
        "pairs": pairs,
        "cpu_seconds": cpu,
        "wall_seconds": wall,
        "cpu_ms_per_update_median": {k: 1e3 * statistics.median(v) / G for k, v in cpu.items()},
        "cpu_ms_per_update_min": {k: 1e3 * min(v) / G for k, v in cpu.items()},
        "wall_ms_per_update_median": {k: 1e3 * statistics.median(v) / G for k, v in wall.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="2 seeds of 20k steps")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--libs", default="markovrl,sb3,sbx")
    ap.add_argument("--phase-pairs", type=int, default=8, help="alternating phase timings")
    args = ap.parse_args()
    threads = set_threads(THREADS)
    seeds, steps = (2, 20_000) if args.quick else (args.seeds, 50_000)
    every, episodes = 5_000, 10
    fns = {"markovrl": run_markovrl, "sb3": run_sb3, "sbx": run_sbx}
    libs = [x for x in args.libs.split(",") if x]
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in libs}
    for s in range(seeds):
        for name in libs:
            r = fns[name](s, steps, every, episodes)
            runs[name].append(r)
            print(
                f"seed {s} {name:8s}: train {r['train_seconds']:.1f} s (+{r['eval_seconds']:.1f} s eval), "
                f"first >=475 at {r['first_475_step']}, final {r['final_eval']}",
                flush=True,
            )

    phases = phase_costs(2 if args.quick else args.phase_pairs)

    def med(name: str, key: str) -> float | None:
        xs = [r[key] for r in runs[name] if r[key] is not None]
        return statistics.median(xs) if xs else None

    rows = []
    for name in libs:
        rs = runs[name]
        solved = sum(1 for r in rs if r["final_eval"] is not None and r["final_eval"] >= 475)
        rows.append(
            [
                name,
                med(name, "train_seconds"),
                min(r["train_seconds"] for r in rs),
                max(r["train_seconds"] for r in rs),
                med(name, "train_cpu_seconds"),
                med(name, "wall_seconds"),
                med(name, "first_475_train_seconds"),
                med(name, "first_475_step"),
                f"{solved}/{len(rs)}",
                ", ".join(f"{r['final_eval']:.0f}" for r in rs),
            ]
        )
    table = md_table(
        [
            "library",
            "train s (median)",
            "min",
            "max",
            "train CPU s (median)",
            "wall s incl. eval",
            "s to first eval >= 475",
            "steps to first >= 475",
            "seeds final >= 475",
            "final evals",
        ],
        rows,
    )
    ratios: dict[str, float] = {}
    for peer in ("sbx", "sb3"):
        if peer in runs and "markovrl" in runs:
            ratios[peer] = ratio_median(
                [r["train_seconds"] for r in runs["markovrl"]],
                [r["train_seconds"] for r in runs[peer]],
            )
    n_solved = {n: sum(1 for r in runs[n] if (r["final_eval"] or 0) >= 475) for n in libs}
    met = (
        "sbx" in ratios and ratios["sbx"] <= 0.5 and n_solved["markovrl"] >= n_solved.get("sbx", 0)
    )
    table += "\n\n" + ", ".join(f"markovrl / {p} train time = {v:.2f}" for p, v in ratios.items())
    table += (
        f". Target: at most 0.5 of SBX's time, as many seeds solved: {'met' if met else 'MISSED'}. "
        f"CartPole-v1, RL Zoo settings, {steps} steps, {seeds} seeds"
        f"{' (reduced from 5)' if seeds < 5 else ''}, greedy eval of {episodes} episodes every {every} "
        f"steps (time reported apart), {THREADS} thread each, runs alternating.\n"
    )
    # a phase after every train_freq-th step once more than learning_starts steps are in
    n_phases = steps // int(ZOO["train_freq"]) - int(ZOO["learning_starts"]) // int(
        ZOO["train_freq"]
    )
    per = phases["cpu_ms_per_update_median"]
    wall = phases["wall_ms_per_update_median"]
    floor = {k: n_phases * int(ZOO["gradient_steps"]) * v / 1e3 for k, v in wall.items()}
    share = None
    if "sbx" in runs:
        share = floor["markovrl"] / statistics.median(r["train_seconds"] for r in runs["sbx"])
    table += (
        f"\nOne training phase ({phases['gradient_steps']} updates of batch {phases['batch_size']}, "
        f"256x256 MLP, Adam), {phases['pairs']} alternating pairs, median per update: "
        f"markovrl {wall['markovrl']:.3f} ms wall ({per['markovrl']:.3f} ms CPU, all threads), "
        f"SBX {wall['sbx']:.3f} ms wall ({per['sbx']:.3f} ms CPU). SBX runs the forward pass on s and "
        f"s', the backward pass and Adam minibatch by minibatch; markovrl computes the "
        f"phase's Q(s', . ; theta-) at once (theta- is fixed within a phase) and takes the "
        f"thin kernels' gradients (the 2-action head, the 4-input first layer) as "
        f"vector-matrix products, which XLA:CPU runs far faster than its thin matrix "
        f"products. What is left is three 64x256x256 products per update, each near a "
        f"core's peak (~0.085 ms; CPU exceeds wall because XLA runs some products on the "
        f"second core). The run's {n_phases} phases cost "
        f"{floor['markovrl']:.1f} s (markovrl) and {floor['sbx']:.1f} s (SBX) of wall time"
    )
    if share is not None:
        table += f"; markovrl's phases alone take {100 * share:.0f}% of SBX's median training time"
    table += ".\n"
    data = {
        "phase_costs": phases,
        "phases_per_run": n_phases,
        "benchmark": "dqn_cartpole",
        "settings": {
            "steps": steps,
            "seeds": seeds,
            "every": every,
            "episodes": episodes,
            "threads": THREADS,
            **ZOO,
            "net_arch": [256, 256],
        },
        "runs": runs,
        "ratios_train_seconds": ratios,
        "target_met": met,
        "thread_env": threads,
        "machine": machine(
            ["jax", "flax", "optax", "gymnasium", "torch", "stable-baselines3", "sbx-rl"]
        ),
    }
    write_results("dqn_cartpole", data, table)
    print(table)


if __name__ == "__main__":
    main()
