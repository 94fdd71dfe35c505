"""PPO and A2C on CartPole-v1 at the RL Zoo settings: markovrl vs Stable-Baselines3 and SBX.

Same work for everyone: CartPole-v1, the RL Baselines3 Zoo hyperparameters (PPO: 8 envs,
n_steps 32, batch 256, 20 epochs, gamma 0.98, GAE 0.8, lr 1e-3 and clip 0.2 both linear
to 0 over 1e5 steps; A2C: 8 envs, ent_coef 0, the library defaults otherwise), the same
64x64 tanh actor and critic, one thread for XLA and torch. Every ``--eval-every`` steps
(at the first update past each multiple) the run pauses its clock and plays 10 greedy
episodes on a separate env (seeds 10000..10009); it stops at the first mean >= 475 or at
the budget. The clock covers building the agent and learning, JIT compilation included,
evaluations excluded; the seconds spent importing the library are recorded beside it.
Each (library, algorithm, seed) runs in a fresh process, so no run inherits another's
compiled code in memory. markovrl runs twice per seed: *cold*, with an empty persistent
compilation cache (``MARKOVRL_JAX_CACHE`` pointing at a new directory: everything is
compiled), then *warm*, a fresh process reading the cache the cold run filled (import and
cache loads counted). SBX, also JAX, runs as installed (no persistent cache) and, for
the same comparison, warm with JAX's cache on. Order per seed: markovrl cold, SB3,
markovrl warm, SBX, SBX warm.

    .venv/bin/python -m benchmarks.actor_critic_cartpole            # 3 seeds
    .venv/bin/python -m benchmarks.actor_critic_cartpole --quick    # 1 seed, PPO only
    .venv/bin/python -m benchmarks.actor_critic_cartpole --pendulum --seeds 1   # PPO, Box actions
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, set_threads, write_results

COLD, WARM = "markovrl (cold cache)", "markovrl (warm cache)"
SBX_WARM = "sbx (warm JAX cache)"
ROWS: dict[str, Any] = {  # row -> (library, worker environment) given the cache dirs
    COLD: lambda ours, theirs: ("markovrl", {"MARKOVRL_JAX_CACHE": ours}),
    WARM: lambda ours, theirs: ("markovrl", {"MARKOVRL_JAX_CACHE": ours}),
    "sb3": lambda ours, theirs: ("sb3", {}),
    "sbx": lambda ours, theirs: ("sbx", {}),
    SBX_WARM: lambda ours, theirs: (
        "sbx",
        {"JAX_COMPILATION_CACHE_DIR": theirs, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.2"},
    ),
}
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
    t0 = time.perf_counter()
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    # imports JAX; the preset's own periodic evaluation is off: the clock evaluates here
    spec = resolve(algo, preset="cartpole", seed=seed, steps=budget, overrides={"eval_every": 0})
    import_seconds = time.perf_counter() - t0
    jit = _jit_clock()
    clock = _Clock(every)
    agent = spec.agent_cls(make_env("CartPole-v1"), spec.config)

    def cb(step: int, _m: dict[str, Any]) -> bool:
        return not clock.maybe_eval(step, lambda o: agent.act(o))

    # PPO anneals over the RL Zoo budget whatever the cap, like the peers below
    agent.learn(PPO_BUDGET if algo == "ppo" else budget, callbacks=[cb])
    return {**_result(clock, agent.steps, import_seconds), **jit}


def _jit_clock() -> dict[str, float]:
    """Seconds JAX spends tracing/lowering and in XLA's compiler, summed as they happen.

    Read from JAX's own duration events (``jax.monitoring``); a program loaded from the
    persistent cache records no compile time.
    """
    from jax import monitoring

    out = {"jit_trace_seconds": 0.0, "xla_compile_seconds": 0.0}
    names = {
        "/jax/core/compile/jaxpr_trace_duration": "jit_trace_seconds",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "jit_trace_seconds",
        "/jax/core/compile/backend_compile_duration": "xla_compile_seconds",
    }

    def listen(event: str, duration_secs: float, **_: str | int) -> None:
        if event in names:
            out[names[event]] += duration_secs

    monitoring.register_event_duration_secs_listener(listen)
    return out


def run_sb3(lib: str, algo: str, seed: int, budget: int, every: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    Algo: Any
    if lib == "sbx":
        from sbx import PPO as SbxPPO

        Algo = SbxPPO
    else:
        import torch

        torch.set_num_threads(1)
        from stable_baselines3 import A2C, PPO

        Algo = PPO if algo == "ppo" else A2C
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    import_seconds = time.perf_counter() - t0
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
    return _result(clock, int(model.num_timesteps), import_seconds)


def _result(clock: _Clock, steps: int, import_seconds: float) -> dict[str, Any]:
    return {
        "import_seconds": import_seconds,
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


def spawn(
    lib: str, algo: str, seed: int, budget: int, every: int, env: dict[str, str] | None = None
) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "benchmarks.actor_critic_cartpole", "--worker"]
    cmd += [lib, algo, str(seed), str(budget), str(every)]
    full = os.environ.copy()
    for k in ("JAX_COMPILATION_CACHE_DIR", "MARKOVRL_JAX_CACHE"):
        full.pop(k, None)  # each row states its own cache
    full["MARKOVRL_JAX_CACHE"] = "off"
    full.update(env or {})
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=full, check=False)
    wall = time.perf_counter() - t0
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            res = json.loads(line[7:])
            res["process_seconds"] = wall
            res["load_average_1min_before"] = load_before
            res["cache"] = {k: v for k, v in (env or {}).items() if "CACHE" in k}
            return res
    raise RuntimeError(f"{lib} {algo} seed {seed} failed:\n{proc.stderr[-3000:]}")


def pendulum(seed: int) -> dict[str, Any]:
    """PPO on Pendulum-v1 with the ``pendulum`` preset (RL Zoo budget 1e5 steps), once."""
    import gymnasium

    from markovrl.agent import evaluate_policy_in_env
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    spec = resolve("ppo", preset="pendulum", seed=seed, overrides={"eval_every": 0})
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
        render(saved["runs"], args, saved["seeds"], saved["threads"], saved.get("load_average"))
        return
    plan = [("ppo", [COLD, "sb3", WARM, "sbx", SBX_WARM], PPO_BUDGET)]
    if not (args.quick or args.no_a2c):
        plan.append(("a2c", [COLD, "sb3", WARM], args.a2c_budget))
    results: dict[str, dict[str, list[dict[str, Any]]]] = {}
    load = {"before": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="markovrl-bench-jax-") as tmp:
        for algo, rows, budget in plan:
            results[algo] = {row: [] for row in rows}
            for seed in seeds:
                ours = str(Path(tmp) / f"markovrl-{algo}-{seed}")  # new, empty: cold
                theirs = str(Path(tmp) / f"sbx-{algo}-{seed}")
                for row in rows:
                    lib, env = ROWS[row](ours, theirs)
                    if row == SBX_WARM:  # fill SBX's cache first, outside the measurement
                        spawn(lib, algo, seed, budget, args.eval_every, env)
                    r = spawn(lib, algo, seed, budget, args.eval_every, env)
                    results[algo][row].append(r)
                    print(
                        f"{algo} {row} seed {seed}: solved={r['solved']} "
                        f"t={r['seconds_to_475']} steps={r['steps_to_475']} "
                        f"import={r['import_seconds']:.2f} load={r['load_average_1min_before']:.1f}",
                        flush=True,
                    )
    load["after"] = os.getloadavg()
    render(results, args, seeds, threads, load)


def _rate(run: dict[str, Any]) -> float | None:
    """Steady-state training steps/s between the first and the last evaluation."""
    ev = run["evals"]
    if len(ev) < 2 or ev[-1][1] <= ev[0][1]:
        return None
    return float((ev[-1][0] - ev[0][0]) / (ev[-1][1] - ev[0][1]))


def _ratio_of_medians(
    num: list[dict[str, Any]], den: list[dict[str, Any]], key: str
) -> float | None:
    """``median(num) / median(den)``, the issue's "at most 1/2 of SB3's median".

    An unsolved run counts as infinitely slow, so it can only raise its side's median.
    """

    def med(runs: list[dict[str, Any]]) -> float:
        return statistics.median(_secs(r, key) if r["solved"] else math.inf for r in runs)

    a, b = med(num), med(den)
    return a / b if math.isfinite(a) and math.isfinite(b) else None


def _ratio(num: list[dict[str, Any]], den: list[dict[str, Any]], key: str) -> float | None:
    """Median over seeds of ``num / den`` where both solved (the pairs share a seed)."""
    r = [
        _secs(o, key) / _secs(p, key)
        for o, p in zip(num, den, strict=True)
        if o["solved"] and p["solved"]
    ]
    return statistics.median(r) if r else None


def _secs(run: dict[str, Any], key: str) -> float:
    t = float(run["seconds_to_475"])
    return t + float(run.get("import_seconds", 0.0)) if key == "with_import" else t


def _where_the_time_goes(results: dict[str, Any], figures: dict[str, Any]) -> str:
    """The closing paragraph, from the cold runs' measured trace and compile seconds."""
    parts = []
    for algo, per_row in results.items():
        cold = [r for r in per_row.get(COLD, []) if "xla_compile_seconds" in r]
        sb3 = figures.get(f"{algo}/sb3", {}).get("median_seconds_to_475")
        if not cold or not sb3:
            continue
        comp = statistics.median(r["xla_compile_seconds"] for r in cold)
        trace = statistics.median(r["jit_trace_seconds"] for r in cold)
        parts.append(
            f"{algo.upper()} {trace:.2f} s tracing and {comp:.2f} s in XLA's compiler "
            f"(together {100 * (trace + comp) / sb3:.0f}% of SB3's median time to 475)"
        )
    measured = "; ".join(parts) if parts else "not measured in these runs"
    return (
        "\nWhere the time goes: markovrl's steady-state rate is several times SB3's (last "
        "column; MLP policies act in numpy on the host, GAE runs in numpy, and only the "
        "update is compiled). Cold, building that update takes most of the seconds before "
        f"the first evaluation (medians of the cold runs: {measured}; measured from JAX's "
        "compile events). CartPole is solved within 5k-55k steps, so start-up and each "
        "seed's luck decide the time to 475. Warm, the compiled update is read from "
        "~/.cache/markovrl/jax (MARKOVRL_JAX_CACHE) in a fraction of a second.\n"
    )


def render(
    results: dict[str, Any], args: Any, seeds: list[int], threads: Any, load: Any = None
) -> None:
    rows = []
    figures: dict[str, Any] = {}
    for algo, per_row in results.items():
        for name, runs in per_row.items():
            t = [r["seconds_to_475"] for r in runs if r["solved"]]
            ti = [_secs(r, "with_import") for r in runs if r["solved"]]
            steps = [r["steps_to_475"] for r in runs if r["solved"]]
            finals = [r["final_eval"] for r in runs if r["final_eval"] is not None]
            rates = [x for x in (_rate(r) for r in runs) if x is not None]
            fig = {
                "solved": f"{len(t)}/{len(runs)}",
                "median_seconds_to_475": statistics.median(t) if t else None,
                "min": min(t) if t else None,
                "max": max(t) if t else None,
                "median_seconds_to_475_with_import": statistics.median(ti) if ti else None,
                "median_import_seconds": statistics.median(r["import_seconds"] for r in runs),
                "median_steps_to_475": statistics.median(steps) if steps else None,
                "median_final_eval": statistics.median(finals) if finals else None,
                "median_steady_steps_per_s": statistics.median(rates) if rates else None,
                "median_seconds_before_first_eval": statistics.median(
                    r["evals"][0][1] for r in runs
                ),
            }
            figures[f"{algo}/{name}"] = fig
            rows.append(
                [
                    algo.upper(),
                    name,
                    fig["solved"],
                    fig["median_seconds_to_475"] if t else "-",
                    f"{fig['min']:.1f}-{fig['max']:.1f}" if t else "-",
                    fig["median_seconds_to_475_with_import"] if ti else "-",
                    fig["median_import_seconds"],
                    fig["median_steps_to_475"] or "-",
                    fig["median_seconds_before_first_eval"],
                    fig["median_steady_steps_per_s"] or "-",
                ]
            )
    header = [
        "algorithm", "library (compilation cache)", "solved", "median s to 475",
        "min-max s", "median s to 475 + import", "median import s", "median steps to 475",
        f"s to first eval ({args.eval_every} steps, incl. JIT)", "steady steps/s (evals to evals)",
    ]  # fmt: skip
    table = (
        "### Actor-critic on CartPole-v1 (RL Zoo settings), time to a greedy mean return >= 475\n\n"
        + md_table(header, rows)
        + f"\n\n{len(seeds)} seed(s); 10 greedy episodes every {args.eval_every} steps, clock "
        "paused during evaluation; JIT compilation (or loading it from the cache) and model "
        "construction counted; imports in their own column; one thread each; every run a "
        "fresh process. *cold cache*: markovrl's persistent compilation cache empty, "
        "everything compiled; *warm cache*: a fresh process reading the cache the cold run "
        "of the same seed filled. SBX runs as installed (no persistent cache) and with JAX's "
        f"cache warm. A2C budget capped at {args.a2c_budget} steps (the Zoo's is 5e5; runs "
        "stop at 475 anyway).\n"
    )
    if load is not None:
        table += (
            f"\nLoad average (1, 5, 15 min) on this shared {os.cpu_count()}-core machine: "
            f"{', '.join(f'{x:.1f}' for x in load['before'])} before, "
            f"{', '.join(f'{x:.1f}' for x in load['after'])} after.\n"
        )
    ratios: dict[str, Any] = {}
    table += (
        "\nTargets (the issue's: markovrl's median time over the peer's median, clock as in "
        "the table; with imports in brackets; then the median over seeds of the per-seed "
        "ratio, whose pairs share only a seed number, not a trajectory):\n\n"
    )
    for algo, per_row in results.items():
        checks = [(COLD, "sb3", 0.5, "<="), (WARM, "sb3", 0.5, "<=")]
        if algo == "ppo":
            checks += [(COLD, "sbx", 1.0, "<"), (WARM, "sbx", 1.0, "<"), (WARM, SBX_WARM, 1.0, "<")]
        for ours, peer, bound, op in checks:
            if ours not in per_row or peer not in per_row:
                continue
            r = _ratio_of_medians(per_row[ours], per_row[peer], "clock")
            ri = _ratio_of_medians(per_row[ours], per_row[peer], "with_import")
            rp = _ratio(per_row[ours], per_row[peer], "clock")
            ok = r is not None and (r <= bound if op == "<=" else r < bound)
            ratios[f"{algo}/{ours} over {peer}"] = {
                "ratio_of_medians": r,
                "ratio_of_medians_with_import": ri,
                "median_per_seed_ratio": rp,
                "met": ok,
            }
            goal = "at most 1/2 of" if bound == 0.5 else "ahead of"

            def fmt(x: float | None) -> str:
                return f"{x:.2f}" if x is not None else "n/a"

            table += (
                f"- {algo.upper()} {ours} {goal} {peer} (medians): {'met' if ok else 'NOT met'} "
                f"(ratio {fmt(r)} [{fmt(ri)}]; per-seed ratios' median {fmt(rp)})\n"
            )
    table += _where_the_time_goes(results, figures)
    data = {
        "machine": machine(
            ["jax", "flax", "optax", "gymnasium", "stable_baselines3", "sbx-rl", "torch"]
        ),
        "load_average": load,
        "threads": threads,
        "seeds": seeds,
        "eval_every": args.eval_every,
        "threshold": THRESHOLD,
        "a2c_budget": args.a2c_budget,
        "figures": figures,
        "targets": ratios,
        "runs": results,
    }
    name = "actor_critic_cartpole_quick" if args.quick else "actor_critic_cartpole"
    write_results(name, data, table)
    print(table)


if __name__ == "__main__":
    main()
