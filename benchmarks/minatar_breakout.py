"""DQN on MinAtar Breakout with the paper's settings (``--preset minatar``): return against frames.

Young & Tian (2019) train DQN on MinAtar Breakout (sticky actions 0.1, the full 6 actions)
for 5M frames and plot the moving average of the training episodes' returns over 100
episodes, the mean of 30 runs. This script trains markovrl's DQN with the ``minatar``
preset for ``--frames`` frames on each seed given, records that same moving average every
``--every`` frames with the Python loop's steps/s over the stretch (acting, env steps,
replay and one update a frame), and ends each seed with a greedy evaluation. The paper's
DQN figures beside ours are read off the learning-curve figure that the MinAtar repository
shows as the paper's results (``img/learning_curves.gif``; no table gives them as
numbers), so they carry the reading's uncertainty, about 0.5. The environment alone is
timed too: markovrl's env against the original ``minatar`` package on the same random
actions, alternating, three pairs.

    .venv/bin/python -m benchmarks.minatar_breakout --seeds 0 1 2 --frames 5000000

Seeds may also run as separate commands (``--seeds 1 --name PART``, one core each, side by
side) and then be merged: ``--merge PART... --name minatar_breakout_5m``.

Without arguments (as ``make bench`` runs it) it trains seed 0 for 100k frames, a quick
run whose results are named ``minatar_breakout_100k``; a run of the paper's 5M frames
writes ``minatar_breakout``. A figure of the curves goes beside the table (``.png``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from benchmarks._common import (
    RESULTS,
    machine,
    md_table,
    ratio_median,
    set_threads,
    summary,
    write_results,
)

#: The paper's DQN on Breakout (moving average of training returns over 100 episodes, 30
#: runs), read off the MinAtar repository's learning-curve figure, at these frames.
PAPER_DQN = {500_000: 8.0, 1_000_000: 9.5, 5_000_000: 10.0}
PAPER_SOURCE = (
    "Young & Tian 2019 (arXiv:1903.03176), DQN learning curve for Breakout as shown in "
    "github.com/kenjyoung/MinAtar img/learning_curves.gif; values read off the plot (+-0.5)"
)
ENV_ID = "markovrl/MinAtar-Breakout-v0"


def env_steps_per_second(kind: str, steps: int, seed: int) -> float:
    """Random-action steps/s of one env, resets included (sticky actions 0.1, as the paper)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    actions = rng.integers(6, size=steps).tolist()
    if kind == "markovrl":
        from markovrl.envs.minatar import MinAtarBreakoutEnv

        env = MinAtarBreakoutEnv(sticky_action_prob=0.1)
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, _, _ = env.step(a)
            if term:
                env.reset()
        return steps / (time.perf_counter() - t0)
    import minatar

    orig = minatar.Environment("breakout", sticky_action_prob=0.1)
    orig.seed(seed)
    orig.reset()
    t0 = time.perf_counter()
    for a in actions:
        _, term = orig.act(a)
        orig.state()
        if term:
            orig.reset()
    return steps / (time.perf_counter() - t0)


def train_seed(
    seed: int, frames: int, every: int, eval_episodes: int, optimizer: str | None = None
) -> dict[str, Any]:
    import warnings

    from markovrl.config import config_from_mapping, load_preset
    from markovrl.deep.dqn import DQN, DQNConfig
    from markovrl.envs.make import make_env

    preset = {k: v for k, v in load_preset("dqn", "minatar").items() if not k.startswith("__")}
    if optimizer is not None:
        preset["optimizer"] = optimizer
    cfg = config_from_mapping(DQNConfig, {**preset, "seed": seed})
    t_cmd = time.perf_counter()
    agent = DQN(make_env(ENV_ID), cfg)
    curve: list[dict[str, Any]] = []
    done = 0
    while done < frames:
        target = min(done + every, frames)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # short_runs: a quick run's notice
            out = agent.learn(target - agent.steps_done)  # to `target` frames in all
        seconds = time.perf_counter() - t0
        curve.append(
            {
                "frames": target,
                "mean_return_100": out["mean_return_last_100"],
                "episodes": out["episodes"],
                "loss": out["last_loss"],
                "steps_per_second": (target - done) / seconds,
            }
        )
        done = target
        print(f"seed {seed} frames {target}: {curve[-1]}", flush=True)
    t0 = time.perf_counter()
    res = agent.evaluate(episodes=eval_episodes, seed=100_000)
    return _seed_result(seed, curve, res, time.perf_counter() - t0, t_cmd)


def _seed_result(
    seed: int, curve: list[dict[str, Any]], res: Any, eval_seconds: float, t_cmd: float
) -> dict[str, Any]:
    """One seed's entry of the results: its curve, final greedy evaluation and seconds."""
    import numpy as np

    return {
        "seed": seed,
        "curve": curve,
        "final_mean_return_100": curve[-1]["mean_return_100"],
        "greedy_eval": {**res.as_dict(), "seconds": eval_seconds},
        "losses_finite": all(c["loss"] is None or np.isfinite(c["loss"]) for c in curve),
        "command_seconds": time.perf_counter() - t_cmd,
    }


def train_seed_compiled(
    seed: int,
    frames: int,
    every: int,
    eval_episodes: int,
    optimizer: str | None = None,
    log: Path | None = None,
) -> dict[str, Any]:
    """One seed with the compiled loop (:mod:`markovrl.deep.fast.minatar_scan`), same curve.

    The loop runs ``every`` frames per compiled call; after each call the curve gets the
    moving average over the last 100 finished training episodes, as the Python path's.
    The greedy evaluation runs the final network in ``markovrl/MinAtar-Breakout-v0``
    (the numpy env, sticky actions 0.1) like ``agent.evaluate``.
    """
    from markovrl.config import config_from_mapping, load_preset
    from markovrl.deep.dqn import DQNConfig
    from markovrl.deep.fast.minatar_scan import greedy_evaluation, train_with_evals

    preset = {k: v for k, v in load_preset("dqn", "minatar").items() if not k.startswith("__")}
    if optimizer is not None:
        preset["optimizer"] = optimizer
    cfg = config_from_mapping(DQNConfig, {**preset, "seed": seed})

    def on_point(point: dict[str, Any]) -> None:
        line = f"seed {seed} frames {point['frames']}: {point}"
        print(line, flush=True)
        if log is not None:
            with log.open("a") as f:
                f.write(line + "\n")

    t_cmd = time.perf_counter()
    out = train_with_evals(cfg, frames, every, on_point=on_point)
    curve = out["curve"]
    t0 = time.perf_counter()
    res = greedy_evaluation(out["algo"], out["carry"].params, eval_episodes, 100_000)
    return _seed_result(seed, curve, res, time.perf_counter() - t0, t_cmd)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--frames", type=int, default=100_000, help="frames per seed (the paper's: 5M)")
    ap.add_argument("--every", type=int, default=10_000, help="frames between curve points")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--env-steps", type=int, default=20_000, help="steps per env timing")
    ap.add_argument("--optimizer", default=None, help="replace the preset's optimizer")
    ap.add_argument("--name", default=None, help="results/<name>.json, .md and .png")
    ap.add_argument(
        "--loop",
        choices=["python", "compiled"],
        default="python",
        help="markovrl train dqn's loop, or the compiled lax.scan loop (same algorithm)",
    )
    ap.add_argument(
        "--render",
        metavar="NAME",
        default=None,
        help="only rewrite results/NAME.md and .png from results/NAME.json",
    )
    ap.add_argument(
        "--merge",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only merge results/NAME.json files (seeds run apart) into results/<--name>.json",
    )
    ap.add_argument("--note", default=None, help="with --merge: how the seeds were run")
    args = ap.parse_args()
    if args.merge is not None:
        if args.name is None:
            ap.error("--merge needs --name, the results to merge into")
        data = merge(args.name, args.merge, args.note)
        write_results(args.name, data, render(data))
        plot_curves(args.name, data["runs"])
        print(render(data))
        return
    if args.render is not None:
        data = json.loads((RESULTS / f"{args.render}.json").read_text())
        data["settings"]["name"] = args.render
        write_results(args.render, data, render(data))
        plot_curves(args.render, data["runs"])
        return
    if args.name is None:
        full = args.frames >= 5_000_000
        args.name = "minatar_breakout" if full else f"minatar_breakout_{args.frames // 1000}k"
        if args.optimizer is not None:
            args.name += f"_{args.optimizer}"
    set_threads(args.threads)
    import os

    os.environ.setdefault("JAX_PLATFORMS", "cpu")

    load_start = os.getloadavg()[0]
    ours, peer = [], []
    for i in range(3):  # alternate: markovrl, minatar, markovrl, ...
        ours.append(env_steps_per_second("markovrl", args.env_steps, i))
        peer.append(env_steps_per_second("minatar", args.env_steps, i))
    runs: list[dict[str, Any]] = []
    log = RESULTS / f"{args.name}.log" if args.loop == "compiled" else None
    if log is not None:
        log.write_text("")
    for s in args.seeds:
        if args.loop == "compiled":
            runs.append(
                train_seed_compiled(
                    s, args.frames, args.every, args.eval_episodes, args.optimizer, log
                )
            )
        else:
            runs.append(train_seed(s, args.frames, args.every, args.eval_episodes, args.optimizer))
        # the results so far, so that a run stopped between seeds keeps its finished seeds
        partial = _collect(args, runs, ours, peer, load_start)
        write_results(args.name, partial, render(partial))

    data = _collect(args, runs, ours, peer, load_start)
    table = render(data)
    write_results(args.name, data, table)
    plot_curves(args.name, runs)
    print(table)


def _collect(
    args: Any, runs: list[dict[str, Any]], ours: list[float], peer: list[float], load_start: float
) -> dict[str, Any]:
    import os

    loop_sps = [c["steps_per_second"] for r in runs for c in r["curve"][1:]] or [
        c["steps_per_second"] for r in runs for c in r["curve"]
    ]
    return {
        "settings": {
            "env": f"{ENV_ID} (sticky actions 0.1, 6 actions)",
            "preset": "minatar",
            "optimizer": args.optimizer or "the preset's",
            "frames_per_seed": args.frames,
            "curve_every": args.every,
            "seeds": args.seeds,
            "threads": args.threads,
            "loop": args.loop,
            "name": args.name,
            "eval": f"greedy, {args.eval_episodes} episodes, seeds 100000+",
        },
        "paper": {"source": PAPER_SOURCE, "dqn_mean_return_100": PAPER_DQN},
        "env_steps_per_second": {
            "markovrl": summary(ours),
            "minatar": summary(peer),
            "ratio_median": ratio_median(ours, peer),
        },
        "training_loop_steps_per_second": summary(loop_sps),
        "runs": runs,
        "machine": machine(["jax", "jaxlib", "flax", "optax", "gymnasium", "minatar"]),
        "load_average": f"{load_start:.2f} at the start, {os.getloadavg()[0]:.2f} at the end",
    }


def merge(into: str, parts: list[str], note: str | None = None) -> dict[str, Any]:
    """One results file of the seeds in ``results/<into>.json`` (if any) and each part's.

    Seeds run as separate commands (each ``--seeds S --name PART``) come together here:
    the runs sorted by seed, the loop's steps/s over every seed's stretches, the env
    timings as the median of the parts' medians, each part's load average kept. A seed
    found twice must be the same run, and a merged file keeps its parts' records, so
    merging again changes nothing.
    """
    sources = ([into] if (RESULTS / f"{into}.json").exists() else []) + parts
    datas = [json.loads((RESULTS / f"{n}.json").read_text()) for n in sources]
    by_seed: dict[int, dict[str, Any]] = {}
    records: dict[str, dict[str, Any]] = {}
    for name, d in zip(sources, datas, strict=True):
        for run in d["runs"]:
            seen = by_seed.setdefault(run["seed"], run)
            if seen != run:
                raise SystemExit(f"seed {run['seed']} is in two different runs ({name})")
        for rec in d.get("parts") or [
            {
                "name": name,
                "seeds": d["settings"]["seeds"],
                "env_steps_per_second": d["env_steps_per_second"],
                "load_average": d["load_average"],
            }
        ]:
            records.setdefault(rec["name"], rec)
    frames = {d["settings"]["frames_per_seed"] for d in datas}
    loops = {d["settings"].get("loop", "python") for d in datas}
    if len(frames) != 1 or len(loops) != 1:
        raise SystemExit(f"parts differ in frames {sorted(frames)} or loop {sorted(loops)}")
    runs = [by_seed[k] for k in sorted(by_seed)]
    env = [r["env_steps_per_second"] for r in records.values()]
    first = datas[0]
    return {
        **{k: v for k, v in first.items() if k != "note"},
        "settings": {**first["settings"], "seeds": sorted(by_seed), "name": into},
        "env_steps_per_second": {
            k: summary([e[k]["median"] for e in env]) for k in ("markovrl", "minatar")
        }
        | {"ratio_median": statistics.median(e["ratio_median"] for e in env)},
        "training_loop_steps_per_second": summary(
            [c["steps_per_second"] for r in runs for c in r["curve"][1:]]
        ),
        "runs": runs,
        "load_average": "; ".join(f"{r['name']}: {r['load_average']}" for r in records.values()),
        "parts": list(records.values()),
        **({"note": note or first.get("note")} if note or first.get("note") else {}),
    }


def render(data: dict[str, Any]) -> str:
    """The markdown table of one run's results (also from a saved JSON)."""
    runs, st = data["runs"], data["settings"]
    paper_rows = []
    for f, v in data["paper"]["dqn_mean_return_100"].items():
        mine = [
            next((c["mean_return_100"] for c in r["curve"] if c["frames"] >= int(f)), None)
            for r in runs
        ]
        reached = [m for m in mine if m is not None]
        paper_rows.append(
            [
                f"{int(f):,}",
                f"{v:.1f}",
                ", ".join(f"{m:.2f}" for m in reached) if reached else "not run this far",
            ]
        )
    seeds_rows = [
        [
            r["seed"],
            f"{r['curve'][-1]['frames']:,}",
            f"{r['final_mean_return_100']:.2f}" if r["final_mean_return_100"] is not None else "-",
            f"{r['greedy_eval']['mean_return']:.2f}",
            f"{r['command_seconds']:.0f}",
        ]
        for r in runs
    ]
    curves = [
        f"seed {r['seed']}: "
        + ", ".join(
            f"{c['frames'] // 1000}k {c['mean_return_100']:.2f}"
            for c in r["curve"]
            if c["mean_return_100"] is not None
        )
        for r in runs
    ]
    env, sl = data["env_steps_per_second"], data["training_loop_steps_per_second"]
    scope = f"{st['frames_per_seed']:,} frames per seed, seeds {', '.join(map(str, st['seeds']))}"
    if st["frames_per_seed"] < 5_000_000 or len(st["seeds"]) < 3:
        scope += " (a short run: the target, 3 seeds of the paper's 5M frames, was not run)"
    else:
        hours = sorted(r["command_seconds"] / 3600 for r in runs)
        met = "met" if hours[-1] <= 0.75 else "MISSED"
        scope += f"; {hours[0]:.1f} to {hours[-1]:.1f} hours a seed (target at most 45 min: {met})"
    if st.get("optimizer", "the preset's") != "the preset's":
        scope += f"; optimizer {st['optimizer']} in place of the preset's"
    if data.get("note"):
        scope += f" ({data['note']})"
    return "\n\n".join(
        [
            "### DQN on MinAtar Breakout (`--preset minatar`): moving average of training returns",
            scope + ".",
            md_table(
                ["frames", "paper's DQN (read off its figure)", "markovrl, per seed"], paper_rows
            ),
            md_table(
                ["seed", "frames", "training return (last 100 episodes)", "greedy eval", "seconds"],
                seeds_rows,
            ),
            "Return against frames (moving average over 100 training episodes): "
            + "; ".join(curves)
            + ".",
            f"Training loop ({st.get('loop', 'python')}: acting, env, replay, one update a frame): "
            f"{sl['median']:.0f} "
            f"steps/s median ({sl['min']:.0f}-{sl['max']:.0f}) over {st['curve_every']:,}-frame "
            f"stretches, {st['threads']} thread(s), load average {data['load_average']}; at this speed 5M frames take "
            f"{5_000_000 / sl['median'] / 3600:.1f} h. Env alone, random actions: markovrl "
            f"{env['markovrl']['median']:,.0f} steps/s, minatar {env['minatar']['median']:,.0f} "
            f"({env['ratio_median']:.2f}x, 3 pairs). Greedy eval: {st['eval']}. "
            f"The paper's figures: {data['paper']['source']}.",
        ]
        + (
            [f"![return against frames](../benchmarks/results/{st['name']}.png)"]
            if st.get("name")
            else []
        )
    )


def plot_curves(name: str, runs: list[dict[str, Any]]) -> None:
    """Return against frames per seed, the paper's DQN readings as points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for r in runs:
        pts = [(c["frames"], c["mean_return_100"]) for c in r["curve"] if c["mean_return_100"]]
        ax.plot(*zip(*pts, strict=True), label=f"markovrl DQN, seed {r['seed']}")
    ax.scatter(list(PAPER_DQN), list(PAPER_DQN.values()), color="k", marker="x", zorder=3)
    ax.scatter([], [], color="k", marker="x", label="paper's DQN (read off its figure)")
    ax.set_xlabel("frames")
    ax.set_ylabel("return, moving average over 100 episodes")
    ax.set_title("MinAtar Breakout, --preset minatar")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / f"{name}.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
