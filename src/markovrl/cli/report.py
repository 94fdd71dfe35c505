"""``markovrl report RUN...``: the per-seed table and the statistics a learning claim needs.

Each named run folder (a batch of seeds, ``markovrl train ... --seeds``, stands for its
seeds' runs) gives a row: seed, steps, the final and the best greedy evaluation. Below the
table, the IQM, mean and median of each score with 95% stratified bootstrap intervals
(Agarwal et al. 2021); ``--figure PATH`` also writes the performance profile (the fraction
of runs above each return tau) as a PNG. The work is :mod:`markovrl.report`'s.
"""

from __future__ import annotations

import argparse
from typing import Any

from markovrl.cli._common import bounded_int, check_out_dir, print_json, seed_int


def register(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        help="per-seed table, IQM/mean/median with 95%% bootstrap intervals",
        description="Report runs over seeds: each run's final and best greedy evaluation, "
        "and the IQM, mean and median of each with 95% stratified bootstrap intervals "
        "(Agarwal et al. 2021). A batch of seeds (train --seeds) stands for its runs.",
    )
    p.add_argument("run_dirs", nargs="+", metavar="RUN", help="run folders or batches of seeds")
    p.add_argument(
        "--figure", default=None, metavar="PATH", help="write the performance profile (PNG)"
    )
    p.add_argument(
        "--reps",
        type=bounded_int(1, 1_000_000),
        default=10_000,
        help="bootstrap resamples (default: 10000)",
    )
    p.add_argument(
        "--bootstrap-seed", type=seed_int, default=0, help="seed of the resampling (default: 0)"
    )
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=run)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from markovrl.report import profiles, read_scores, summarize

    if args.figure is not None:
        check_out_dir(args.figure, "--figure")
    scores = read_scores(args.run_dirs)
    stats = summarize(scores, reps=args.reps, seed=args.bootstrap_seed)
    if args.figure is not None:
        from markovrl.plots import performance_profiles

        prof = profiles(scores)
        curves = {k: v for k, v in prof.items() if k != "taus"}
        envs = sorted({s.env for s in scores})
        performance_profiles(prof["taus"], curves, args.figure, title=", ".join(envs))
    if args.json:
        print_json(
            {
                "runs": [asdict(s) for s in scores],
                **{
                    w: None if v is None else {k: asdict(i) for k, i in v.items()}
                    for w, v in stats.items()
                },
                "figure": args.figure,
            }
        )
        return 0
    width = max(len(s.run_dir) for s in scores)
    print(f"{'run':<{width}}  {'seed':>6}  {'steps':>9}  {'final':>8}  {'best':>8}")
    for s in scores:
        note = "  (interrupted)" if s.interrupted else ""
        seed = "-" if s.seed is None else str(s.seed)
        steps = "-" if s.steps is None else str(s.steps)
        print(
            f"{s.run_dir:<{width}}  {seed:>6}  {steps:>9}  {_fmt(s.final):>8}  "
            f"{_fmt(s.best):>8}{note}"
        )
    for which, v in stats.items():
        if v is None:
            missing = sum(s.score(which) is None for s in scores)  # type: ignore[arg-type]
            print(f"{which}: {missing} of {len(scores)} runs have no {which} evaluation")
            continue
        parts = "; ".join(f"{k} {i}" for k, i in v.items())
        print(f"{which} ({len(scores)} runs, 95% stratified bootstrap): {parts}")
    if args.figure is not None:
        print(f"wrote {args.figure}")
    return 0
