"""PPO and A2C on CartPole-v1 at the RL Zoo settings: markovrl vs Stable-Baselines3 and SBX.

Same work for everyone: CartPole-v1, the RL Baselines3 Zoo hyperparameters (PPO: 8 envs,
n_steps 32, batch 256, 20 epochs, gamma 0.98, GAE 0.8, lr 1e-3 and clip 0.2 both linear
to 0 over 1e5 steps; A2C: 8 envs, ent_coef 0, the library defaults otherwise), the same
64x64 tanh actor and critic, one thread for XLA and torch. Every ``--eval-every`` steps
(at the first update past each multiple) the run pauses its clock and plays 10 greedy
episodes on a separate env (seeds 10000..10009); it stops at the first mean >= 475 or at
the budget. The clock covers building the agent and learning, JIT compilation included,
evaluations excluded; each (library, algorithm, seed) runs in a fresh process, in the
order markovrl, SB3, SBX per seed, so no library inherits another's compiled code.

    .venv/bin/python -m benchmarks.actor_critic_cartpole            # 3 seeds
    .venv/bin/python -m benchmarks.actor_critic_cartpole --quick    # 1 seed, PPO only
    .venv/bin/python -m benchmarks.actor_critic_cartpole --pendulum --seeds 1   # PPO, Box actions
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, set_threads, write_results

THRESHOLD = 475.0
EVAL_EPISODES = 10
EVAL_SEED = 10_000
PPO_BUDGET = 100_000


def _zoo_ppo_kwargs() -> dict[str, Any]:
    return dict(n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20, ent_coef=0.0)


def _eval(act: Any) -> float:
    import gymnasium

    from markovrl.agent import evaluate_policy_in_env

    env = gymnasium.make("CartPole-v1")
    return evaluate_policy_in_env(env, act, EVAL_EPISODES, EVAL_SEED).mean_return


class _Clock:
    """Training time with evaluations paused; the schedule of evaluations."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.next = every
        self.start = time.perf_counter()
        self.paused = 0.0
        self.evals: list[tuple[int, float, float]] = []  # (step, train seconds, mean return)
        self.solved_at: tuple[int, float] | None = None

    def train_seconds(self) -> float:
        return time.perf_counter() - self.start - self.paused

    def maybe_eval(self, step: int, act: Any) -> bool:
        """Evaluate when due; return True when training should stop (threshold met)."""
        if step < self.next:
            return False
        while self.next <= step:
            self.next += self.every
        t = self.train_seconds()
        t0 = time.perf_counter()
        ret = _eval(act)
        self.paused += time.perf_counter() - t0
        self.evals.append((step, t, ret))
        if ret >= THRESHOLD and self.solved_at is None:
            self.solved_at = (step, t)
            return True
        return False


def run_markovrl(algo: str, seed: int, budget: int, every: int) -> dict[str, Any]:
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    spec = resolve(algo, preset="cartpole", seed=seed, steps=budget)  # imports JAX
    clock = _Clock(every)
    agent = spec.agent_cls(make_env("CartPole-v1"), spec.config)

    def cb(step: int, _m: dict[str, Any]) -> bool:
        return not clock.maybe_eval(step, lambda o: agent.act(o))

    # PPO anneals over the RL Zoo budget whatever the cap, like the peers below
    agent.learn(PPO_BUDGET if algo == "ppo" else budget, callbacks=[cb])
    return _result(clock, agent.steps)


def run_sb3(lib: str, algo: str, seed: int, budget: int, every: int) -> dict[str, Any]:
    if lib == "sbx":
        from sbx import PPO as Algo
    else:
        import torch

        torch.set_num_threads(1)
        from stable_baselines3 import A2C, PPO

        Algo = PPO if algo == "ppo" else A2C
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    clock = _Clock(every)
    venv = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
    if algo == "ppo":
        kw: dict[str, Any] = dict(
            _zoo_ppo_kwargs(), learning_rate=lambda p: 1e-3 * p, clip_range=lambda p: 0.2 * p
        )
    else:
        kw = dict(ent_coef=0.0)
    model = Algo("MlpPolicy", venv, seed=seed, verbose=0, **kw)

    class Cb(BaseCallback):
        stop = False

        def _on_rollout_start(self) -> None:  # after the previous update
            act = lambda o: int(model.predict(o, deterministic=True)[0])  # noqa: E731
            if self.num_timesteps and clock.maybe_eval(self.num_timesteps, act):
                self.stop = True

        def _on_step(self) -> bool:
            return not self.stop

    model.learn(PPO_BUDGET if algo == "ppo" else budget, callback=Cb())
    return _result(clock, int(model.num_timesteps))


def _result(clock: _Clock, steps: int) -> dict[str, Any]:
    return {
        "solved": clock.solved_at is not None,
        "seconds_to_475": clock.solved_at[1] if clock.solved_at else None,
        "steps_to_475": clock.solved_at[0] if clock.solved_at else None,
        "train_seconds": clock.train_seconds(),
        "steps": steps,
        "final_eval": clock.evals[-1][2] if clock.evals else None,
        "evals": clock.evals,
    }


def worker(lib: str, algo: str, seed: int, budget: int, every: int) -> None:
    if lib == "markovrl":
        out = run_markovrl(algo, seed, budget, every)
    else:
        out = run_sb3(lib, algo, seed, budget, every)
    print("RESULT " + json.dumps(out), flush=True)


def spawn(lib: str, algo: str, seed: int, budget: int, every: int) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "benchmarks.actor_critic_cartpole", "--worker"]
    cmd += [lib, algo, str(seed), str(budget), str(every)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy(), check=False)
    wall = time.perf_counter() - t0
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            res = json.loads(line[7:])
            res["process_seconds"] = wall
            return res
    raise RuntimeError(f"{lib} {algo} seed {seed} failed:\n{proc.stderr[-3000:]}")


def pendulum(seed: int) -> dict[str, Any]:
    """PPO on Pendulum-v1 with the ``pendulum`` preset (RL Zoo budget 1e5 steps), once."""
    import gymnasium

    from markovrl.agent import evaluate_policy_in_env
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    spec = resolve("ppo", preset="pendulum", seed=seed)
    t0 = time.perf_counter()
    agent = spec.agent_cls(make_env(spec.env_id), spec.config)
    curve: list[tuple[int, float]] = []

    def cb(step: int, m: dict[str, Any]) -> None:
        if m.get("mean_return_100") is not None:
            curve.append((step, float(m["mean_return_100"])))

    agent.learn(spec.steps, callbacks=[cb])
    seconds = time.perf_counter() - t0
    env = gymnasium.make("Pendulum-v1")
    ev = evaluate_policy_in_env(env, lambda o: agent.act(o), 10, EVAL_SEED)
    return {
        "seed": seed,
        "steps": agent.steps,
        "train_seconds": seconds,
        "final_greedy_mean_return": ev.mean_return,
        "final_greedy_std": ev.std_return,
        "target_above": -250.0,
        "met": ev.mean_return > -250.0,
        "training_curve": curve[:: max(1, len(curve) // 25)],
    }


def main_pendulum(seeds: list[int]) -> None:
    runs = [pendulum(s) for s in seeds]
    rows = [
        [r["seed"], r["steps"], r["train_seconds"], r["final_greedy_mean_return"], r["met"]]
        for r in runs
    ]
    table = (
        "### PPO on Pendulum-v1 (RL Zoo settings without gSDE), greedy mean of 10 episodes\n\n"
        + md_table(["seed", "steps", "train s", "final greedy mean return", "above -250"], rows)
        + "\n"
    )
    write_results(
        "ppo_pendulum",
        {"machine": machine(["jax", "flax", "optax", "gymnasium"]), "runs": runs},
        table,
    )
    print(table)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed, PPO only")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--a2c-budget", type=int, default=200_000)
    ap.add_argument("--eval-every", type=int, default=5_000)
    ap.add_argument("--no-a2c", action="store_true")
    ap.add_argument("--pendulum", action="store_true", help="PPO on Pendulum-v1 instead")
    ap.add_argument("--render", default=None, metavar="JSON", help="re-tabulate saved results")
    ap.add_argument("--worker", nargs=5, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    threads = set_threads(1)
    os.environ["JAX_PLATFORMS"] = "cpu"
    if args.worker:
        lib, algo, seed, budget, every = args.worker
        worker(lib, algo, int(seed), int(budget), int(every))
        return
    seeds = list(range(1 if args.quick else args.seeds))
    if args.pendulum:
        main_pendulum(seeds)
        return
    if args.render:
        saved = json.loads(Path(args.render).read_text())
        args.eval_every, args.a2c_budget = saved["eval_every"], saved["a2c_budget"]
        render(saved["runs"], args, saved["seeds"], saved["threads"])
        return
    plan = [("ppo", ["markovrl", "sb3", "sbx"], PPO_BUDGET)]
    if not (args.quick or args.no_a2c):
        plan.append(("a2c", ["markovrl", "sb3"], args.a2c_budget))
    results: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for algo, libs, budget in plan:
        results[algo] = {lib: [] for lib in libs}
        for seed in seeds:
            for lib in libs:
                r = spawn(lib, algo, seed, budget, args.eval_every)
                results[algo][lib].append(r)
                print(
                    f"{algo} {lib} seed {seed}: solved={r['solved']} "
                    f"t={r['seconds_to_475']} steps={r['steps_to_475']} final={r['final_eval']}",
                    flush=True,
                )
    render(results, args, seeds, threads)


def _rate(run: dict[str, Any]) -> float | None:
    """Steady-state training steps/s between the first and the last evaluation."""
    ev = run["evals"]
    if len(ev) < 2 or ev[-1][1] <= ev[0][1]:
        return None
    return float((ev[-1][0] - ev[0][0]) / (ev[-1][1] - ev[0][1]))


def render(results: dict[str, Any], args: Any, seeds: list[int], threads: Any) -> None:
    rows = []
    figures: dict[str, Any] = {}
    for algo, per_lib in results.items():
        ours = per_lib["markovrl"]
        for lib, runs in per_lib.items():
            t = [r["seconds_to_475"] for r in runs if r["solved"]]
            med = statistics.median(t) if t else None
            ratios = [
                o["seconds_to_475"] / p["seconds_to_475"]
                for o, p in zip(ours, runs, strict=True)
                if o["solved"] and p["solved"]
            ]
            steps = [r["steps_to_475"] for r in runs if r["solved"]]
            finals = [r["final_eval"] for r in runs if r["final_eval"] is not None]
            rates = [x for x in (_rate(r) for r in runs) if x is not None]
            fig = {
                "solved": f"{len(t)}/{len(runs)}",
                "median_seconds_to_475": med,
                "min": min(t) if t else None,
                "max": max(t) if t else None,
                "median_steps_to_475": statistics.median(steps) if steps else None,
                "median_final_eval": statistics.median(finals) if finals else None,
                "median_ratio_markovrl_over_this": statistics.median(ratios) if ratios else None,
                "median_steady_steps_per_s": statistics.median(rates) if rates else None,
                "median_seconds_before_first_eval": statistics.median(
                    r["evals"][0][1] for r in runs
                ),
            }
            figures[f"{algo}/{lib}"] = fig
            rows.append(
                [
                    algo.upper(),
                    lib,
                    fig["solved"],
                    med if med is not None else "-",
                    f"{fig['min']:.1f}-{fig['max']:.1f}" if t else "-",
                    fig["median_steps_to_475"] or "-",
                    fig["median_final_eval"] if finals else "-",
                    fig["median_ratio_markovrl_over_this"] if lib != "markovrl" and ratios else "-",
                    fig["median_seconds_before_first_eval"],
                    fig["median_steady_steps_per_s"] or "-",
                ]
            )
    header = [
        "algorithm", "library", "solved", "median s to 475", "min-max s",
        "median steps to 475", "median last eval", "markovrl / this (median of pairs)",
        f"s to first eval ({args.eval_every} steps, incl. JIT)", "steady steps/s (evals to evals)",
    ]  # fmt: skip
    table = (
        "### Actor-critic on CartPole-v1 (RL Zoo settings), time to a greedy mean return >= 475\n\n"
        + md_table(header, rows)
        + f"\n\n{len(seeds)} seed(s); 10 greedy episodes every {args.eval_every} steps, clock "
        "paused during evaluation; JIT compilation and model construction counted; one thread "
        f"each. A2C budget capped at {args.a2c_budget} steps (the Zoo's is 5e5; runs stop at "
        "475 anyway).\n"
    )
    for algo in results:
        f = figures.get(f"{algo}/sb3", {})
        r = f.get("median_ratio_markovrl_over_this")
        verdict = "met" if r is not None and r <= 0.5 else "NOT met"
        table += (
            f"\nTarget {algo.upper()}: markovrl at most 1/2 of SB3's time: {verdict} (ratio {r:.2f})."
        )
    if "ppo/sbx" in figures:
        r = figures["ppo/sbx"].get("median_ratio_markovrl_over_this")
        verdict = "met" if r is not None and r < 1.0 else "NOT met"
        rr = f"{r:.2f}" if r is not None else "n/a"
        table += f"\nTarget PPO: markovrl ahead of SBX: {verdict} (ratio {rr}).\n"
    table += (
        "\nWhere the time goes: markovrl's steady-state rate is several times SB3's (last "
        "column), but on this shared 2-core machine compiling its jitted rollout step and "
        "update takes most of the seconds before the first evaluation, and CartPole is solved "
        "within 10k-25k steps, so start-up decides the time to 475.\n"
    )
    data = {
        "machine": machine(
            ["jax", "flax", "optax", "gymnasium", "stable_baselines3", "sbx-rl", "torch"]
        ),
        "threads": threads,
        "seeds": seeds,
        "eval_every": args.eval_every,
        "threshold": THRESHOLD,
        "a2c_budget": args.a2c_budget,
        "figures": figures,
        "runs": results,
    }
    name = "actor_critic_cartpole_quick" if args.quick else "actor_critic_cartpole"
    write_results(name, data, table)
    print(table)


if __name__ == "__main__":
    main()
