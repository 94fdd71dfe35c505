"""Value iteration, markovrl against QuantEcon's DiscreteDP and pymdptoolbox, same MDPs.

Cases: a random sparse MDP (10^4 states, 4 actions, 5 successors each), and markovrl/Grid-v0
with 8 moves at 100x100 and 1000x1000 (10^6 states, 8x10^6 state-actions; default layout:
bombs, walls, a goal), each at gamma 0.9 and 0.99, tolerance epsilon = 1e-6 for everyone.

markovrl and QuantEcon guarantee the same accuracy, ``||V - V*||_inf < eps / 2``. QuantEcon
stops on the rule ``||V_{k+1} - V_k||_inf < eps (1 - gamma) / (2 gamma)`` for a Jacobi step;
markovrl stops on it too, or, on a model without terminal states (the random MDP), on the span
rule ``span(L V - V) < eps (1 - gamma) / gamma`` and returns the midpoint of MacQueen's bounds,
which is within ``eps / 2`` of V* as well. QuantEcon sweeps Jacobi; markovrl's default
("auto") sweeps Gauss-Seidel on the grids (in place, alternating order, the stop certified by a
Jacobi sweep: same guarantee, fewer sweeps) and Jacobi on the random MDP; its Jacobi sweeps are
timed too ("markovrl-jacobi", skipped at 10^6 states, gamma 0.99, for the time budget). Policy
iteration ("markovrl-pi") starts from the greedy policy of 20 value-iteration sweeps and
evaluates each policy exactly, as QuantEcon's ("quantecon-pi", with a time limit) does;
pymdptoolbox stops on the span of the change with
threshold ``eps (1 - gamma) / gamma``, which is weaker (it stops earlier, with values
further from V*): its sweeps and its error against markovrl's V are reported beside its time.

Each solver runs in a process of its own per case (so peak memory is that solver's alone, read
from ``ru_maxrss``), which builds the model and warms the solver's compiled code up on a tiny
MDP once (both markovrl and QuantEcon use numba); the driver then asks the processes for one
timed solve each in turn, markovrl, QuantEcon, pymdptoolbox, QuantEcon PI, markovrl PI,
markovrl Jacobi,
round after round (at least 3 rounds; the 10^6-state gamma 0.99 case 1 round, the peers with a
time limit, for the time budget). The clock covers the solve call only; model building time is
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
SOLVERS = ("markovrl", "quantecon", "mdptoolbox", "quantecon-pi")
OURS = ("markovrl-pi", "markovrl-jacobi")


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


def prepare(solver: str, case: str, gamma: float) -> tuple[dict[str, Any], Any]:
    """Build the model and warm the solver up; return its figures and a timed ``solve()``.

    ``solve()`` returns ``(seconds, V, sweeps, extra)`` with the clock on the solve call only.
    """
    t0 = time.perf_counter()
    mdp = build_model(case, gamma)
    build_s = time.perf_counter() - t0
    S, A = mdp.n_states, mdp.n_actions
    meta: dict[str, Any] = {"solver": solver, "case": case, "gamma": gamma, "S": S, "A": A}
    if solver.startswith("markovrl"):
        from markovrl import planning

        tiny = build_model("grid100", gamma)
        tw = time.perf_counter()
        planning.value_iteration(tiny, tol=1e-2)
        planning.value_iteration(tiny, tol=1e-2, sweep="jacobi")
        planning.value_iteration(build_model("random10k", gamma), tol=1e-2)  # the span path
        planning.policy_iteration(tiny)
        warm = time.perf_counter() - tw

        def solve() -> tuple[float, np.ndarray, int, dict[str, Any]]:
            t = time.perf_counter()
            if solver == "markovrl-pi":
                res = planning.policy_iteration(mdp)
            else:
                sweep = "jacobi" if solver == "markovrl-jacobi" else "auto"
                res = planning.value_iteration(mdp, tol=TOL, sweep=sweep)  # type: ignore[arg-type]
            secs = time.perf_counter() - t
            assert res.converged
            extra = {
                "gauss_seidel_sweeps": res.sweeps.count("gauss-seidel"),
                "span_stop": bool(res.sweeps and res.sweeps[-1] == "jacobi-span"),
                "warm_start_sweeps": res.extra.get("warm_start_sweeps", 0.0),
            }
            return secs, res.V, res.iterations, extra

    elif solver.startswith("quantecon"):
        import scipy.sparse as sp
        from quantecon.markov import DiscreteDP

        s_idx = np.repeat(np.arange(S), A)
        a_idx = np.tile(np.arange(A), S)
        tw = time.perf_counter()
        small = DiscreteDP(
            np.zeros(4), sp.csr_matrix(np.eye(2)[[0, 1, 1, 0]]), 0.9, [0, 0, 1, 1], [0, 1, 0, 1]
        )
        small.solve(method="value_iteration", epsilon=1e-3)
        small.solve(method="policy_iteration")
        warm = time.perf_counter() - tw
        tb = time.perf_counter()
        ddp = DiscreteDP(mdp.r.ravel(), sp.csr_matrix(mdp.P), gamma, s_idx, a_idx)
        build_s += time.perf_counter() - tb

        qe_method = "policy_iteration" if solver == "quantecon-pi" else "value_iteration"

        def solve() -> tuple[float, np.ndarray, int, dict[str, Any]]:
            t = time.perf_counter()
            if qe_method == "policy_iteration":
                res = ddp.solve(method=qe_method, max_iter=10**6)
            else:
                res = ddp.solve(method=qe_method, epsilon=TOL, max_iter=10**6)
            secs = time.perf_counter() - t
            return secs, np.asarray(res.v), int(res.num_iter), {}

    elif solver == "mdptoolbox":
        import mdptoolbox.mdp
        import mdptoolbox.util

        # the checks build dense intermediates that cannot be allocated at 10^6 states
        mdptoolbox.util.check = lambda P, R: None
        warm = 0.0
        Pa = [mdp.P[a::A].tocsr() for a in range(A)]

        def solve() -> tuple[float, np.ndarray, int, dict[str, Any]]:
            # a fresh object each time (its run() continues from its own V); set-up untimed
            vi = mdptoolbox.mdp.ValueIteration(Pa, mdp.r, gamma, epsilon=TOL, max_iter=10**6)
            t = time.perf_counter()
            vi.run()
            secs = time.perf_counter() - t
            return secs, np.asarray(vi.V), int(vi.iter), {}

    else:
        raise SystemExit(f"unknown solver {solver}")
    meta.update(build_seconds=build_s, warmup_seconds=warm, rss_before_solve_mb=_rss_mb())
    return meta, solve


def serve(solver: str, case: str, gamma: float, v_dir: str) -> None:
    """A worker process: prepare once, then one timed solve per ``run TAG`` line on stdin.

    Each answer is one JSON line; V goes to ``v_dir/<solver>-<case>-<gamma>-<TAG>.npy``.
    """
    meta, solve = prepare(solver, case, gamma)
    print(json.dumps({"ready": True, **meta}), flush=True)
    for line in sys.stdin:
        cmd = line.split()
        if not cmd or cmd[0] != "run":
            break
        secs, V, sweeps, extra = solve()
        v_out = Path(v_dir) / f"{solver}-{case}-{gamma}-{cmd[1]}.npy"
        np.save(v_out, np.asarray(V, dtype=np.float64))
        out = dict(meta, seconds=secs, sweeps=sweeps, v_path=str(v_out), **extra)
        out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(json.dumps(out), flush=True)


class Worker:
    """The driver's handle on one :func:`serve` process (its own memory, its own clock)."""

    def __init__(self, solver: str, case: str, gamma: float, tmp: Path) -> None:
        self.solver = solver
        self.dead: dict[str, Any] | None = None
        cmd = [sys.executable, "-m", "benchmarks.planning", "--serve", solver, case]
        self.proc = subprocess.Popen(
            [*cmd, str(gamma), str(tmp)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.base = {"solver": solver, "case": case, "gamma": gamma}
        self._read(None)  # ready

    def _read(self, limit: float | None) -> dict[str, Any]:
        import select

        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], limit)
        if not ready:
            self.close()
            self.dead = {**self.base, "timed_out": limit}
            return self.dead
        line = self.proc.stdout.readline()
        if not line:
            err = self.proc.stderr.read() if self.proc.stderr else ""
            self.dead = {**self.base, "failed": " | ".join(err.strip().splitlines()[-3:])}
            return self.dead
        return dict(json.loads(line))

    def run(self, tag: str, limit: float | None) -> dict[str, Any]:
        if self.dead is not None:
            return self.dead
        assert self.proc.stdin is not None
        t = time.perf_counter()
        self.proc.stdin.write(f"run {tag}\n")
        self.proc.stdin.flush()
        res = self._read(limit)
        res["command_seconds"] = time.perf_counter() - t
        return res

    def close(self) -> None:
        if self.proc.poll() is None:
            if self.proc.stdin is not None:
                try:
                    self.proc.stdin.write("quit\n")
                    self.proc.stdin.close()
                except BrokenPipeError:
                    pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


# --------------------------------------------------------------------------- driver
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the small cases")
    ap.add_argument("--pairs", type=int, default=3, help="rounds of alternation (>= 3)")
    ap.add_argument("--big-limit", type=float, default=300.0, help="peer time limit, 10^6 states")
    ap.add_argument(
        "--pi-limit", type=float, default=60.0, help="QuantEcon PI's time limit per solve"
    )
    ap.add_argument("--cases", nargs="+", choices=CASES, default=None, help="cases to run")
    ap.add_argument("--gammas", nargs="+", type=float, default=list(GAMMAS), help="discounts")
    ap.add_argument(
        "--solvers",
        nargs="+",
        choices=[*SOLVERS, *OURS],
        default=None,
        help="run only these solvers (markovrl, the reference of the differences, always runs)",
    )
    ap.add_argument("--serve", nargs=4, metavar=("SOLVER", "CASE", "GAMMA", "V_DIR"))
    ap.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        default=None,
        help="write results/planning.json and .md from these results files, a later file's row "
        "replacing an earlier one's for the same case and gamma (no solver runs)",
    )
    args = ap.parse_args(argv)
    if args.merge:
        return _merge(args.merge)
    if args.serve:
        solver, case, gamma, v_dir = args.serve
        serve(solver, case, float(gamma), v_dir)
        return 0
    threads = set_threads(os.cpu_count() or 1)
    uptime_start = _uptime()
    t_start = time.perf_counter()
    cases = args.cases or (QUICK_CASES if args.quick else CASES)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        for case in cases:
            for gamma in args.gammas:
                big = case == "grid1000"
                pairs = 1 if (big and gamma == 0.99) else args.pairs
                limit = args.big_limit if big else 600.0
                solvers = [*SOLVERS, *OURS]
                if big and gamma == 0.99:
                    solvers.remove("markovrl-jacobi")
                if args.solvers:
                    solvers = [x for x in solvers if x in args.solvers or x == "markovrl"]
                runs: dict[str, list[dict[str, Any]]] = {s: [] for s in solvers}
                load = os.getloadavg()
                workers = {s: Worker(s, case, gamma, tmp) for s in solvers}
                for k in range(pairs):
                    for s in solvers:
                        lim = None if s.startswith("markovrl") else limit
                        if s == "quantecon-pi":
                            lim = min(limit, args.pi_limit)
                        r = workers[s].run(str(k), lim)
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
                for w in workers.values():
                    w.close()
                row = _summarise(case, gamma, runs, pairs)
                row["load_average_at_start"] = load
                rows.append(row)
    table = _table(rows)
    rounds = ", ".join(f"{r['case']} gamma {r['gamma']}: {r['rounds']}" for r in rows)
    table += (
        f"Rounds (solvers alternating, one process per solver and case): {rounds}. "
        f"Load average (1, 5, 15 min) at the start: {uptime_start.split('load average:')[-1].strip()}; "
        f"at the end: {_uptime().split('load average:')[-1].strip()} on {os.cpu_count()} cores "
        "shared with other work.\n"
    )
    data = {
        "benchmark": "planning",
        "tol": TOL,
        "threads": threads,
        "machine": machine(["quantecon", "pymdptoolbox"]),
        "load_average": os.getloadavg(),
        "uptime_start": uptime_start,
        "uptime_end": _uptime(),
        "total_seconds": time.perf_counter() - t_start,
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


def _merge(paths: list[str]) -> int:
    """Merge results files (see ``--merge``) into results/planning.json and .md."""
    runs = [json.loads(Path(p).read_text()) for p in paths]
    rows: dict[tuple[str, float], dict[str, Any]] = {}
    for data in runs:
        for row in data["rows"]:
            row = dict(row)
            row["from_run"] = data.get("uptime_start", "")
            rows[(row["case"], row["gamma"])] = row
    merged = dict(runs[0])
    merged["rows"] = list(rows.values())
    merged["merged_from"] = [
        {
            "file": Path(p).name,
            "uptime_start": d.get("uptime_start"),
            "uptime_end": d.get("uptime_end"),
        }
        for p, d in zip(paths, runs, strict=True)
    ]
    table = _table(merged["rows"])
    table += (
        "Runs merged (a later run's row replaces an earlier one's): "
        + "; ".join(
            f"{m['file']} (start: {m['uptime_start']}; end: {m['uptime_end']})"
            for m in merged["merged_from"]
        )
        + ". Rounds: "
        + ", ".join(f"{r['case']} gamma {r['gamma']}: {r['rounds']}" for r in merged["rows"])
        + ".\n"
    )
    jp, mp = write_results("planning", merged, table)
    print(table)
    print(f"wrote {jp} and {mp}")
    return 0


def _uptime() -> str:
    try:
        return subprocess.run(
            ["uptime"], capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        return f"load average {os.getloadavg()}"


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
            entry["gauss_seidel_sweeps"] = ok[0].get("gauss_seidel_sweeps")
            entry["span_stop"] = ok[0].get("span_stop", False)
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
    # each ratio is taken within one round (the solvers alternate), then the median
    for ours, peer, key in (
        ("markovrl", "quantecon", "speedup_vs_quantecon"),
        ("markovrl", "mdptoolbox", "speedup_vs_mdptoolbox"),
        ("markovrl-pi", "quantecon-pi", "pi_speedup_vs_quantecon_pi"),
        ("markovrl-pi", "quantecon", "pi_speedup_vs_quantecon_vi"),
    ):
        if ours not in runs or peer not in runs:
            continue
        mk = [r.get("seconds") for r in runs[ours]]
        ps = [r.get("seconds") for r in runs[peer]]
        ratios = [p / m for p, m in zip(ps, mk, strict=True) if p and m]
        if ratios:
            row[key] = statistics.median(ratios)
        elif runs[peer] and runs[peer][0].get("timed_out") and any(mk):
            row[key] = (
                f"> {runs[peer][0]['timed_out'] / statistics.median([x for x in mk if x]):.3g}"
            )
    for s in ("markovrl", "markovrl-jacobi", "quantecon"):
        e = row.get(s) or {}
        if "seconds" in e and e.get("sweeps"):
            e["ms_per_sweep"] = 1e3 * e["seconds"]["median"] / e["sweeps"]
    return row


def _fmt_solver(e: dict[str, Any] | None, unit: str = "sw") -> str:
    if e is None:
        return "not run"
    if "seconds" not in e:
        return str(e.get("error"))
    s = e["seconds"]
    gs = e.get("gauss_seidel_sweeps")
    sw = f"{e['sweeps']} {unit}" + (f" ({gs} GS)" if gs and unit == "sw" else "")
    if e.get("span_stop"):
        sw += ", span rule"
    return f"{s['median']:.3g} s [{s['min']:.3g}-{s['max']:.3g}], {sw}, {e['peak_rss_mb']:.0f} MB"


def _targets(r: dict[str, Any]) -> str:
    """Whether the issue's targets hold on this row, or by how much they are missed, and why."""
    notes = []
    for name, key in (
        ("VI vs QuantEcon VI", "speedup_vs_quantecon"),
        ("PI vs QuantEcon PI", "pi_speedup_vs_quantecon_pi"),
    ):
        x = r.get(key)
        if isinstance(x, float):
            notes.append(
                f"{name} >=10x: "
                + ("met" if x >= 10 else f"missed ({x:.3g}x, {10 / x:.3g}x short)")
            )
        elif isinstance(x, str):  # "> b": the peer timed out, b is a lower bound
            b = float(x.split()[-1])
            notes.append(
                f"{name} >=10x: "
                + (
                    f"met ({x}x, the peer timed out)"
                    if b >= 10
                    else f"not measured ({x}x: the peer timed out)"
                )
            )
    x = r.get("speedup_vs_quantecon")
    ours, qe = r.get("markovrl") or {}, r.get("quantecon") or {}
    if isinstance(x, float) and x < 10 and "ms_per_sweep" in ours and "ms_per_sweep" in qe:
        notes.append(
            f"why: {ours['sweeps']} sweeps at {ours['ms_per_sweep']:.3g} ms against QuantEcon's "
            f"{qe['sweeps']} at {qe['ms_per_sweep']:.3g} ms "
            f"({qe['ms_per_sweep'] / ours['ms_per_sweep']:.2g}x per sweep, "
            f"{qe['sweeps'] / ours['sweeps']:.2g}x fewer sweeps)"
        )
    if r["case"] == "grid1000" and r["gamma"] == 0.9:
        for name, key in (("VI", "markovrl"), ("PI", "markovrl-pi")):
            e = r.get(key) or {}
            if "seconds" in e:
                t, mb = e["seconds"]["median"], e["peak_rss_mb"]
                ok = t <= 10 and mb <= 3072
                notes.append(
                    f"{name} <=10 s, <=3 GB: "
                    + ("met" if ok else f"missed ({t:.3g} s, {mb:.0f} MB)")
                )
    return "; ".join(notes)


def _table(rows: list[dict[str, Any]]) -> str:
    header = [
        "case",
        "gamma",
        "markovrl VI",
        "QuantEcon VI",
        "pymdptoolbox VI (span rule)",
        "markovrl VI, Jacobi sweeps",
        "markovrl PI",
        "QuantEcon PI",
        "VI speedup vs QE VI",
        "PI speedup vs QE PI",
        "PI speedup vs QE VI",
        "VI speedup vs mdptoolbox",
        "|V_QE - V|, |V_mdpt - V|, |V_jacobi - V|, |V_QE-PI - V|",
        "targets",
    ]
    body = []
    for r in rows:
        diffs = ", ".join(
            f"{r[s]['max_abs_diff_vs_markovrl']:.2g}" if "max_abs_diff_vs_markovrl" in r[s] else "-"
            for s in ("quantecon", "mdptoolbox", "markovrl-jacobi", "quantecon-pi")
            if s in r
        )
        sp = [
            r.get(k, "-")
            for k in (
                "speedup_vs_quantecon",
                "pi_speedup_vs_quantecon_pi",
                "pi_speedup_vs_quantecon_vi",
                "speedup_vs_mdptoolbox",
            )
        ]
        body.append(
            [
                r["case"],
                r["gamma"],
                _fmt_solver(r["markovrl"]),
                _fmt_solver(r.get("quantecon")),
                _fmt_solver(r.get("mdptoolbox")),
                _fmt_solver(r.get("markovrl-jacobi")),
                _fmt_solver(r.get("markovrl-pi"), "steps"),
                _fmt_solver(r.get("quantecon-pi"), "steps"),
                *[f"{x:.3g}x" if isinstance(x, float) else str(x) for x in sp],
                diffs,
                _targets(r),
            ]
        )
    note = (
        f"\nValue iteration to eps = {TOL:g} (markovrl and QuantEcon: the sup-norm rule on a "
        "Jacobi step; markovrl sweeps Gauss-Seidel (GS) and certifies with Jacobi sweeps; "
        "pymdptoolbox: its span rule without the bounds' correction, fewer sweeps, values further "
        "from V*; markovrl on a model without terminal states: the span rule WITH MacQueen's "
        "bounds, whose midpoint is within eps / 2 of V* like the sup-norm rule's). Medians of the "
        "rounds (min-max), solve call only, peak RSS of the solver's own process "
        "(model included), PI: improvement steps (QuantEcon's PI solves each policy's linear "
        "system with scipy's direct solver). Speedups: the median over rounds of the ratio within "
        "a round. Target: markovrl VI and PI >= 10x faster than QuantEcon's; "
        "10^6 states, gamma 0.9: VI and PI within 10 s and 3 GB.\n"
    )
    return md_table(header, body) + "\n" + note


if __name__ == "__main__":
    sys.exit(main())
