"""Ten seeds on CartPole-v1 in one command (``--seeds``) against one seed and against SBX.

What is measured is what a user waits for: the whole command
``markovrl train ALGO --env CartPole-v1 --preset cartpole --seeds 0-9 --out DIR`` (ALGO
``dqn`` or ``ppo``) in a fresh process (start-up, imports, JIT compilation, periodic and
final evaluations, checkpoints and metrics of every seed included), beside the whole
command of one seed (``--seed 0``) and beside SBX training the same seeds one after
another at the same settings with the same periodic evaluation (10 greedy episodes, reset
seeds 10000..10009, every 5000 steps, through :func:`markovrl.agent.evaluate_policy_in_env`):
for DQN ``benchmarks.dqn_cartpole --libs sbx`` (the RL Zoo settings), for PPO
:func:`sbx_ppo` (the RL Zoo settings of ``--preset cartpole``), each seed's ``learn()``
alone in its own process (SBX's start-up is not counted, ours is). The batch runs once per
``--seed-updates`` mode (``separate``: each seed's own compiled update in turn, the CPU
default; ``vmap``: one vmap-ed update of all seeds); everything alternates round by round. Targets (issue "Ten seeds at the price of one"): the batch in at most 2x
one seed's wall time and at least 5x faster than SBX's seeds in sequence.

Quality is each seed's delivered (``best/``) and final greedy evaluation, read back from the
run folders by :mod:`markovrl.report` (IQM and mean with 95% stratified bootstrap
intervals), beside SBX's. With ``--lone`` every seed is also trained alone (one command
each), and the table says how many seeds' outcomes equal their batched twin's and gives a
Mann-Whitney U test of the two sets of final scores. Threads: XLA's default (both cores).

    .venv/bin/python -m benchmarks.seeds_cartpole [--algo dqn|ppo] [--seeds 0-9]
        [--steps N] [--rounds 3] [--modes separate,vmap] [--lone] [--quick]
    .venv/bin/python -m benchmarks.seeds_cartpole --updates [--algo ppo]  # one training phase
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, ratio_median, summary, write_results

NAME = "seeds_cartpole"
SOLVED, EVERY, EPISODES, EVAL_SEED = 475.0, 5_000, 10, 10_000
STEPS = {"dqn": 50_000, "ppo": 100_000}  # the cartpole preset's budgets
QUICK_STEPS = {"dqn": 6_000, "ppo": 10_240}


def run_command(algo: str, steps: int, preset: str, which: list[str]) -> dict[str, Any]:
    """The whole ``markovrl train`` command (``which``: ``--seeds L`` or ``--seed S``), timed
    from outside; each seed's scores read back from its run folder."""
    from markovrl.report import read_scores

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "markovrl", "train", algo, "--env", "CartPole-v1"]
        cmd += ["--preset", preset, *which, "--steps", str(steps), "--out", str(out), "--quiet"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"markovrl train {' '.join(which)} failed: {proc.stderr[-2000:]}")
        scores = read_scores([out])
    return {
        "wall_seconds": wall,
        "per_seed": [
            {"seed": s.seed, "final": s.final, "delivered": s.best, "steps": s.steps}
            for s in scores
        ],
    }


def sbx_ppo(seed: int, steps: int) -> dict[str, Any]:
    """SBX's PPO at ``--preset cartpole``'s settings, ``learn()`` timed, evaluated as ours."""
    import gymnasium
    from sbx import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from markovrl.agent import evaluate_policy_in_env

    model = PPO(
        "MlpPolicy",
        make_vec_env("CartPole-v1", n_envs=8, seed=seed),
        n_steps=32,
        batch_size=256,
        gae_lambda=0.8,
        gamma=0.98,
        n_epochs=20,
        ent_coef=0.0,
        learning_rate=lambda p: 1e-3 * p,
        clip_range=lambda p: 0.2 * p,
        seed=seed,
        verbose=0,
    )
    eval_env = gymnasium.make("CartPole-v1")
    evals: list[tuple[int, float]] = []
    due = [EVERY]

    def act(o: Any) -> int:
        return int(model.predict(o, deterministic=True)[0])

    class Eval(BaseCallback):
        def _on_rollout_start(self) -> None:  # after each update, as markovrl's periodic eval
            if self.num_timesteps >= due[0]:
                due[0] += EVERY
                res = evaluate_policy_in_env(eval_env, act, episodes=EPISODES, seed=EVAL_SEED)
                evals.append((self.num_timesteps, res.mean_return))

        def _on_step(self) -> bool:
            return True

    t0 = time.perf_counter()
    model.learn(steps, callback=Eval())
    wall = time.perf_counter() - t0
    final = evaluate_policy_in_env(eval_env, act, episodes=EPISODES, seed=EVAL_SEED).mean_return
    return {
        "seed": seed,
        "wall_seconds": wall,
        "final": final,
        "delivered": max([r for _, r in evals], default=final),
        "evals": evals,
    }


def run_sbx(algo: str, seeds: list[int], seeds_text: str, steps: int, name: str) -> dict[str, Any]:
    """SBX's seeds one after another, each in its own process; the sum of their learn() times."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path.cwd()), *sys.path])}
    if algo == "dqn":
        cmd = [sys.executable, "-m", "benchmarks.dqn_cartpole", "--libs", "sbx"]
        cmd += ["--seeds", seeds_text, "--steps", str(steps), "--name", name]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
        if proc.returncode != 0:
            raise RuntimeError(f"sbx failed: {proc.stderr[-2000:]}")
        results = Path(__file__).resolve().parent / "results" / f"{name}.json"
        per = json.loads(results.read_text())["runs"]["sbx"]
    else:
        per = []
        for s in seeds:
            code = (
                "import json; from benchmarks.seeds_cartpole import sbx_ppo; "
                f"print(json.dumps(sbx_ppo({s}, {steps})))"
            )
            proc = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, check=False, env=env
            )
            if proc.returncode != 0:
                raise RuntimeError(f"sbx ppo failed: {proc.stderr[-2000:]}")
            per.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return {
        "wall_seconds": sum(r["wall_seconds"] for r in per),  # learn() alone, seed after seed
        "per_seed": [
            {"seed": r["seed"], "final": r["final"], "delivered": r["delivered"]} for r in per
        ],
    }


def _quality(per_seed: list[dict[str, Any]], key: str) -> tuple[str, str, str]:
    from markovrl.stats import aggregate

    xs = [r[key] for r in per_seed if r.get(key) is not None]
    if not xs:
        return "-", "-", "-"
    agg = aggregate(xs)
    return f"{sum(x >= SOLVED for x in xs)}/{len(xs)}", str(agg["iqm"]), str(agg["mean"])


def _n(x: float | None) -> str:
    return "-" if x is None else f"{x:.0f}"


def lone_comparison(batched: list[dict[str, Any]], lone: list[dict[str, Any]]) -> dict[str, Any]:
    """How many seeds' outcomes equal their twin's, and a Mann-Whitney U test of the finals."""
    from scipy.stats import mannwhitneyu

    by_seed = {r["seed"]: r for r in lone}
    same = [
        r["seed"]
        for r in batched
        if r["seed"] in by_seed
        and (r["final"], r["delivered"])
        == (by_seed[r["seed"]]["final"], by_seed[r["seed"]]["delivered"])
    ]
    a = [r["final"] for r in batched]
    b = [r["final"] for r in lone]
    p = float(mannwhitneyu(a, b).pvalue) if a != b else 1.0
    return {"seeds_equal": same, "n": len(batched), "mann_whitney_p_final": p}


def table(res: dict[str, Any], algo: str, seeds: list[int], steps: int, preset: str) -> str:
    n = len(seeds)
    head = ["command", "wall s (median [min, max])", "per seed s"]
    rows = []
    sides = [
        (f"markovrl train {algo} --preset {preset} --seeds --seed-updates {m} "
         f"({n} seeds, whole command)", res[f"batch_{m}"], n)
        for m in res["modes"]
    ]  # fmt: skip
    sides += [
        (f"markovrl train {algo} --preset {preset} --seed {seeds[0]} (one seed, whole command)",
         res["one_seed"], 1),
        (f"SBX {algo.upper()} learn(), {n} seeds one after another", res["sbx"], n),
    ]  # fmt: skip
    for label, walls, k in sides:
        s = summary(walls)
        rows.append(
            [label, f"{s['median']:.1f} [{s['min']:.1f}, {s['max']:.1f}]", f"{s['median'] / k:.1f}"]
        )
    text = md_table(head, rows) + "\n\n"
    for m in res["modes"]:
        vs_one = ratio_median(res[f"batch_{m}"], res["one_seed"])
        vs_sbx = ratio_median(res["sbx"], res[f"batch_{m}"])
        text += (
            f"{n} seeds batched ({m}) / one seed: median ratio {vs_one:.2f} (target <= 2: "
            f"{'met' if vs_one <= 2 else 'MISSED'}); SBX's {n} seeds in sequence / the batch: "
            f"{vs_sbx:.2f}x (target >= 5: {'met' if vs_sbx >= 5 else 'MISSED'}). "
        )
    text += "Ratios are medians of round-by-round ratios.\n\n"
    qhead = ["library", "delivered >= 475", "delivered IQM [95% CI]", "delivered mean [95% CI]",
             "final >= 475", "final IQM [95% CI]", "final mean [95% CI]",
             "per-seed delivered / final"]  # fmt: skip
    qrows = []
    sides = [(f"markovrl --seeds ({m})", res["quality"][f"markovrl_{m}"]) for m in res["modes"]]
    if "lone" in res["quality"]:
        sides.append(("markovrl, each seed alone", res["quality"]["lone"]))
    sides.append(("SBX", res["quality"]["sbx"]))
    for lib, per in sides:
        d, f = _quality(per, "delivered"), _quality(per, "final")
        cells = ", ".join(f"{_n(r['delivered'])}/{_n(r['final'])}" for r in per)
        qrows.append([lib, *d, *f, cells])
    text += md_table(qhead, qrows)
    for m, c in res.get("lone_comparison", {}).items():
        text += (
            f"\n\nBatched ({m}) against alone: {len(c['seeds_equal'])} of {c['n']} seeds end "
            "with the same delivered and final evaluation; Mann-Whitney U on the final scores: "
            f"p = {c['mann_whitney_p_final']:.3g}."
        )
    text += (
        f"\n\nCartPole-v1, {steps} steps per seed, seeds {seeds[0]}..{seeds[-1]}; greedy "
        f"evaluation of {EPISODES} episodes every {EVERY} steps; delivered = best/ (the best "
        "evaluation's policy), final = the last. Quality from the first round.\n"
    )
    return text


def _update_members(algo: str, n: int) -> tuple[Any, list[tuple[Any, ...]], Any, int]:
    """N seeds' agents at ``--preset cartpole`` and one update's arguments per seed: the
    agents, the members, the config and the number of such updates in a whole run."""
    import jax.numpy as jnp
    import numpy as np

    from markovrl.deep.seeds import seed_agents
    from markovrl.training import resolve

    cfg = resolve(algo, "CartPole-v1", preset="cartpole", steps=STEPS[algo]).config
    if algo == "dqn":
        from markovrl.deep.dqn import DQN

        agents = seed_agents(DQN, "CartPole-v1", cfg, range(n))
        members: list[tuple[Any, ...]] = []
        for a in agents:
            a.learn(cfg.learning_starts + 1)  # the replay memory filled, nothing learned yet
            batch = a.buffer.sample(a.rng, cfg.batch_size, n_batches=cfg.gradient_steps)
            state = (a.params, a.target_params, a.opt_state, jnp.asarray(0, jnp.int32))
            members.append((state, batch, None))
        phases = (STEPS[algo] - cfg.learning_starts) // cfg.train_freq
        return agents, members, cfg, phases
    from markovrl.deep.ppo import PPO

    agents = seed_agents(PPO, "CartPole-v1", cfg, range(n))
    members = []
    for a in agents:
        collector = a._ensure_collector()
        collector.reset(a.config.seed)
        rollout, _ = collector.collect(cfg.n_steps, a._key)
        extras = {k: np.float32(v) for k, v in a._update_extras(1.0).items()}
        members.append((a._theta, a.opt_state, a._key, a._batch(rollout), np.float32(1e-3), extras))
    return agents, members, cfg, STEPS[algo] // (cfg.n_steps * cfg.n_envs)


def time_updates(algo: str, counts: list[int], rounds: int) -> dict[str, Any]:
    """Training only: one training phase of ``--preset cartpole`` (DQN: ``gradient_steps``
    updates; PPO: ``n_epochs`` over one rollout) for N seeds, each seed's own compiled
    update in turn against one vmap-ed call, alternating; and that times a whole run's
    phases, the arithmetic a batch of N seeds cannot do without."""
    import jax

    from markovrl.deep import actor_critic_update, dqn_update
    from markovrl.deep.seeds import batched_call

    take = dqn_update.train_phase if algo == "dqn" else actor_critic_update.train_step
    out: dict[str, Any] = {}
    for n in counts:
        agents, members, cfg, phases = _update_members(algo, n)
        calls = {m: batched_call(take(agents[0]), m) for m in ("separate", "vmap")}
        seconds: dict[str, list[float]] = {m: [] for m in calls}
        for call in calls.values():
            jax.block_until_ready(call(tuple(members)))  # compile
        for _ in range(rounds):
            for m, call in calls.items():
                t0 = time.perf_counter()
                jax.block_until_ready(call(tuple(members)))
                seconds[m].append(time.perf_counter() - t0)
        out[str(n)] = {m: summary(v) for m, v in seconds.items()}
        out[str(n)]["vmap_over_separate"] = ratio_median(seconds["vmap"], seconds["separate"])
        out[str(n)]["phases_per_run"] = phases
        print(f"{n} seeds: " + ", ".join(f"{m} {summary(v)['median'] * 1e3:.0f} ms"
                                         for m, v in seconds.items()), flush=True)  # fmt: skip
    out["net_arch"] = list(cfg.net_arch)
    if algo == "dqn":
        out["phase"] = (
            f"{cfg.gradient_steps} updates on minibatches of {cfg.batch_size}, "
            f"one phase every {cfg.train_freq} env steps"
        )
    else:
        out["phase"] = (
            f"{cfg.n_epochs} epochs over a rollout of {cfg.n_steps * cfg.n_envs} steps in "
            f"minibatches of {cfg.batch_size}"
        )
    return out


def main_updates(algo: str, rounds: int) -> None:
    res = time_updates(algo, [1, 3, 10], rounds)
    phases = res["1"]["phases_per_run"]
    one_seed = run_command(algo, STEPS[algo], "cartpole", ["--seed", "0"])["wall_seconds"]
    head = ["seeds", "separate ms (median)", "vmap ms (median)", "vmap / separate",
            f"a run's {phases} phases, s (faster mode)", "over one seed's whole command"]  # fmt: skip
    rows = []
    for n in ("1", "3", "10"):
        r = res[n]
        run_s = min(r["separate"]["median"], r["vmap"]["median"]) * phases
        rows.append([n, f"{r['separate']['median'] * 1e3:.1f}", f"{r['vmap']['median'] * 1e3:.1f}",
                     f"{r['vmap_over_separate']:.2f}", f"{run_s:.1f}", f"{run_s / one_seed:.2f}"])  # fmt: skip
    what = res["phase"]
    arch = "x".join(str(w) for w in res["net_arch"])
    text = md_table(head, rows) + (
        f"\n\nTraining only (labelled so): one training phase of {algo.upper()} at --preset "
        f"cartpole ({what}; hidden layers {arch}) for N seeds, on XLA:CPU; median of {rounds} "
        f"alternating calls; `--seed-updates auto` takes separate on a CPU. The last column is "
        f"a run's phases for N seeds over the whole one-seed command, timed in the same sitting "
        f"({one_seed:.1f} s): where it exceeds 2 the issue's target (N seeds in at most 2x one "
        f"seed's wall time) is out of reach on this CPU whatever the host does.\n"
    )
    data = {"benchmark": NAME, "settings": {"algo": algo, "rounds": rounds, "threads": "XLA default"},
            "updates": res, "one_seed_command_seconds": one_seed, "load_average": os.getloadavg(),
            "machine": machine(["jax", "flax", "optax"])}  # fmt: skip
    write_results(f"{NAME}_updates" + ("" if algo == "dqn" else f"_{algo}"), data, text)
    print(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--algo", choices=("dqn", "ppo"), default="dqn")
    ap.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 0,3,5 (default: 0-9)")
    ap.add_argument("--steps", type=int, default=None, help="default: the preset's budget")
    ap.add_argument("--preset", default="cartpole")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default: 3)")
    ap.add_argument("--lone", action="store_true", help="also train every seed alone")
    ap.add_argument("--modes", default="separate,vmap", help="--seed-updates modes to time")
    ap.add_argument("--quick", action="store_true", help="seeds 0-2, a few thousand steps, 1 round")
    ap.add_argument("--updates", action="store_true", help="time one training phase only")
    args = ap.parse_args()
    if args.updates:
        main_updates(args.algo, 3 if args.quick else 5)
        return
    from markovrl.batch_runs import parse_seeds

    algo = args.algo
    seeds_text = "0-2" if args.quick else args.seeds
    steps = QUICK_STEPS[algo] if args.quick else (args.steps or STEPS[algo])
    rounds = 1 if args.quick else args.rounds
    name = f"{NAME}_{algo}" + ("_quick" if args.quick else "")
    seeds = list(parse_seeds(seeds_text))
    modes = [m for m in args.modes.split(",") if m]
    walls: dict[str, list[float]] = {f"batch_{m}": [] for m in modes}
    walls.update({"one_seed": [], "sbx": []})
    res: dict[str, Any] = {"modes": modes, "quality": {}}
    runs: list[dict[str, Any]] = []
    for k in range(rounds):
        r: dict[str, Any] = {}
        for m in modes:
            flags = ["--seeds", seeds_text, "--seed-updates", m]
            r[f"batch_{m}"] = run_command(algo, steps, args.preset, flags)
        r["one_seed"] = run_command(algo, steps, args.preset, ["--seed", str(seeds[0])])
        r["sbx"] = run_sbx(algo, seeds, seeds_text, steps, f"{name}_sbx")
        for key, v in r.items():
            walls[key].append(v["wall_seconds"])
        if k == 0:
            res["quality"] = {f"markovrl_{m}": r[f"batch_{m}"]["per_seed"] for m in modes}
            res["quality"]["sbx"] = r["sbx"]["per_seed"]
        runs.append(r)
        print(f"round {k}: " + ", ".join(f"{key} {v['wall_seconds']:.1f} s" for key, v in r.items()),
              flush=True)  # fmt: skip
    if args.lone:
        lone = [run_command(algo, steps, args.preset, ["--seed", str(x)]) for x in seeds]
        res["quality"]["lone"] = [r["per_seed"][0] for r in lone]
        res["lone_comparison"] = {
            m: lone_comparison(res["quality"][f"markovrl_{m}"], res["quality"]["lone"])
            for m in modes
        }
    text = table({**walls, **res}, algo, seeds, steps, args.preset)
    data = {
        "benchmark": NAME,
        "settings": {
            "algo": algo,
            "seeds": seeds,
            "steps": steps,
            "preset": args.preset,
            "rounds": rounds,
            "every": EVERY,
            "episodes": EPISODES,
            "eval_seed": EVAL_SEED,
            "threads": {"markovrl": "XLA default", "sbx": "XLA default"},
        },
        "walls": {k: {"seconds": v, **summary(v)} for k, v in walls.items()},
        "ratios": {
            m: {
                "batch_over_one_seed": ratio_median(walls[f"batch_{m}"], walls["one_seed"]),
                "sbx_sequence_over_batch": ratio_median(walls["sbx"], walls[f"batch_{m}"]),
            }
            for m in modes
        },
        **res,
        "runs": runs,
        "load_average": os.getloadavg(),
        "machine": machine(["jax", "flax", "optax", "gymnasium", "sbx-rl", "scipy"]),
    }
    write_results(name, data, text)
    print(text)


if __name__ == "__main__":
    main()
