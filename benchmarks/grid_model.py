"""Time and peak memory to build the exact model of the text's 1000x1000 grid (section 5).

Builds the :class:`~markovrl.mdp.TabularMDP` of a generated 1000x1000 grid with 4 and 8
moves (4 and 8 million state-actions), deterministic and slippery, each in a fresh
subprocess so its peak resident memory (``ru_maxrss``) is its own; the baseline memory
of the interpreter with markovrl imported is measured the same way and reported beside
it. Medians of 3 runs. There is no peer: QuantEcon and pymdptoolbox take a model as
input rather than building one from a grid.

Run: ``.venv/bin/python -m benchmarks.grid_model`` (``--quick`` for a 200x200 grid).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from benchmarks._common import machine, md_table, summary, write_results

_CHILD = r"""
import json, resource, sys, time
size, moves, slippery = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
from markovrl.envs import GridLayout, build_dynamics
import markovrl.mdp
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
if moves == 0:
    print(json.dumps({"seconds": 0.0, "peak_mib": base / 1024, "base_mib": base / 1024}))
    sys.exit(0)
t0 = time.perf_counter()
lay = GridLayout.generate(size, bomb_density=0.1, wall_density=0.1, seed=0)
dyn = build_dynamics(lay, moves=moves, slippery=slippery)
t1 = time.perf_counter()
mdp = dyn.to_mdp(0.99)
t2 = time.perf_counter()
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": t2 - t0, "dynamics_seconds": t1 - t0, "mdp_seconds": t2 - t1,
                  "peak_mib": peak / 1024, "base_mib": base / 1024, "nnz": int(mdp.P.nnz),
                  "state_actions": mdp.n_states * mdp.n_actions}))
"""


def _run(size: int, moves: int, slippery: float) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(size), str(moves), str(slippery)],
        check=True,
        capture_output=True,
        text=True,
    )
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 200x200 grid, one repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    size = 200 if args.quick else 1000
    repeats = 1 if args.quick else args.repeats
    cases = [(4, 0.0), (8, 0.0), (4, 0.2), (8, 0.2)]
    load_before = os.getloadavg()
    base = [_run(size, 0, 0.0)["peak_mib"] for _ in range(repeats)]
    results: dict[str, dict[str, object]] = {}
    rows = []
    for moves, slip in cases:
        runs = [_run(size, moves, slip) for _ in range(repeats)]
        secs = summary([r["seconds"] for r in runs])
        peak = summary([r["peak_mib"] for r in runs])
        key = f"{size}x{size}, {moves} moves, slippery={slip}"
        results[key] = {
            "seconds": secs,
            "dynamics_seconds": summary([r["dynamics_seconds"] for r in runs]),
            "mdp_seconds": summary([r["mdp_seconds"] for r in runs]),
            "peak_mib": peak,
            "nnz": runs[0]["nnz"],
            "state_actions": runs[0]["state_actions"],
        }
        rows.append(
            [
                key,
                f"{int(runs[0]['state_actions']):,}",
                f"{int(runs[0]['nnz']):,}",
                secs["median"],
                f"{secs['min']:.3g}-{secs['max']:.3g}",
                peak["median"],
                peak["median"] - summary(base)["median"],
            ]
        )
    data = {
        "name": "grid_model",
        "size": size,
        "repeats": repeats,
        "baseline_peak_mib": summary(base),
        "cases": results,
        "machine": machine(),
        "loadavg_before_after": [load_before, os.getloadavg()],
    }
    table = md_table(
        [
            "grid",
            "state-actions",
            "nnz",
            "build s (median)",
            "min-max s",
            "peak MiB",
            "peak over import MiB",
        ],
        rows,
    )
    table += (
        f"\n\nBuild = generate the layout, the CSR dynamics and the TabularMDP (validated). "
        f"Peak = ru_maxrss of a fresh process; importing markovrl alone peaks at "
        f"{summary(base)['median']:.0f} MiB. Medians of {repeats}. Load average "
        f"{load_before[0]:.1f} before, {os.getloadavg()[0]:.1f} after, on "
        f"{os.cpu_count()} cores."
    )
    write_results("grid_model" if not args.quick else "grid_model_quick", data, table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
