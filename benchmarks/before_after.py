"""Rerun the benchmarks of two markovrl trees in one sitting: before and after a change.

Each benchmark script is run from its own tree against that tree's own code (``cwd`` the
tree, ``PYTHONPATH=<tree>/src:<tree>``), one core and one thread (``taskset`` to one CPU,
``OMP/OPENBLAS/MKL/NUMBA_NUM_THREADS=1``, XLA's Eigen pool off, ``JAX_PLATFORMS=cpu``),
alternating before, after, before, after ... for ``--pairs`` pairs (fewer for the slow
ones), each in a short mode that both trees' scripts accept. The headline figures are read
from the JSON each run wrote into its tree's ``benchmarks/results/``, which is then restored
(``git checkout`` + ``git clean``), so both trees stay as they were. Two comparisons mean
something on a shared machine: the ratio of markovrl to the peer measured in the same run
(load cancels), and the median over pairs of after / before for markovrl's own figure. A
figure "moved" when its after / before lies outside the before runs' own spread (min / median
to max / median), or outside 0.8-1.25 with one pair.

    python -m benchmarks.before_after --before TREE --after TREE [--pairs 3] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks._common import machine, md_table, write_results

PYTHON = "/work/main/.venv/bin/python"
ONE_PAIR_BAND = (0.8, 1.25)


@dataclass(frozen=True)
class Figure:
    """One headline figure of one run: markovrl's value and its ratio to each peer."""

    label: str
    unit: str
    value: float | None
    peers: dict[str, float | None] = field(default_factory=dict)


Extract = Callable[[dict[str, Any]], list[Figure]]


@dataclass(frozen=True)
class Bench:
    """A benchmark script, the arguments each tree's copy takes, and its headline figures."""

    name: str
    before_args: list[str] | None
    after_args: list[str] | None
    extract: Extract
    max_pairs: int = 3
    note: str = ""


def _med(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def _inv(x: float | None) -> float | None:
    return 1.0 / x if x else None


def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _tabular(files: dict[str, Any]) -> list[Figure]:
    d = files["tabular"]
    out = []
    for env, e in d["envs"].items():
        out.append(
            Figure(
                f"{env}: compiled Q-learning",
                "updates/s",
                e["compiled_updates_per_s"]["median"],
                {"hand-written numba loop": e["compiled_over_floor"]},
            )
        )
        q = e["generic"]["q-learning"]
        out.append(
            Figure(
                f"{env}: generic Q-learning loop",
                "updates/s",
                q["generic_updates_per_s"]["median"],
                {"env.step alone": _inv(q["generic_cost_over_env_step"])},
            )
        )
    return out


def _chain(files: dict[str, Any]) -> list[Figure]:
    d = files["chain_scale"]
    ref = d["dense_reference"]
    out = [
        Figure(
            f"stationary, {ref['n']:,} states",
            "s",
            ref["markovrl_sparse"]["median"],
            {"numpy dense eig": _inv(ref["ratio_eig_over_markovrl"])},
        )
    ]
    big = d["results"][-1]
    for key in ("stationary", "absorption", "walks"):
        out.append(Figure(f"{key}, {big['n']:,} states", "s", big[key]["median"]))
    return out


def _grid_model(files: dict[str, Any]) -> list[Figure]:
    d = files["grid_model_quick"]
    return [Figure(f"build {case}", "s", c["seconds"]["median"]) for case, c in d["cases"].items()]


def _planning(files: dict[str, Any]) -> list[Figure]:
    d = files["planning_quick"]
    out = []
    for r in d["rows"]:
        case = f"{r['case']} gamma {r['gamma']}"
        out.append(
            Figure(
                f"{case}: VI",
                "s",
                _get(r, "markovrl", "seconds", "median"),
                {
                    "QuantEcon VI": _inv(r.get("speedup_vs_quantecon")),
                    "pymdptoolbox VI": _inv(r.get("speedup_vs_mdptoolbox")),
                },
            )
        )
        out.append(Figure(f"{case}: PI", "s", _get(r, "markovrl-pi", "seconds", "median")))
    return out


def _dqn_throughput(files: dict[str, Any]) -> list[Figure]:
    d = files["dqn_throughput"]
    return [
        Figure(
            "CartPole steady state",
            "steps/s",
            _med(d["steady_steps_per_s"]["markovrl"]),
            {"SB3": d["ratio_vs_sb3"], "SBX": d["ratio_vs_sbx"]},
        )
    ]


def _atari_replay(files: dict[str, Any]) -> list[Figure]:
    b = files["atari_replay_memory"]["buffers"]
    ours = b["markovrl"]["allocated_bytes_per_transition"]
    return [
        Figure(
            "frame buffer, allocated",
            "bytes/transition",
            ours,
            {
                "SB3 ReplayBuffer": ours / b["sb3"]["allocated_bytes_per_transition"],
                "SB3 optimized": ours / b["sb3-optimized"]["allocated_bytes_per_transition"],
            },
        ),
        Figure(
            "frame buffer, resident",
            "bytes/transition",
            b["markovrl"]["resident"]["median"],
            {
                "SB3 ReplayBuffer": b["markovrl"]["resident"]["median"]
                / b["sb3"]["resident"]["median"]
            },
        ),
    ]


def _atari_dqn(files: dict[str, Any]) -> list[Figure]:
    t = files["atari_dqn_cpu"]["by_threads"]["1"]
    return [
        Figure(
            "Breakout DQN, 1 thread", "steps/s", t["markovrl"]["median"], {"SB3": t["ratio_median"]}
        ),
        Figure("Breakout DQN, whole child command", "s", t["markovrl_command_seconds"]["median"]),
    ]


def _grid_coords(files: dict[str, Any]) -> list[Figure]:
    d = files["dqn_grid_coords_quick"]
    return [
        Figure("DQN 20x20 coords, training", "s", d["train_seconds"]),
        Figure("DQN 20x20 coords, greedy reach rate", "fraction", d["reach_rate"]),
    ]


def _minatar(files: dict[str, Any]) -> list[Figure]:
    d = files["minatar_scan_quick"]
    return [
        Figure(
            "compiled collection, steady",
            "steps/s",
            _med(d["compiled_steady_steps_per_s"]),
            {"markovrl's Python loop": d["ratio_steady_median"]},
        )
    ]


def _actor_critic(files: dict[str, Any]) -> list[Figure]:
    d = files["actor_critic_cartpole_quick"]
    fig, tgt = d["figures"], d["targets"]
    cold, warm = "ppo/markovrl (cold cache)", "ppo/markovrl (warm cache)"

    def ratio(key: str) -> float | None:
        return _get(tgt, key, "ratio_of_medians")

    def rate(ours: str, peer: str) -> float | None:
        a = _get(fig, ours, "median_steady_steps_per_s")
        b = _get(fig, peer, "median_steady_steps_per_s")
        return a / b if a and b else None

    return [
        Figure(
            "PPO, cold cache: time to 475",
            "s",
            _get(fig, cold, "median_seconds_to_475"),
            {"SB3": ratio(f"{cold} over sb3"), "SBX": ratio(f"{cold} over sbx")},
        ),
        Figure(
            "PPO, warm cache: time to 475",
            "s",
            _get(fig, warm, "median_seconds_to_475"),
            {
                "SB3": ratio(f"{warm} over sb3"),
                "SBX (warm JAX cache)": ratio(f"{warm} over sbx (warm JAX cache)"),
            },
        ),
        Figure(
            "PPO, cold cache: steady rate",
            "steps/s",
            _get(fig, cold, "median_steady_steps_per_s"),
            {"SB3": rate(cold, "ppo/sb3"), "SBX": rate(cold, "ppo/sbx")},
        ),
    ]


def _dqn_cartpole(files: dict[str, Any]) -> list[Figure]:
    """Each tree's own clock: the before script times ``DQN.learn`` in process, evaluations
    taken out (``train_seconds``, both sides); the after script times the whole ``markovrl
    train`` command against the peer's ``learn`` (``wall_seconds``, both sides)."""
    d = files["dqn_cartpole"]
    runs = d["runs"]
    clock = "train_seconds" if "phase_costs" in d else "wall_seconds"
    final = "final_eval" if "phase_costs" in d else "final"

    def ratio(key: str) -> float | None:
        pairs = zip(runs["markovrl"], runs["sbx"], strict=True)
        return _med([a[key] / b[key] for a, b in pairs if a[key] is not None and b[key]])

    return [
        Figure(
            "CartPole RL Zoo DQN, training (each script's clock)",
            "s",
            _med([r[clock] for r in runs["markovrl"]]),
            {"SBX": ratio(clock)},
        ),
        Figure(
            "CartPole RL Zoo DQN, final greedy eval",
            "mean return",
            _med([r[final] for r in runs["markovrl"]]),
            {"SBX": ratio(final)},
        ),
    ]


BENCHES = [
    Bench("tabular", ["--quick"], ["--quick"], _tabular),
    Bench("chain_scale", ["--quick"], ["--quick"], _chain),
    Bench("grid_model", ["--quick"], ["--quick"], _grid_model),
    Bench(
        "planning",
        ["--quick"],
        [
            "--quick",
            "--solvers",
            "markovrl",
            "quantecon",
            "mdptoolbox",
            "markovrl-pi",
            "markovrl-jacobi",
        ],
        _planning,
        note="after: --solvers leaves out QuantEcon PI (new there; its 60 s time-outs would "
        "triple the run), so both trees solve the same; both scripts set 2 threads themselves, "
        "taskset keeps them on one core (a run takes 4-5 min there)",
    ),
    Bench("dqn_throughput", ["--quick"], ["--quick"], _dqn_throughput),
    Bench("atari_replay_memory", ["--quick"], ["--quick"], _atari_replay),
    Bench("dqn_grid_coords", ["--quick"], ["--quick"], _grid_coords, max_pairs=2),
    Bench("atari_dqn_cpu", ["--quick"], ["--quick"], _atari_dqn),
    Bench("actor_critic_cartpole", ["--quick"], ["--quick"], _actor_critic),
    Bench(
        "dqn_cartpole",
        ["--quick", "--libs", "markovrl,sbx"],
        ["--seeds", "0,1", "--steps", "20000", "--libs", "markovrl,sbx"],
        _dqn_cartpole,
        max_pairs=2,
        note="seeds 0 and 1, 20k steps, markovrl and SBX, 2 pairs; each tree's own clock: before, "
        "DQN.learn in process with the evaluations taken out (both sides); after, the whole "
        "`markovrl train` command (start-up, compilation and evaluations in) against SBX's learn "
        "with its evaluations (both sides), so after's clock is the stricter",
    ),
    Bench(
        "minatar_scan",
        None,
        ["--quick"],
        _minatar,
        max_pairs=1,
        note="not in the before tree: after only",
    ),
]

NOT_RERUN = {
    "gpu_breakout": "needs a GPU",
    "dqn_cartpole_profile": "a profile (timing breakdown), not a side-by-side measurement; after tree only",
    "seeds_cartpole": "10 seeds of whole training runs: too long for the sitting; after tree only",
    "minatar_breakout": "100k-5M frames per seed: too long for the sitting; after tree only",
    "sweep_scaling": "measures 1 against 2 worker processes: needs the second core, which another job holds",
    "report": "collects the tables into docs/benchmarks.md: not a measurement",
}


def thread_env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        {
            "PYTHONPATH": f"{tree}/src:{tree}",
            "JAX_PLATFORMS": "cpu",
            "OMP_NUM_THREADS": "1",
            "OPENBLAS_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
            "NUMBA_NUM_THREADS": "1",
            "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false",
        }
    )
    return env


def _results_state(tree: Path) -> list[str]:
    out = subprocess.run(
        [
            "git",
            "-C",
            str(tree),
            "status",
            "--porcelain",
            "--untracked-files=all",
            "benchmarks/results",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return [line[3:] for line in out.splitlines() if line.strip()]


def restore(tree: Path) -> None:
    """Put ``<tree>/benchmarks/results`` back as committed."""
    subprocess.run(["git", "-C", str(tree), "checkout", "--", "benchmarks/results"], check=True)
    subprocess.run(["git", "-C", str(tree), "clean", "-fdq", "benchmarks/results"], check=True)


def run_once(
    bench: Bench, tree: Path, args: list[str], cpu: int, timeout: float, raw: Path
) -> dict[str, Any]:
    """One run of ``tree``'s own script; its JSON read back (and kept under ``raw``), its
    results folder restored."""
    cmd = ["taskset", "-c", str(cpu), PYTHON, "-m", f"benchmarks.{bench.name}", *args]
    load = os.getloadavg()
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd,
            cwd=tree,
            env=thread_env(tree),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
        rc, tail = proc.returncode, (proc.stdout + proc.stderr)[-1500:]
    except subprocess.TimeoutExpired:
        rc, tail = -1, f"timed out after {timeout:.0f} s"
    wall = time.perf_counter() - t0
    files: dict[str, Any] = {}
    try:
        for rel in _results_state(tree):
            p = tree / rel
            if p.suffix == ".json" and p.is_file():
                files[p.stem] = json.loads(p.read_text())
    finally:
        restore(tree)
    raw.mkdir(parents=True, exist_ok=True)
    (raw / "files.json").write_text(json.dumps(files, default=str))
    run: dict[str, Any] = {
        "command": " ".join(cmd[3:]),
        "rc": rc,
        "wall_seconds": wall,
        "load_average_before": load,
        "files": sorted(files),
    }
    if rc != 0:
        run["error"] = tail
    return figures(bench, run, files)


def figures(bench: Bench, run: dict[str, Any], files: dict[str, Any]) -> dict[str, Any]:
    """``run`` with the headline figures of the JSON files it wrote (or why there are none)."""
    run.pop("figures", None)
    if run["rc"] == 0:
        try:
            run["figures"] = [f.__dict__ for f in bench.extract(files)]
            run.pop("error", None)
        except (KeyError, TypeError, IndexError, ZeroDivisionError) as exc:
            run["error"] = f"figures not found in the JSON: {exc!r}"
    return run


def _spread(xs: list[float]) -> tuple[float, float]:
    m = statistics.median(xs)
    if len(xs) < 2 or not m:
        return ONE_PAIR_BAND
    return min(xs) / m, max(xs) / m


def _verdict(before: list[Any], after: list[Any]) -> tuple[float | None, str]:
    """after / before (median over the pairs, run i of each side a pair) and whether it lies
    within the before runs' spread."""
    pairs = [a / b for a, b in zip(after, before, strict=False) if a is not None and b]
    if not pairs:
        return None, "-"
    r = statistics.median(pairs)
    lo, hi = _spread([x for x in before if x is not None])
    eps = 1e-9
    return r, "within noise" if lo - eps <= r <= hi + eps else "moved"


def compare(runs: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per headline figure (and peer): medians, after / before, verdicts."""
    # run i of each side: its figures, none where the run failed (pairs stay aligned)
    ok: dict[str, list[list[dict[str, Any]]]] = {
        k: [r.get("figures") or [] for r in v] for k, v in runs.items()
    }
    labels: list[tuple[str, str, str | None]] = []
    for figs in ok["before"] + ok["after"]:
        for f in figs:
            keys = [(f["label"], f["unit"], p) for p in f["peers"]] or [
                (f["label"], f["unit"], None)
            ]
            labels += [k for k in keys if k not in labels]

    def values(side: str, label: str, peer: str | None) -> tuple[list[Any], list[Any]]:
        """Run by run (``None`` where a run lacks it): markovrl's figure, the peer ratio."""
        own: list[Any] = []
        rat: list[Any] = []
        for figs in ok[side]:
            f: dict[str, Any] = next((f for f in figs if f["label"] == label), {})
            own.append(f.get("value"))
            rat.append(f.get("peers", {}).get(peer) if peer is not None else None)
        return own, rat

    def present(xs: list[Any]) -> list[float]:
        return [float(x) for x in xs if x is not None]

    rows = []
    for label, unit, peer in labels:
        bo_runs, br_runs = values("before", label, peer)
        ao_runs, ar_runs = values("after", label, peer)
        bo, br, ao, ar = map(present, (bo_runs, br_runs, ao_runs, ar_runs))
        own_r, own_v = _verdict(bo_runs, ao_runs) if bo and ao else (None, "-")
        row: dict[str, Any] = {
            "figure": label,
            "unit": unit,
            "before_median": _med(bo),
            "after_median": _med(ao),
            "before_runs": bo,
            "after_runs": ao,
            "after_over_before": own_r,
            "before_spread": _spread(bo) if bo else None,
            "verdict_own": own_v,
            "peer": peer,
            "n_pairs": sum(
                1 for a, b in zip(ao_runs, bo_runs, strict=False) if a is not None and b is not None
            ),
        }
        if peer is not None:
            pv = "-"
            mb, ma = _med(br), _med(ar)
            if mb and ma is not None:
                pr = ma / mb
                lo, hi = _spread(br)
                pv = "within noise" if lo - 1e-9 <= pr <= hi + 1e-9 else "moved"
            row.update(
                {
                    "peer_ratio_before": mb,
                    "peer_ratio_after": ma,
                    "peer_ratio_before_runs": br,
                    "peer_ratio_after_runs": ar,
                    "verdict_peer_ratio": pv,
                }
            )
        moved = [
            w
            for w, v in (("own", own_v), ("peer ratio", row.get("verdict_peer_ratio")))
            if v == "moved"
        ]
        row["verdict"] = (
            ("moved (" + ", ".join(moved) + ")")
            if moved
            else ("within noise" if own_v != "-" else "-")
        )
        rows.append(row)
    return rows


def _commit(tree: Path) -> str:
    return subprocess.run(
        ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def render(data: dict[str, Any]) -> str:
    rows = []
    for b in data["benchmarks"]:
        if not b["rows"]:
            rows.append(
                [
                    b["name"],
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    0,
                    b.get("status", "no figures"),
                ]
            )
        for r in b["rows"]:
            rows.append(
                [
                    b["name"],
                    f"{r['figure']} ({r['unit']})",
                    _fmt(r["before_median"]),
                    _fmt(r["after_median"]),
                    _fmt(r["after_over_before"]),
                    _band(r.get("before_spread")),
                    r["peer"] or "-",
                    _fmt(r.get("peer_ratio_before")),
                    _fmt(r.get("peer_ratio_after")),
                    r["n_pairs"],
                    r["verdict"],
                ]
            )
    for name, why in data["not_rerun"].items():
        rows.append([name, "-", "-", "-", "-", "-", "-", "-", "-", 0, f"not rerun: {why}"])
    table = md_table(
        [
            "benchmark",
            "figure (unit)",
            "before median",
            "after median",
            "after / before",
            "before spread",
            "peer",
            "markovrl / peer before",
            "markovrl / peer after",
            "pairs",
            "verdict",
        ],
        rows,
    )
    m = data["machine"]
    big = []
    for b in data["benchmarks"]:
        for r in b["rows"]:
            pb, pa = r.get("peer_ratio_before"), r.get("peer_ratio_after")
            own = r["after_over_before"]
            peer = pa / pb if pa is not None and pb else None
            if any(x is not None and not 0.8 <= x <= 1.25 for x in (own, peer)):
                big.append(
                    f"{b['name']} {r['figure']}: after / before {_fmt(own)}"
                    + (f", markovrl / {r['peer']} {_fmt(pb)} -> {_fmt(pa)}" if peer else "")
                )
    large = (
        "\nMoved by more than 0.8-1.25 (markovrl's figure or its peer ratio):\n"
        + "".join(f"\n- {x}" for x in dict.fromkeys(big))
        + "\n"
        if big
        else "\nNo figure and no peer ratio moved outside 0.8-1.25.\n"
    )
    notes = "".join(f"\n- {b['name']}: {b['note']}" for b in data["benchmarks"] if b["note"])
    notes += "".join(f"\n- {x}" for x in data.get("notes", []))
    return (
        "### Before and after: every benchmark rerun in one sitting\n\n"
        f"Before {data['commits']['before']}, after {data['commits']['after']}; {m['cpu']}, "
        f"{m['cores']} cores, each run on one core (taskset, 1 thread); load average "
        f"(1/5/15 min) {_loads(data['load_average_start'])} at the start, "
        f"{_loads(data['load_average_end'])} at the end; {data['total_minutes']:.0f} min. "
        "Runs alternate before, after, ...; each tree runs its own script on its own code. "
        "Medians over the runs; after / before is the median of the pairs' ratios; the peer "
        "ratio is markovrl's figure over the peer's, measured in the same run (for times, "
        "below 1 is faster; for rates, above 1). Verdict: moved when after / before (or the "
        "peer ratio's after / before) lies outside the before runs' min/median-max/median "
        "spread, or outside 0.8-1.25 with one pair.\n\n"
        + table
        + "\n"
        + large
        + "\nNotes:\n"
        + notes
        + "\n"
    )


def _band(x: Any) -> str:
    return f"{x[0]:.3g}-{x[1]:.3g}" if x else "-"


def _loads(x: list[float]) -> str:
    return "/".join(f"{v:.2f}" for v in x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, type=Path, help="the tree before the change")
    ap.add_argument("--after", required=True, type=Path, help="the tree after the change")
    ap.add_argument("--pairs", type=int, default=3, help="pairs of runs (capped for slow ones)")
    ap.add_argument("--only", nargs="+", default=None, help="these benchmarks only")
    ap.add_argument("--cpu", type=int, default=0, help="the one CPU every run is pinned to")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run")
    ap.add_argument("--name", default="before_after", help="results file name")
    ap.add_argument("--note", action="append", default=[], help="a line for the table's notes")
    ap.add_argument(
        "--full",
        nargs="+",
        default=[],
        help="these benchmarks in their full mode (--quick dropped on both sides)",
    )
    ap.add_argument(
        "--raw",
        type=Path,
        default=Path("/tmp/markovrl-before-after"),
        help="where each run's JSON files are kept",
    )
    ap.add_argument(
        "--from-raw",
        action="store_true",
        help="rebuild the table from the files kept under --raw (no benchmark runs)",
    )
    args = ap.parse_args()
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    for side, tree in trees.items():
        if not args.from_raw and _results_state(tree):
            sys.exit(f"error: {tree}/benchmarks/results is not clean ({side} tree)")
    benches = [b for b in BENCHES if args.only is None or b.name in args.only]
    t_start = time.perf_counter()
    data: dict[str, Any] = {
        "benchmark": "before_after",
        "commits": {k: _commit(v) for k, v in trees.items()},
        "trees": {k: str(v) for k, v in trees.items()},
        "load_average_start": os.getloadavg(),
        "machine": machine(),
        "cpu_pinned": args.cpu,
        "notes": args.note,
        "benchmarks": [],
        "not_rerun": {k: v for k, v in NOT_RERUN.items() if args.only is None or k in args.only},
    }
    for bench in benches:
        pairs = min(args.pairs, bench.max_pairs)
        runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
        for _ in range(pairs):
            for side in ("before", "after"):
                a = bench.before_args if side == "before" else bench.after_args
                if a is None:
                    continue
                if bench.name in args.full:
                    a = [x for x in a if x != "--quick"]
                raw = args.raw / f"{bench.name}_{side}_{len(runs[side])}"
                if args.from_raw:
                    if not (raw / "run.json").is_file():
                        continue  # the sitting ended before this run
                    prev = json.loads((raw / "run.json").read_text())
                    files = json.loads((raw / "files.json").read_text())
                    r = figures(bench, prev, files)
                else:
                    r = run_once(bench, trees[side], a, args.cpu, args.timeout, raw)
                    (raw / "run.json").write_text(json.dumps(r, default=str))
                runs[side].append(r)
                print(
                    f"{bench.name:22s} {side:6s} rc={r['rc']} {r['wall_seconds']:6.1f} s "
                    + (r.get("error", "")[-300:] if r["rc"] or "error" in r else ""),
                    flush=True,
                )
        rows = compare(runs)
        if bench.before_args is None:
            for row in rows:
                row["verdict"] = "after only (no before script)"
        data["benchmarks"].append(
            {
                "name": bench.name,
                "before_args": bench.before_args,
                "after_args": bench.after_args,
                "pairs": pairs,
                "note": "; ".join(
                    x
                    for x in (bench.note, "full mode (no --quick)" * (bench.name in args.full))
                    if x
                ),
                "full": bench.name in args.full,
                "runs": runs,
                "rows": rows,
                "status": "; ".join(
                    f"{s} failed: {r.get('error', '')[-200:]}"
                    for s in runs
                    for r in runs[s]
                    if "figures" not in r
                )
                or ("ok" if runs["after"] else "not run: the sitting ended first"),
            }
        )
        sitting = args.raw / "sitting.json"
        if args.from_raw:
            data.update(json.loads(sitting.read_text()))
        else:
            data["load_average_end"] = os.getloadavg()
            data["total_minutes"] = (time.perf_counter() - t_start) / 60
            keep = ("load_average_start", "load_average_end", "total_minutes", "machine")
            sitting.write_text(json.dumps({k: data[k] for k in keep}, default=str))
        write_results(
            args.name, data, render(data)
        )  # after every benchmark: a partial sitting keeps
    print(render(data))


if __name__ == "__main__":
    main()
