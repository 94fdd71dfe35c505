"""How sweep throughput grows from 1 to 2 workers: trials per minute, local pool and Ray.

Each measurement runs one whole sweep (tabular Q-learning on markovrl/GridMaze-v0, the
trials of ``examples/sweep_gridmaze.toml`` with a longer budget) and counts finished trials
per minute of wall time, pool start-up included, as a user sees it. 1 and 2 workers
alternate (A, B, A, B, ...; at least three pairs) on each backend; the figure of interest
is the median of the pairwise ratios (2 workers / 1 worker), at most 2 on this 2-core
machine. ``--quick`` runs smaller sweeps (for CI).

    .venv/bin/python -m benchmarks.sweep_scaling [--quick] [--no-ray]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import alternate, machine, md_table, ratio_median, summary, write_results


def make_spec(n_seeds: int, episodes: int) -> Any:
    from markovrl import sweep as sw

    return sw.sweep_from_mapping(
        {
            "name": "scaling",
            "algo": "q-learning",
            "env": "markovrl/GridMaze-v0",
            "episodes": episodes,
            "eval_episodes": 10,
            "n_seeds": n_seeds,
            "config": {"gamma": 0.9},
            "grid": {"alpha": [0.1, 0.5], "epsilon": [0.1, 0.3]},
        }
    )


def measure(backend_name: str, workers: int, spec: Any, root: Path) -> float:
    """Trials per minute of one whole sweep (backend start-up included)."""
    from markovrl import sweep as sw
    from markovrl.distributed import LocalBackend, RayBackend

    d = Path(tempfile.mkdtemp(dir=root))
    t0 = time.perf_counter()
    backend: Any = LocalBackend(workers) if backend_name == "local" else RayBackend(workers)
    with backend:
        state = sw.execute(sw.create_state(spec, d), backend)
    seconds = time.perf_counter() - t0
    n = state.counts()["done"]
    assert n == len(state.trials), state.counts()
    shutil.rmtree(d, ignore_errors=True)
    return 60.0 * n / seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sweeps, for CI")
    ap.add_argument("--no-ray", action="store_true", help="local backend only")
    ap.add_argument("--pairs", type=int, default=3)
    args = ap.parse_args()
    n_seeds, episodes = (1, 300) if args.quick else (2, 3000)
    spec = make_spec(n_seeds, episodes)
    root = Path(tempfile.mkdtemp(prefix="markovrl-sweep-bench-"))
    results: dict[str, Any] = {
        "machine": machine(["ray"]),
        "work": f"{4 * n_seeds} trials of q-learning on GridMaze, {episodes} episodes each",
        "metric": "trials per minute of wall time (whole sweep, pool start-up included)",
        "backends": {},
    }
    rows = []
    backends = ["local"] if args.no_ray else ["local", "ray"]
    try:
        for name in backends:
            if name == "ray":
                import ray

                ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
                measure("ray", 2, spec, root)  # warm Ray's worker processes once, not timed
            one, two = alternate(
                lambda n=name: measure(n, 1, spec, root),
                lambda n=name: measure(n, 2, spec, root),
                pairs=args.pairs,
            )
            if name == "ray":
                ray.shutdown()
            ratio = ratio_median(two, one)
            results["backends"][name] = {
                "workers_1": summary(one),
                "workers_2": summary(two),
                "raw_1": one,
                "raw_2": two,
                "speedup_2_over_1": ratio,
            }
            s1, s2 = summary(one), summary(two)
            rows.append(
                (
                    name,
                    f"{s1['median']:.1f} [{s1['min']:.1f}, {s1['max']:.1f}]",
                    f"{s2['median']:.1f} [{s2['min']:.1f}, {s2['max']:.1f}]",
                    f"{ratio:.2f}x",
                )
            )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    table = (
        f"Sweep throughput ({results['work']}; {results['machine']['cores']} cores, "
        f"{results['machine']['cpu']}), trials/min, median [min, max] of {args.pairs} alternated runs:\n\n"
        + md_table(("backend", "1 worker", "2 workers", "speed-up (median of ratios)"), rows)
    )
    write_results("sweep_scaling" + ("_quick" if args.quick else ""), results, table)
    print(table)


if __name__ == "__main__":
    main()
