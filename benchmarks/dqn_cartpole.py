"""DQN on CartPole-v1, 50k steps, over seeds: markovrl's whole command vs SBX and SB3 learn().

What is measured is what a user waits for and gets. markovrl: the whole command
``markovrl train dqn --env CartPole-v1 --preset PRESET --seed S --out DIR`` in a fresh
process (start-up, imports, JIT compilation, periodic and final evaluation, checkpoints
and metrics included); its *delivered* policy is the run's ``best/`` checkpoint (the
highest periodic greedy evaluation) and its *final* policy the last one, both read from
``summary.json``. SB3 and SBX: ``learn()`` alone at the RL Zoo settings (lr 2.3e-3, batch
64, buffer 100k, learning_starts 1000, target every 10 env steps, train_freq 256,
gradient_steps 128, epsilon 1 -> 0.04 over 16% of the run, MLP 256x256), with a callback
that evaluates the greedy policy every 5k steps exactly as markovrl does (10 episodes,
reset seeds 10000..10009, through :func:`markovrl.agent.evaluate_policy_in_env`); their
delivered policy is the best of those evaluations (what RL Zoo's EvalCallback keeps),
their final the last. Each side runs at its best thread count: markovrl and SBX with
XLA's default (both cores), SB3 with torch on one thread (its best on this machine).
Libraries alternate seed by seed, so the time ratios are side by side.

Quality is reported as Agarwal et al. (2021) recommend: per-seed scores, the count of
seeds at >= 475, and IQM and mean with 95% stratified bootstrap intervals
(:mod:`markovrl.stats`).

    .venv/bin/python -m benchmarks.dqn_cartpole [--seeds 0-9]
        [--libs markovrl,markovrl:cartpole-zoo,sbx,sb3] [--preset cartpole] [--quick]

``--profile`` writes the timing breakdown of the command instead (where its wall time goes,
with a cold and a warm JAX cache: :mod:`benchmarks.dqn_cartpole_profile`, first seed).

``markovrl:PRESET`` in ``--libs`` runs the command with that preset beside the default
one (``cartpole-zoo``: the Zoo's settings exactly, the like-for-like comparison).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, write_results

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
EVERY, EPISODES, EVAL_SEED, SOLVED = 5_000, 10, 10_000, 475.0


def run_markovrl(seed: int, steps: int, preset: str) -> dict[str, Any]:
    """The whole ``markovrl train`` command, timed from outside; scores from its summary."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "markovrl", "train", "dqn", "--env", "CartPole-v1"]
        cmd += ["--preset", preset, "--seed", str(seed), "--steps", str(steps)]
        cmd += ["--out", str(out), "--quiet"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"markovrl train failed: {proc.stderr[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        evals = _eval_rows(out / "metrics.csv")
    first = next((s for s, r in evals if r >= SOLVED), None)
    return {
        "wall_seconds": wall,
        "train_seconds": summary.get("train_seconds"),
        "final": summary["eval"]["mean_return"],
        "delivered": summary["best"]["mean_return"] if summary.get("best") else None,
        "delivered_step": summary["best"]["step"] if summary.get("best") else None,
        "first_solved_step": first,
        "evals": evals,
    }


def _preset(lib: str, default: str) -> str:
    """``markovrl`` runs ``--preset``'s preset; ``markovrl:NAME`` runs preset NAME."""
    return lib.partition(":")[2] or default


def _eval_rows(path: Path) -> list[tuple[int, float]]:
    import csv

    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [
        (int(float(r["step"])), float(r["eval/mean_return"]))
        for r in rows
        if r.get("eval/mean_return") not in (None, "")
    ]


def _run_peer(lib: str, seed: int, steps: int) -> dict[str, Any]:
    import gymnasium
    from stable_baselines3.common.callbacks import BaseCallback

    from markovrl.agent import evaluate_policy_in_env

    if lib == "sb3":
        import torch
        from stable_baselines3 import DQN

        torch.set_num_threads(1)
        extra: dict[str, Any] = {"device": "cpu"}
    else:
        from sbx import DQN  # type: ignore[no-redef,assignment]

        extra = {}
    model = DQN(
        "MlpPolicy",
        gymnasium.make("CartPole-v1"),
        policy_kwargs={"net_arch": [256, 256]},
        seed=seed,
        verbose=0,
        **ZOO,
        **extra,
    )
    eval_env = gymnasium.make("CartPole-v1")
    evals: list[tuple[int, float]] = []
    eval_seconds = [0.0]

    def act(o: Any) -> int:
        return int(model.predict(o, deterministic=True)[0])

    class Eval(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % EVERY == 0:
                t = time.perf_counter()
                res = evaluate_policy_in_env(eval_env, act, episodes=EPISODES, seed=EVAL_SEED)
                eval_seconds[0] += time.perf_counter() - t
                evals.append((self.num_timesteps, res.mean_return))
            return True

    t0 = time.perf_counter()
    model.learn(steps, callback=Eval())
    wall = time.perf_counter() - t0
    first = next((s for s, r in evals if r >= SOLVED), None)
    return {
        "wall_seconds": wall,
        "train_seconds": wall - eval_seconds[0],
        "final": evals[-1][1],
        "delivered": max(r for _, r in evals),
        "delivered_step": max(evals, key=lambda e: e[1])[0],
        "first_solved_step": first,
        "evals": evals,
    }


def _peer_in_process(lib: str, seed: int, steps: int) -> dict[str, Any]:
    """Each peer run in its own process too, so no run inherits another's warm state."""
    code = (
        "import json,sys; from benchmarks.dqn_cartpole import _run_peer; "
        f"print(json.dumps(_run_peer({lib!r}, {seed}, {steps})))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path.cwd()), *sys.path])}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, env=env
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{lib} failed: {proc.stderr[-2000:]}")
    out: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",") if s]


def _quality(rows: list[dict[str, Any]], key: str) -> tuple[str, str, str]:
    from markovrl.stats import aggregate

    xs = [r[key] for r in rows if r.get(key) is not None]
    if not xs:
        return "-", "-", "-"
    agg = aggregate(xs)
    return f"{sum(x >= SOLVED for x in xs)}/{len(xs)}", str(agg["iqm"]), str(agg["mean"])


def table(runs: dict[str, list[dict[str, Any]]], preset: str, steps: int) -> str:
    head = [
        "library",
        "delivered >= 475",
        "delivered IQM [95% CI]",
        "delivered mean [95% CI]",
        "final >= 475",
        "final IQM [95% CI]",
        "final mean [95% CI]",
        "wall s (median)",
        "per-seed delivered / final",
    ]
    body = []
    for lib, rows in runs.items():
        d = _quality(rows, "delivered")
        f = _quality(rows, "final")
        per = ", ".join(f"{r['delivered']:.0f}/{r['final']:.0f}" for r in rows)
        wall = statistics.median(r["wall_seconds"] for r in rows)
        name = lib
        if lib.startswith("markovrl"):
            name = f"markovrl (--preset {_preset(lib, preset)}, whole command)"
        body.append([name, d[0], d[1], d[2], f[0], f[1], f[2], f"{wall:.1f}", per])
    text = md_table(head, body)
    notes = []
    if any(k.startswith("markovrl") for k in runs):
        for lib in [k for k in runs if k.startswith("markovrl")]:
            ours = {r["seed"]: r["wall_seconds"] for r in runs[lib]}
            which = f"--preset {_preset(lib, preset)}"
            for peer, target in (("sbx", 0.5), ("sb3", 0.25)):
                if peer not in runs:
                    continue
                pairs = [
                    ours[r["seed"]] / r["wall_seconds"] for r in runs[peer] if r["seed"] in ours
                ]
                first5 = [
                    ours[r["seed"]] / r["wall_seconds"]
                    for r in runs[peer]
                    if r["seed"] in ours and r["seed"] <= 4
                ]
                med = statistics.median(first5 or pairs)
                verdict = f"target <= {target}: {'met' if med <= target else 'MISSED'}; "
                notes.append(
                    f"markovrl's whole command ({which}) / {peer} learn(): median {med:.2f} "
                    f"over seeds 0-4 ({verdict if lib == 'markovrl' else ''}"
                    f"all seeds: {statistics.median(pairs):.2f})"
                )
    text += "\n\n" + "".join(f"- {n}\n" for n in notes) + ("\n" if notes else "")
    text += (
        f"CartPole-v1, {steps} steps per seed, greedy evaluation of {EPISODES} episodes "
        f"(reset seeds {EVAL_SEED}..) every {EVERY} steps; delivered = the best evaluation's "
        "policy (markovrl's best/ checkpoint), final = the last. Targets for markovrl: "
        "delivered >= 475 on 9 of seeds 0-9, final on 7.\n"
    )
    return text


def figure(runs: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """Greedy evaluation against steps (median and range over seeds) and the performance profile."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from markovrl.stats import performance_profile

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    taus = np.linspace(0, 500, 101)
    for lib, rows in runs.items():
        steps = [s for s, _ in rows[0]["evals"]]
        curves = np.array([[r for _, r in row["evals"]][: len(steps)] for row in rows])
        (line,) = ax.plot(steps, np.median(curves, axis=0), label=lib)
        ax.fill_between(
            steps, curves.min(axis=0), curves.max(axis=0), alpha=0.15, color=line.get_color()
        )
        for key, style in (("delivered", "-"), ("final", ":")):
            xs = [r[key] for r in rows if r.get(key) is not None]
            bx.plot(
                taus,
                performance_profile(xs, taus),
                style,
                color=line.get_color(),
                label=f"{lib} {key}",
            )
    ax.set(
        xlabel="environment steps",
        ylabel="greedy evaluation return",
        title="median and range over seeds",
    )
    bx.set(
        xlabel="return threshold tau",
        ylabel="fraction of seeds above tau",
        title="performance profile",
    )
    ax.legend(loc="upper left")
    bx.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 0,3,5 (default: 0-9)")
    ap.add_argument("--libs", default="markovrl,sbx,sb3")
    ap.add_argument("--preset", default="cartpole", help="markovrl's preset (default: cartpole)")
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--quick", action="store_true", help="seeds 0,1 at 10k steps")
    ap.add_argument(
        "--profile", action="store_true", help="the command's timing breakdown (first seed)"
    )
    ap.add_argument(
        "--lib-seeds",
        action="append",
        default=[],
        metavar="LIB=SEEDS",
        help="run LIB on these of the seeds only (e.g. sb3=0-4: SB3 takes the longest)",
    )
    ap.add_argument("--name", default="dqn_cartpole", help="results file name")
    args = ap.parse_args()
    seeds = [0, 1] if args.quick else _seeds(args.seeds)
    steps = 10_000 if args.quick else args.steps
    if args.profile:
        from benchmarks.dqn_cartpole_profile import run

        print(run(seeds[0], args.preset, steps, f"{args.name}_profile"))
        return
    libs = [x for x in args.libs.split(",") if x]
    only = {k: set(_seeds(v)) for k, _, v in (x.partition("=") for x in args.lib_seeds)}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in libs}
    for seed in seeds:
        for lib in libs:
            if lib in only and seed not in only[lib]:
                continue
            if lib.startswith("markovrl"):
                r = run_markovrl(seed, steps, _preset(lib, args.preset))
            else:
                r = _peer_in_process(lib, seed, steps)
            r["seed"] = seed
            runs[lib].append(r)
            print(
                f"seed {seed} {lib:8s}: {r['wall_seconds']:.1f} s, delivered {r['delivered']}, "
                f"final {r['final']}",
                flush=True,
            )
    text = table(runs, args.preset, steps)
    png = Path(__file__).resolve().parent / "results" / f"{args.name}.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    figure(runs, png)
    text += f"\n![DQN CartPole over seeds](../benchmarks/results/{png.name})\n"
    data = {
        "benchmark": "dqn_cartpole",
        "settings": {
            "seeds": seeds,
            "steps": steps,
            "preset": args.preset,
            "every": EVERY,
            "episodes": EPISODES,
            "eval_seed": EVAL_SEED,
            "peers": {**ZOO, "net_arch": [256, 256]},
            "threads": {"markovrl": "XLA default", "sbx": "XLA default", "sb3": "torch 1"},
            "lib_seeds": {k: sorted(v) for k, v in only.items()},
        },
        "runs": runs,
        "load_average": os.getloadavg(),
        "machine": machine(
            ["jax", "flax", "optax", "gymnasium", "torch", "stable-baselines3", "sbx-rl"]
        ),
    }
    write_results(args.name, data, text)
    print(text)


if __name__ == "__main__":
    main()
