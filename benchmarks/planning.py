"""Value iteration, markovrl against QuantEcon's DiscreteDP and pymdptoolbox, same MDPs.

Cases: a random sparse MDP (10^4 states, 4 actions, 5 successors each), and markovrl/Grid-v0
with 8 moves at 100x100 and 1000x1000 (10^6 states, 8x10^6 state-actions; default layout:
bombs, walls, a goal), each at gamma 0.9 and 0.99, tolerance epsilon = 1e-6 for everyone.

markovrl and QuantEcon stop on the same rule, ``||V_{k+1} - V_k||_inf < eps (1 - gamma) / (2
gamma)``, so they do the same work; pymdptoolbox stops on the span of the change with
threshold ``eps (1 - gamma) / gamma``, which is weaker (it stops earlier, with values
further from V*): its sweeps and its error against markovrl's V are reported beside its time.

Each solve runs in a fresh subprocess (so peak memory is that solver's alone, read from
``ru_maxrss``), in the order markovrl, QuantEcon, pymdptoolbox, repeated (at least 3 rounds;
the 10^6-state gamma 0.99 case 1 round, its peers with a time limit, for the time budget). The
clock covers the solve call only: the model is built first and each library's compiled code is
warmed up on a tiny MDP first (both markovrl and QuantEcon use numba); model building time is
reported separately. pymdptoolbox's input checks (which cannot allocate at 10^6 states) are
bypassed at run time by replacing ``mdptoolbox.util.check``; nothing is patched on disk.

Run: ``.venv/bin/python -m benchmarks.planning [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import machine, md_table, set_threads, summary, write_results

TOL = 1e-6
GAMMAS = (0.9, 0.99)
CASES = ("random10k", "grid100", "grid1000")
QUICK_CASES = ("random10k", "grid100")
SOLVERS = ("markovrl", "quantecon", "mdptoolbox")


# --------------------------------------------------------------------------- models
def build_model(case: str, gamma: float) -> Any:
    """The TabularMDP of a case (the same arrays feed every solver)."""
    import scipy.sparse as sp

    from markovrl.mdp import TabularMDP

    if case == "random10k":
        rng = np.random.default_rng(0)
        S, A, k = 10_000, 4, 5
        cols = np.stack([rng.choice(S, size=k, replace=False) for _ in range(S * A)]).ravel()
        probs = rng.dirichlet(np.ones(k), size=S * A).ravel()
        P = sp.csr_matrix((probs, cols, np.arange(0, S * A * k + 1, k)), shape=(S * A, S))
        R = rng.normal(size=(S, A))
        return TabularMDP(P, R, gamma)
    from markovrl.envs.make import make_env

    size = {"grid100": 100, "grid1000": 1000}[case]
    env = make_env("markovrl/Grid-v0", size=size, moves=8)
    return TabularMDP.from_gymnasium(env, gamma)


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024
    return float("nan")


def worker(solver: str, case: str, gamma: float, v_out: str) -> dict[str, Any]:
    """One timed solve in this process; returns the figures, writes V to ``v_out`` (.npy)."""
    t0 = time.perf_counter()
    mdp = build_model(case, gamma)
    build_s = time.perf_counter() - t0
    S, A = mdp.n_states, mdp.n_actions
    out: dict[str, Any] = {"solver": solver, "case": case, "gamma": gamma, "S": S, "A": A}
    if solver.startswith("markovrl"):
        from markovrl import planning

        tiny = build_model("grid100", gamma)
        tw = time.perf_counter()
        planning.value_iteration(tiny, tol=1e-2)
        planning.policy_iteration(tiny)
        warm = time.perf_counter() - tw
        rss0 = _rss_mb()
        fn = planning.policy_iteration if solver == "markovrl-pi" else planning.value_iteration
        t = time.perf_counter()
        res = fn(mdp, tol=TOL) if solver == "markovrl" else fn(mdp)
        secs = time.perf_counter() - t
        V, sweeps = res.V, res.iterations
        assert res.converged
    elif solver == "quantecon":
        import scipy.sparse as sp
        from quantecon.markov import DiscreteDP

        s_idx = np.repeat(np.arange(S), A)
        a_idx = np.tile(np.arange(A), S)
        tw = time.perf_counter()
        small = DiscreteDP(
            np.zeros(4), sp.csr_matrix(np.eye(2)[[0, 1, 1, 0]]), 0.9, [0, 0, 1, 1], [0, 1, 0, 1]
        )
        small.solve(method="value_iteration", epsilon=1e-3)
        warm = time.perf_counter() - tw
        tb = time.perf_counter()
        ddp = DiscreteDP(mdp.r.ravel(), sp.csr_matrix(mdp.P), gamma, s_idx, a_idx)
        build_s += time.perf_counter() - tb
        rss0 = _rss_mb()
        t = time.perf_counter()
        res = ddp.solve(method="value_iteration", epsilon=TOL, max_iter=10**6)
        secs = time.perf_counter() - t
        V, sweeps = np.asarray(res.v), int(res.num_iter)
    elif solver == "mdptoolbox":
        import mdptoolbox.mdp
        import mdptoolbox.util

        # the checks build dense intermediates that cannot be allocated at 10^6 states
        mdptoolbox.util.check = lambda P, R: None
        warm = 0.0
        tb = time.perf_counter()
        Pa = [mdp.P[a::A].tocsr() for a in range(A)]
        vi = mdptoolbox.mdp.ValueIteration(Pa, mdp.r, gamma, epsilon=TOL, max_iter=10**6)
        build_s += time.perf_counter() - tb
        rss0 = _rss_mb()
        t = time.perf_counter()
        vi.run()
        secs = time.perf_counter() - t
        V, sweeps = np.asarray(vi.V), int(vi.iter)
    else:
        raise SystemExit(f"unknown solver {solver}")
    np.save(v_out, np.asarray(V, dtype=np.float64))
    out.update(
        seconds=secs,
        sweeps=sweeps,
        build_seconds=build_s,
        warmup_seconds=warm,
        rss_before_solve_mb=rss0,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    return out


def run_one(
    solver: str, case: str, gamma: float, tmp: Path, tag: str, limit: float | None
) -> dict[str, Any]:
    v_out = tmp / f"{solver}-{case}-{gamma}-{tag}.npy"
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.planning",
        "--worker",
        solver,
        case,
        str(gamma),
        str(v_out),
    ]
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=limit, check=False)
    except subprocess.TimeoutExpired:
        return {"solver": solver, "case": case, "gamma": gamma, "timed_out": limit}
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-3:]
        return {"solver": solver, "case": case, "gamma": gamma, "failed": " | ".join(tail)}
    res = dict(json.loads(proc.stdout.strip().splitlines()[-1]))
    res["command_seconds"] = wall
    res["v_path"] = str(v_out)
    return res


# --------------------------------------------------------------------------- driver
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the small cases")
    ap.add_argument("--pairs", type=int, default=3, help="rounds of alternation (>= 3)")
    ap.add_argument("--big-limit", type=float, default=300.0, help="peer time limit, 10^6 states")
    ap.add_argument("--cases", nargs="+", choices=CASES, default=None, help="cases to run")
    ap.add_argument("--gammas", nargs="+", type=float, default=list(GAMMAS), help="discounts")
    ap.add_argument("--worker", nargs=4, metavar=("SOLVER", "CASE", "GAMMA", "V_OUT"))
    args = ap.parse_args(argv)
    if args.worker:
        solver, case, gamma, v_out = args.worker
        print(json.dumps(worker(solver, case, float(gamma), v_out)))
        return 0
    threads = set_threads(os.cpu_count() or 1)
    cases = args.cases or (QUICK_CASES if args.quick else CASES)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        for case in cases:
            for gamma in args.gammas:
                big = case == "grid1000"
                pairs = 1 if (big and gamma == 0.99) else args.pairs
                limit = args.big_limit if big else 600.0
                runs: dict[str, list[dict[str, Any]]] = {s: [] for s in (*SOLVERS, "markovrl-pi")}
                for k in range(pairs):
                    for s in (*SOLVERS, "markovrl-pi"):
                        lim = None if s.startswith("markovrl") else limit
                        r = run_one(s, case, gamma, tmp, str(k), lim)
                        runs[s].append(r)
                        print(
                            json.dumps(
                                {
                                    x: r.get(x)
                                    for x in (
                                        "solver",
                                        "case",
                                        "gamma",
                                        "seconds",
                                        "sweeps",
                                        "peak_rss_mb",
                                        "timed_out",
                                        "failed",
                                    )
                                }
                            ),
                            flush=True,
                        )
                rows.append(_summarise(case, gamma, runs, pairs))
    table = _table(rows)
    data = {
        "benchmark": "planning",
        "tol": TOL,
        "threads": threads,
        "machine": machine(["quantecon", "pymdptoolbox"]),
        "load_average": os.getloadavg(),
        "clock": "solve call only (model built and compiled code warmed up first); "
        "build and whole-command seconds recorded separately",
        "rows": rows,
    }
    name = "planning_quick" if args.quick else "planning"
    if args.cases:
        name += "_" + "_".join(args.cases)
    jp, mp = write_results(name, data, table)
    print(table)
    print(f"wrote {jp} and {mp}")
    return 0


def _summarise(
    case: str, gamma: float, runs: dict[str, list[dict[str, Any]]], pairs: int
) -> dict[str, Any]:
    ref_path = next((r["v_path"] for r in runs["markovrl"] if "v_path" in r), None)
    V_ref = np.load(ref_path) if ref_path else None
    row: dict[str, Any] = {"case": case, "gamma": gamma, "rounds": pairs}
    for s, rs in runs.items():
        ok = [r for r in rs if "seconds" in r]
        entry: dict[str, Any] = {
            "runs": [{k: v for k, v in r.items() if k != "v_path"} for r in rs]
        }
        if ok:
            entry["seconds"] = summary([r["seconds"] for r in ok])
            entry["sweeps"] = ok[0]["sweeps"]
            entry["peak_rss_mb"] = max(r["peak_rss_mb"] for r in ok)
            entry["rss_before_solve_mb"] = max(r["rss_before_solve_mb"] for r in ok)
            entry["build_seconds"] = statistics.median(r["build_seconds"] for r in ok)
            if V_ref is not None:
                entry["max_abs_diff_vs_markovrl"] = float(
                    np.max(np.abs(np.load(ok[0]["v_path"]) - V_ref))
                )
        else:
            entry["error"] = rs[0].get("failed") or f"timed out after {rs[0].get('timed_out')} s"
        row[s] = entry
    mk = [r.get("seconds") for r in runs["markovrl"]]
    for peer in ("quantecon", "mdptoolbox"):
        ps = [r.get("seconds") for r in runs[peer]]
        ratios = [p / m for p, m in zip(ps, mk, strict=True) if p and m]
        if ratios:
            row[f"speedup_vs_{peer}"] = statistics.median(ratios)
        elif runs[peer] and runs[peer][0].get("timed_out") and mk and mk[0]:
            row[f"speedup_vs_{peer}"] = (
                f"> {runs[peer][0]['timed_out'] / statistics.median(mk):.3g}"
            )
    return row


def _fmt_solver(e: dict[str, Any]) -> str:
    if "seconds" not in e:
        return str(e.get("error"))
    s = e["seconds"]
    return f"{s['median']:.3g} s [{s['min']:.3g}-{s['max']:.3g}], {e['sweeps']} sw, {e['peak_rss_mb']:.0f} MB"


def _table(rows: list[dict[str, Any]]) -> str:
    header = [
        "case",
        "gamma",
        "markovrl VI",
        "QuantEcon VI",
        "pymdptoolbox VI (span rule)",
        "markovrl PI",
        "speedup vs QE",
        "speedup vs mdptoolbox",
        "|V_QE - V|, |V_mdpt - V|",
    ]
    body = []
    for r in rows:
        diffs = ", ".join(
            f"{r[s]['max_abs_diff_vs_markovrl']:.2g}" if "max_abs_diff_vs_markovrl" in r[s] else "-"
            for s in ("quantecon", "mdptoolbox")
        )
        sp = [r.get(f"speedup_vs_{p}", "-") for p in ("quantecon", "mdptoolbox")]
        body.append(
            [
                r["case"],
                r["gamma"],
                _fmt_solver(r["markovrl"]),
                _fmt_solver(r["quantecon"]),
                _fmt_solver(r["mdptoolbox"]),
                _fmt_solver(r["markovrl-pi"]),
                *[f"{x:.3g}x" if isinstance(x, float) else str(x) for x in sp],
                diffs,
            ]
        )
    note = (
        f"\nValue iteration to eps = {TOL:g} (markovrl and QuantEcon: sup-norm rule, same sweeps; "
        "pymdptoolbox: its span rule, fewer sweeps, values further from V*). Medians of the "
        "rounds (min-max), solve call only, peak RSS of the solver's own process "
        "(model included). Target: markovrl >= 10x faster than each peer; "
        "10^6 states, gamma 0.9: VI and PI within 10 s and 3 GB.\n"
    )
    return md_table(header, body) + "\n" + note


if __name__ == "__main__":
    sys.exit(main())
