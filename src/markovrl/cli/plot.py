"""``markovrl plot RUN_DIR [RUN_DIR ...]``: learning curves, diagnostics, values and Q-tables.

Works on the run directory of any algorithm (tabular, DQN, A2C, PPO) and on a sweep
directory (its trials). Runs of the same algorithm, environment and settings (several
seeds) are drawn as one mean line with a 95% band; runs that differ are labelled by the
settings that differ. Three kinds of figure are written:

- ``learning_curve.png``: the return (the evaluation return when the run logged one,
  else the training return) against environment steps;
- ``metrics.png``: one panel per other logged quantity (``||Q - Q*||`` and the greedy
  gap where the exact model is known, the loss, epsilon, steps per second, ...);
- for a tabular run on a grid: ``values.png`` (``max_a Q(s, a)`` as a heat map, the greedy
  action as an arrow, bombs ``B``, goals ``G`` and the start ``S`` marked) and
  ``q_table.png`` (one heat map per action, as the text's section 4.3 tables);
- for a ``markovrl solve --out`` run: ``planning.png``, the residual per sweep (log
  scale) beside ``V`` and the greedy policy (text section 2.3).

A folder that is not a run directory, or a run with no metrics yet, is refused in one
line; a half-written ``metrics.csv`` (a run still going, or one killed) still plots what
it has.
"""

from __future__ import annotations

import argparse
import difflib
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.cli._common import bounded_int
from markovrl.cli.helptext import plain_text
from markovrl.errors import CheckpointError
from markovrl.runs import Run, each_once, make_folder, read_metrics

#: Return columns, best first: an evaluation of the greedy policy beats training returns
#: (the names of :data:`markovrl.runs.VOCABULARY`, then those of older runs).
RETURNS = (
    "eval/mean_return",
    "train/episode_return",
    "train/episode_return_100",
    "eval_mean_return",
    "eval_return",
    "episode_return",
    "mean_return",
    "mean_return_100",
    "return",
)
#: Other columns worth a panel, in the order they are drawn.
DIAGNOSTICS = (
    *RETURNS,
    "truth/q_error_inf",
    "truth/greedy_gap",
    "truth/v_greedy_s0",
    "train/loss",
    "train/value_loss",
    "train/policy_loss",
    "train/mean_q",
    "train/epsilon",
    "train/episode_length",
    "train/entropy",
    "train/approx_kl",
    "train/clip_fraction",
    "train/explained_variance",
    "time/steps_per_second",
    "q_error_inf",
    "greedy_gap",
    "v_greedy_s0",
    "loss",
    "value_loss",
    "policy_loss",
    "mean_q",
    "epsilon",
    "mean_length",
    "episode_length",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "steps_per_second",
)
#: Counters and settings that make poor panels.
SKIP = {
    "step",
    "train/episodes",
    "train/n_updates",
    "train/gradient_steps",
    "train/clip_range",
    "train/learning_rate",
    "truth/v_star_s0",
    "eval/std_return",
    "episode",
    "episodes",
    "n_updates",
    "updates",
    "gradient_steps",
    "v_star_s0",
    "eval_std_return",
    "clip_range",
    "learning_rate",
}
#: Panels drawn on a log scale (when their values span more than a decade).
LOG_SCALE = tuple(
    f"{p}{m}"
    for m in ("q_error_inf", "greedy_gap", "loss", "value_loss")
    for p in ("truth/" if m in ("q_error_inf", "greedy_gap") else "train/", "")
)
MAX_PANELS = 9


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help="draw a run's figures (learning curve, metrics, values, Q-table)",
        description=plain_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run or sweep directories")
    p.add_argument(
        "--out", default=None, metavar="DIR", help="folder for the PNGs (default RUN_DIR/figures)"
    )
    p.add_argument(
        "--metric",
        default=None,
        help="column of metrics.csv for the learning curve (train/epsilon, or epsilon alone "
        "where one column has that name)",
    )
    p.add_argument(
        "--smooth",
        type=bounded_int(1),
        default=1,
        help="moving-average window, in logged rows (default: 1, none)",
    )
    p.set_defaults(func=run)


def _numeric(rows: list[dict[str, Any]], col: str) -> bool:
    return any(isinstance(r.get(col), float) and math.isfinite(r[col]) for r in rows)


def pick_metric(rows: list[dict[str, Any]], wanted: str | None, where: str) -> str:
    """The column the learning curve draws: ``wanted``, else the best return column there is."""
    cols = [k for k in rows[0] if k != "step"]
    if wanted is not None:
        if wanted in cols:
            return wanted
        # a tag named without its group (epsilon for train/epsilon), when only one has it
        short = [c for c in cols if c.rpartition("/")[2] == wanted]
        if len(short) == 1:
            return short[0]
        close = short or difflib.get_close_matches(
            wanted, cols + [c.rpartition("/")[2] for c in cols], n=3, cutoff=0.6
        )
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise CheckpointError(
            f"{where}/metrics.csv has no column {wanted!r}{hint}; it has {', '.join(cols)}"
        )
    for name in RETURNS:
        if name in cols and _numeric(rows, name):
            return name
    numeric = [c for c in cols if _numeric(rows, c)]
    if not numeric:
        raise CheckpointError(f"{where}/metrics.csv has no numeric column to plot")
    return numeric[0]


def expand(paths: list[str]) -> list[Path]:
    """Run directories named by ``paths``, each once (:func:`markovrl.runs.each_once`): a
    sweep directory stands for its trials, a batch of seeds (``train --seeds``) for its
    seeds' runs."""
    from markovrl.batch_runs import is_batch, seed_dirs

    found: list[Path] = []
    for d in paths:
        path = Path(d)
        if not path.is_dir():
            raise CheckpointError(f"{d} is not a folder")
        trials = path / "trials"
        if is_batch(path):
            found.extend(seed_dirs(path))
        elif (path / "sweep.json").exists() and trials.is_dir():
            kids = sorted(p for p in trials.iterdir() if (p / "config.toml").exists())
            if not kids:
                raise CheckpointError(f"{d} is a sweep with no trial run directories yet")
            found.extend(kids)
        else:
            found.append(path)
    return each_once(found)


def _column(rows: list[dict[str, Any]], col: str) -> tuple[np.ndarray, np.ndarray]:
    x = np.array([float(r["step"]) for r in rows])
    y = np.array([r[col] if isinstance(r.get(col), float) else math.nan for r in rows])
    return x, y


def _labels(confs: list[dict[str, Any]]) -> list[str]:
    """``algo on env``, plus the settings (seed aside) that differ between runs of that pair."""
    base = [
        f"{c.get('run', {}).get('algo', '?')} on {c.get('run', {}).get('env', '?')}" for c in confs
    ]
    agents = [{k: v for k, v in c.get("agent", {}).items() if k != "seed"} for c in confs]
    out = []
    for b, a in zip(base, agents, strict=True):
        peers = [p for pb, p in zip(base, agents, strict=True) if pb == b]
        keys = sorted({k for p in peers for k in p})
        differ = [k for k in keys if len({repr(p.get(k)) for p in peers}) > 1]
        extra = ", ".join(f"{k}={a.get(k)}" for k in differ)
        out.append(f"{b} ({extra})" if extra else b)
    return out


def run(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else Path(args.run_dirs[0]) / "figures"
    for path in draw(list(args.run_dirs), out, metric=args.metric, smooth=args.smooth):
        print(f"wrote {path}")
    return 0


def draw(
    run_dirs: list[str], out: Path, metric: str | None = None, smooth: int = 1
) -> dict[Path, Any]:
    """Write the figures of ``run_dirs`` into ``out``; return each PNG's path with its figure."""
    from markovrl import plots

    loaded: list[tuple[Run, dict[str, Any], list[dict[str, Any]]]] = []  # run, config, rows
    for path in expand(run_dirs):
        run_dir = Run.open(path)
        conf = run_dir.read_config()
        if not (Path(path) / "metrics.csv").exists():
            if conf.get("command") == "solve":  # exact policy evaluation has no sweeps
                loaded.append((run_dir, conf, []))
                continue
            raise CheckpointError(f"{path} has no metrics yet (no metrics.csv)")
        rows = read_metrics(path)  # a file that is not CSV text is an error naming it
        if not rows and conf.get("command") != "solve":
            raise CheckpointError(f"{path} has no metrics yet (metrics.csv has no complete row)")
        loaded.append((run_dir, conf, rows))
    figs: dict[Path, Any] = {}
    planned = [x for x in loaded if x[1].get("command") == "solve"]
    loaded = [x for x in loaded if x[1].get("command") != "solve"]
    make_folder(out, "figures folder")
    for run_dir, conf, rows in planned:
        name = "planning.png" if len(planned) == 1 else f"planning-{run_dir.path.name}.png"
        figs.update(_planning_figure(run_dir, conf, rows, out / name))
    if not loaded:
        return figs
    labels = _labels([c for _, c, _ in loaded])

    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    panels: dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]] = defaultdict(
        lambda: defaultdict(list)
    )
    metrics_used: set[str] = set()
    for (run_dir, _, rows), label in zip(loaded, labels, strict=True):
        chosen = pick_metric(rows, metric, str(run_dir.path))
        metrics_used.add(chosen)
        curves[label].append(_column(rows, chosen))
        for col in _panel_columns(rows, chosen):
            panels[col][label].append(_column(rows, col))

    ylabel = metrics_used.pop() if len(metrics_used) == 1 else "return"
    figs[out / "learning_curve.png"] = plots.learning_curves(
        curves, out / "learning_curve.png", ylabel=ylabel, smooth=smooth
    )
    if panels:
        order = [c for c in DIAGNOSTICS if c in panels] + sorted(
            c for c in panels if c not in DIAGNOSTICS
        )
        figs[out / "metrics.png"] = plots.metric_panels(
            {c: panels[c] for c in order[:MAX_PANELS]}, out / "metrics.png", log_scale=LOG_SCALE
        )
    for run_dir, conf, _rows in loaded:
        figs.update(
            _grid_figures(run_dir, conf, out if len(loaded) == 1 else out / run_dir.path.name)
        )
    return figs


def _panel_columns(rows: list[dict[str, Any]], metric: str) -> list[str]:
    cols = [k for k in rows[0] if k not in SKIP and k != metric]
    return [c for c in cols if _numeric(rows, c)]


def _planning_figure(
    run_dir: Run, conf: dict[str, Any], rows: list[dict[str, Any]], out: Path
) -> dict[Path, Any]:
    """A ``markovrl solve --out`` run: the residual per sweep beside V and the greedy policy."""
    from markovrl import plots
    from markovrl.checkpoint import load_checkpoint
    from markovrl.envs.make import make_env, parse_env_kwargs

    try:
        arrays, _ = load_checkpoint(run_dir.path / "checkpoint")
    except CheckpointError:
        raise CheckpointError(f"{run_dir.path} has no checkpoint with V yet") from None
    v = np.asarray(arrays["V"], dtype=float)
    env_id = str(conf.get("env_id", ""))
    kwargs = conf.get("env_kwargs") or {}
    env = make_env(env_id, **(parse_env_kwargs(kwargs) if isinstance(kwargs, str) else kwargs))
    shape = grid_shape(env)
    if shape is not None and shape[0] * shape[1] != v.size:
        shape = None
    greedy = conf.get("method") != "evaluate-uniform" and "actions" in arrays
    acts = np.asarray(arrays["actions"]).astype(int) if greedy else None
    # arrows are markovrl's action order (0 up, 1 down, 2 left, 3 right): only its grids
    ours = getattr(getattr(env, "unwrapped", env), "layout", None) is not None
    labels = grid_labels(env, acts if acts is not None else np.zeros(v.size, int))
    if labels is not None and acts is None:
        start = int(env.unwrapped.layout.start)
        labels[start] = f"S\n{v[start]:.3g}"
    res = [float(r["change"]) for r in rows if isinstance(r.get("change"), float)]
    gamma, tol = float(conf.get("gamma", 0.0)), float(conf.get("tol", 0.0))
    threshold = tol * (1 - gamma) / (2 * gamma) if 0 < gamma < 1 and tol > 0 else None
    title = f"{conf.get('method', 'planning')} on {env_id} (gamma {gamma:g})"
    if not res and shape is not None:  # exact evaluation: no sweeps to draw, only V
        what = "the uniform random policy" if acts is None else "the greedy policy"
        fig = plots.value_heatmap(
            v, shape, acts if ours else None, out, f"V(s) of {what}\n{title}", labels
        )
        return {out: fig}
    fig = plots.residual_and_values(
        res,
        v,
        shape,
        acts if ours else None,
        None,
        threshold=threshold if res else None,
        labels=labels if ours else None,
    )
    fig.suptitle(title, fontsize=10)
    from markovrl.plots import save_figure

    save_figure(fig, out)
    return {out: fig}


def grid_labels(env: Any, actions: np.ndarray) -> dict[int, str] | None:
    """Cell marks of a markovrl grid: ``B`` bombs, ``G`` goals, ``#`` walls, ``S`` + its arrow."""
    from markovrl.plots import ARROWS_8

    layout = getattr(getattr(env, "unwrapped", env), "layout", None)
    if layout is None or not hasattr(layout, "bombs"):
        return None
    marks: dict[int, str] = {}
    for name, mark in (("walls", "#"), ("bombs", "B"), ("goals", "G")):
        for s in np.asarray(getattr(layout, name, [])).ravel():
            marks[int(s)] = mark
    start = getattr(layout, "start", None)
    if start is not None and int(start) not in marks:
        marks[int(start)] = "S" + ARROWS_8[int(actions[int(start)])]
    return marks


def _grid_figures(run_dir: Run, conf: dict[str, Any], out: Path) -> dict[Path, Any]:
    """V heat map and Q-table panels for a run whose checkpoint holds a Q-table of a grid env."""
    from markovrl import plots
    from markovrl.checkpoint import load_checkpoint
    from markovrl.envs.make import make_env

    ck = run_dir.path / "checkpoint"
    if not ck.is_dir():
        return {}
    try:
        arrays, _ = load_checkpoint(ck)
    except CheckpointError:
        return {}
    q = arrays.get("q")
    if q is None or q.ndim != 2:
        return {}
    r = conf.get("run", {})
    try:
        env = make_env(r["env"], **dict(r.get("env_kwargs", {})))
    except Exception:
        return {}
    shape = grid_shape(env)
    if shape is None or shape[0] * shape[1] != q.shape[0]:
        return {}
    make_folder(out, "figures folder")
    acts = np.argmax(q, axis=1)
    v = q.max(axis=1)
    marks = grid_labels(env, acts)
    terminal_marks = {k: m for k, m in (marks or {}).items() if m in ("B", "G", "#")}
    return {
        out / "values.png": plots.value_heatmap(
            v,
            shape,
            acts,
            out / "values.png",
            title="max_a Q(s, a) and the greedy policy",
            labels=marks,
        ),
        out / "q_table.png": plots.q_table_heatmaps(
            q, shape, out=out / "q_table.png", labels=terminal_marks
        ),
    }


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
