"""``markovrl plot RUN_DIR [RUN_DIR ...]``: learning curves, and values and Q-tables for grids.

Runs of the same algorithm and environment (several seeds) are drawn as one mean line with
a 95% band. For a tabular run on a grid environment the greedy values with arrows and the
Q-table (one heat map per action) are drawn too. A folder that is not a run directory, or
a run with no metrics yet, is refused in one line; a half-written ``metrics.csv`` (a run
still going, or one killed) still plots what it has.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.errors import CheckpointError
from markovrl.runs import Run, read_metrics

PREFERRED = ("eval_return", "eval_mean_return", "episode_return", "return", "loss")


def register(sub: Any) -> None:
    p = sub.add_parser("plot", help="draw a run's figures", description=__doc__)
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    p.add_argument("--out", default=None, metavar="DIR", help="folder for the PNGs")
    p.add_argument("--metric", default=None, help="column of metrics.csv to plot")
    p.add_argument("--smooth", type=int, default=1, help="moving-average window")
    p.set_defaults(func=run)


def _pick_metric(rows: list[dict[str, Any]], wanted: str | None, where: str) -> str:
    cols = [k for k in rows[0] if k != "step"]
    if wanted is not None:
        if wanted not in cols:
            raise CheckpointError(
                f"{where}/metrics.csv has no column {wanted!r}; it has {', '.join(cols)}"
            )
        return wanted
    for name in PREFERRED:
        if name in cols and any(
            isinstance(r.get(name), float) and math.isfinite(r[name]) for r in rows
        ):
            return name
    numeric = [
        c for c in cols if any(isinstance(r.get(c), float) and math.isfinite(r[c]) for r in rows)
    ]
    if not numeric:
        raise CheckpointError(f"{where}/metrics.csv has no numeric column to plot")
    return numeric[0]


def run(args: argparse.Namespace) -> int:
    from markovrl import plots

    groups: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    runs: list[tuple[Run, dict[str, Any]]] = []
    metric: str | None = args.metric
    for d in args.run_dirs:
        path = Path(d)
        if not path.is_dir():
            raise CheckpointError(f"{d} is not a folder")
        run_dir = Run.open(path)
        conf = run_dir.read_config()
        try:
            rows = read_metrics(path)
        except CheckpointError:
            raise CheckpointError(f"{d} has no metrics yet (no metrics.csv)") from None
        if not rows:
            raise CheckpointError(f"{d} has no metrics yet (metrics.csv has no complete row)")
        metric = _pick_metric(rows, metric, d)
        x = np.array([float(r["step"]) for r in rows])
        y = np.array(
            [
                r.get(metric, math.nan) if isinstance(r.get(metric), float) else math.nan
                for r in rows
            ]
        )
        r = conf.get("run", {})
        groups[f"{r.get('algo', '?')} on {r.get('env', '?')}"].append((x, y))
        runs.append((run_dir, conf))
    out = Path(args.out) if args.out else runs[0][0].path / "figures"
    out.mkdir(parents=True, exist_ok=True)
    plots.learning_curves(
        groups, out / "learning_curve.png", ylabel=str(metric), smooth=args.smooth
    )
    written = [out / "learning_curve.png"]
    for run_dir, conf in runs:
        written.extend(
            _grid_figures(run_dir, conf, out if len(runs) == 1 else out / run_dir.path.name)
        )
    for w in written:
        print(f"wrote {w}")
    return 0


def _grid_figures(run_dir: Run, conf: dict[str, Any], out: Path) -> list[Path]:
    """V heat map and Q-table panels for a run whose checkpoint holds a Q-table of a grid env."""
    from markovrl import plots
    from markovrl.checkpoint import load_checkpoint
    from markovrl.envs.make import make_env

    ck = run_dir.path / "checkpoint"
    if not ck.is_dir():
        return []
    try:
        arrays, _ = load_checkpoint(ck)
    except CheckpointError:
        return []
    q = arrays.get("q")
    if q is None or q.ndim != 2:
        return []
    r = conf.get("run", {})
    try:
        env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
    except Exception:
        return []
    shape = grid_shape(env)
    if shape is None or shape[0] * shape[1] != q.shape[0]:
        return []
    out.mkdir(parents=True, exist_ok=True)
    acts = np.argmax(q, axis=1)
    v = q.max(axis=1)
    plots.value_heatmap(
        v, shape, acts, out / "values.png", title="max_a Q(s, a) and the greedy policy"
    )
    plots.q_table_heatmaps(q, shape, out=out / "q_table.png")
    return [out / "values.png", out / "q_table.png"]


def grid_shape(env: Any) -> tuple[int, int] | None:
    """``(rows, cols)`` of a grid environment (markovrl's grids, FrozenLake, CliffWalking)."""
    u = getattr(env, "unwrapped", env)
    layout = getattr(u, "layout", None)
    if layout is not None and hasattr(layout, "rows") and hasattr(layout, "cols"):
        return int(layout.rows), int(layout.cols)
    for rows_name, cols_name in (("n_rows", "n_cols"), ("nrow", "ncol"), ("rows", "cols")):
        rows, cols = getattr(u, rows_name, None), getattr(u, cols_name, None)
        if isinstance(rows, int | np.integer) and isinstance(cols, int | np.integer):
            return int(rows), int(cols)
    shape = getattr(u, "shape", None)
    if isinstance(shape, tuple) and len(shape) == 2:
        return int(shape[0]), int(shape[1])
    return None
