"""``markovrl sweep SWEEP.toml``: many seeds and settings of one algorithm, ranked with intervals.

Each trial is an ordinary run directory under ``<sweep_dir>/trials/``; the sweep's state
lives in ``<sweep_dir>/sweep.json`` (rewritten after every trial), the ranked results in
``results.json`` and ``sweep.png``. ``--backend local`` (default) runs a process pool on
this machine, ``--backend ray`` Ray tasks (``--address auto|HOST:PORT`` joins a cluster).
``--resume DIR`` carries on an interrupted sweep without rerunning finished trials. The
work itself is :mod:`markovrl.sweep`'s and :mod:`markovrl.distributed`'s.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import re
import sys
import time
from pathlib import Path
from typing import Any

from markovrl.cli._common import bounded_int, check_out_dir, print_json
from markovrl.errors import ConfigError
from markovrl.runs import atomic_write_json, progress


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sweep",
        help="grid or random search times seeds, on a process pool or Ray",
        description="Run a sweep file's trials (configurations x seeds), each into its own run "
        "directory, and rank the configurations by the mean final greedy return with a 95% "
        "t-interval over seeds. A configuration's seeds of dqn, a2c or ppo (on an MLP) train "
        "side by side as one task, as `markovrl train --seeds` does. See "
        "examples/sweep_gridmaze.toml and docs/scaling.md.",
    )
    p.add_argument("sweep_file", nargs="?", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where trials run (default: local)",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="auto|HOST:PORT",
        help="join this Ray cluster (with --backend ray); without it Ray starts locally",
    )
    p.add_argument(
        "--workers",
        type=bounded_int(1, 4096),
        default=None,
        help="trials at once (default: one per CPU)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="sweep directory to write")
    p.add_argument(
        "--resume", default=None, metavar="DIR", help="carry on the sweep in this directory"
    )
    p.add_argument(
        "--max-trials",
        type=bounded_int(0),
        default=None,
        metavar="N",
        help="start at most N trials now (the rest stay pending for --resume)",
    )
    p.add_argument(
        "--separate-seeds",
        action="store_true",
        help="one task per seed, even where the algorithm (dqn, a2c, ppo) batches a "
        "configuration's seeds into one task",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write sweep.png")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "sweep"


def _fresh_dir(name: str, base: str = "sweeps") -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    root = Path(base) / f"{_slug(name)}-{stamp}"
    path, k = root, 1
    while path.exists():
        k += 1
        path = root.with_name(f"{root.name}-{k}")
    return path


def run(args: argparse.Namespace) -> int:
    from markovrl import sweep as sw
    from markovrl.distributed import make_backend

    if args.resume and args.sweep_file:
        raise ConfigError("give a sweep file or --resume DIR, not both")
    if args.resume:
        if args.out:
            raise ConfigError("--resume DIR continues in DIR; drop --out")
        state = sw.load_state(args.resume)
        sw.validate(state.spec, state.trials)
    else:
        if not args.sweep_file:
            raise ConfigError("name a sweep file: markovrl sweep SWEEP.toml (or --resume DIR)")
        check_out_dir(args.out)
        spec = sw.load_sweep(args.sweep_file)
        sw.validate(spec)
        out = Path(args.out) if args.out else _fresh_dir(spec.name)
        sw.check_new_dir(out)
    backend = make_backend(args.backend, args.workers, args.address)
    if not args.resume:
        state = sw.create_state(spec, out)
    todo = sum(t["status"] != "done" for t in state.trials)
    t0 = time.perf_counter()
    err = sys.stderr

    with progress(todo, "trials", enabled=not args.quiet) as bar:

        def on_event(kind: str, rec: dict[str, Any]) -> None:
            if kind == "done":
                bar.advance(1, info=rec["id"])
            elif kind == "retry":
                print(f"trial {rec['id']} failed ({rec['error']}); retrying", file=err)
            elif kind == "failed":
                bar.advance(1, info=rec["id"])
                print(
                    f"trial {rec['id']} failed after {rec['attempts']} attempts: {rec['error']}",
                    file=err,
                )

        try:
            with backend:
                sw.execute(
                    state,
                    backend,
                    max_trials=args.max_trials,
                    on_event=on_event,
                    batch_seeds=not args.separate_seeds,
                )
        except KeyboardInterrupt:
            c = state.counts()
            print(
                f"interrupted: {c['done']} of {c['total']} trials done; carry on with: "
                f"markovrl sweep --resume {state.directory}",
                file=err,
            )
            return 130
    seconds = time.perf_counter() - t0
    rows = sw.aggregate(state)
    result = sw.summarize(state, rows)
    result.update(backend=backend.name, workers=backend.workers, seconds=seconds)
    if not args.no_plot and any(r["mean"] is not None for r in rows):
        plot = sw.plot_sweep(
            rows, state.directory / "sweep.png", title=f"{state.spec.algo} on {state.spec.env}"
        )
        result["plot"] = str(plot)
    atomic_write_json(state.directory / "results.json", result)
    if args.json:
        print_json(result)
    else:
        report(result)
    c = state.counts()
    if c["pending"]:
        print(
            f"{c['pending']} trials pending; carry on with: markovrl sweep --resume "
            f"{state.directory}",
            file=err,
        )
    return 1 if c["failed"] else 0


def _num(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"


def report(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    c = result["trials"]
    table = Table(
        title=f"{result['algo']} on {result['env']}: final greedy return over seeds",
        caption=f"{c['done']}/{c['total']} trials done, {c['failed']} failed, "
        f"{result['seconds']:.1f} s on {result['backend']} x{result['workers']}",
    )
    for col, just in (
        ("rank", "right"),
        ("config", "left"),
        ("settings", "left"),
        ("seeds", "right"),
        ("mean", "right"),
        ("95% interval", "right"),
        ("success", "right"),
    ):
        table.add_column(col, justify=just)  # type: ignore[arg-type]
    for r in result["configs"]:
        ci = f"[{_num(r['ci_low'])}, {_num(r['ci_high'])}]" if r["ci_low"] is not None else "-"
        table.add_row(
            str(r["rank"]),
            r["config_id"],
            r["label"],
            str(r["n"]),
            _num(r["mean"]),
            ci,
            _num(r["success_rate"]),
        )
    Console().print(table)
    print(f"sweep directory: {result['sweep_dir']}")
    if result.get("plot"):
        print(f"plot: {result['plot']}")
    for f in result["failed"]:
        print(f"failed: {f['id']}: {f['error']}")
