"""Shared machinery for markovrl's benchmarks: alternate runs, machine facts, JSON + markdown.

Every benchmark compares markovrl with a peer on the same work in the same run,
alternating A, B, A, B (at least three pairs), and reports the median, min and max of each
side and the median of the pairwise ratios. Results go to ``benchmarks/results/<name>.json``
(figures, package versions, thread counts, CPU model, date) and ``<name>.md`` (a table
that ``docs/benchmarks.md`` includes).
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def set_threads(n: int) -> dict[str, str]:
    """Pin BLAS/OpenMP/XLA/numba/torch thread counts (call before importing the libraries)."""
    env = {
        "OMP_NUM_THREADS": str(n),
        "OPENBLAS_NUM_THREADS": str(n),
        "MKL_NUM_THREADS": str(n),
        "NUMBA_NUM_THREADS": str(n),
        "XLA_FLAGS": f"--xla_cpu_multi_thread_eigen={'true' if n > 1 else 'false'} "
        f"intra_op_parallelism_threads={n}",
    }
    os.environ.update(env)
    return env


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def versions(packages: Iterable[str]) -> dict[str, str]:
    out = {}
    for p in packages:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def machine(packages: Iterable[str] = ()) -> dict[str, Any]:
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "versions": versions(["markovrl", "numpy", "scipy", "numba", *packages]),
    }


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def alternate(
    a: Callable[[], float], b: Callable[[], float], pairs: int = 3
) -> tuple[list[float], list[float]]:
    """Run ``a, b, a, b, ...`` ``pairs`` times; each callable returns its own measured figure."""
    xs, ys = [], []
    for _ in range(pairs):
        xs.append(float(a()))
        ys.append(float(b()))
    return xs, ys


def summary(xs: Sequence[float]) -> dict[str, float]:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def ratio_median(num: Sequence[float], den: Sequence[float]) -> float:
    return statistics.median(n / d for n, d in zip(num, den, strict=True) if d)


def write_results(name: str, data: dict[str, Any], table: str) -> tuple[Path, Path]:
    """Write ``results/<name>.json`` and ``results/<name>.md``."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    jp = RESULTS / f"{name}.json"
    mp = RESULTS / f"{name}.md"
    jp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    mp.write_text(table.rstrip() + "\n")
    return jp, mp


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    def fmt(x: Any) -> str:
        if isinstance(x, float):
            return f"{x:.4g}"
        return str(x)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)
