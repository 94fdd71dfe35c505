"""``markovrl report RUN...``: the per-seed table and the statistics a learning claim needs.

Each named run folder (a batch of seeds, ``markovrl train ... --seeds``, stands for its
seeds' runs) gives a row: seed, steps, the final and the best greedy evaluation. Below the
table, the IQM, mean and median of each score with 95% stratified bootstrap intervals
(Agarwal et al. 2021), for each algorithm's runs apart; ``--figure PATH`` also writes the
performance profile (the fraction of runs above each return tau) as a PNG. The work is
:mod:`markovrl.report`'s.
"""

from __future__ import annotations

import argparse
from typing import Any

from markovrl.cli._common import bounded_int, check_figure_file, print_json, seed_int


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
        "--figure",
        default=None,
        metavar="FILE",
        help="write the performance profile (.png, .svg or .pdf)",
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


def _runs(n: int) -> str:
    return f"{n} run" if n == 1 else f"{n} runs"


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from markovrl.report import by_algorithm, read_scores, summarize

    check_figure_file("--figure", args.figure)
    scores = read_scores(args.run_dirs)
    groups = by_algorithm(scores)
    stats = {a: summarize(g, reps=args.reps, seed=args.bootstrap_seed) for a, g in groups.items()}
    if args.figure is not None:
        _figure(groups, args.figure)
    if args.json:
        jsonable = {
            a: {
                w: None if v is None else {k: asdict(i) for k, i in v.items()}
                for w, v in st.items()
            }
            for a, st in stats.items()
        }
        one = next(iter(jsonable.values())) if len(jsonable) == 1 else {}
        print_json(
            {"runs": [asdict(s) for s in scores], **one, "by_algo": jsonable, "figure": args.figure}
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
    for algo, st in stats.items():
        runs = groups[algo]
        head = f"{algo}: " if len(stats) > 1 else ""
        envs = sorted({r.env for r in runs})
        pooled = (
            f"; raw returns of {len(envs)} environments, not normalised" if len(envs) > 1 else ""
        )
        if all(sum(r.env == e for r in runs) == 1 for e in envs):  # nothing to resample
            pooled += "; one run per environment, so each interval is a point: add seeds"
        for which, v in st.items():
            if v is None:
                missing = sum(s.score(which) is None for s in runs)  # type: ignore[arg-type]
                verb = "has" if missing == 1 else "have"
                print(
                    f"{head}{which}: {missing} of {_runs(len(runs))} {verb} no {which} evaluation"
                )
                continue
            parts = "; ".join(f"{k} {i}" for k, i in v.items())
            print(f"{head}{which} ({_runs(len(runs))}, 95% stratified bootstrap{pooled}): {parts}")
    if args.figure is not None:
        print(f"wrote {args.figure}")
    return 0


def _figure(groups: dict[str, Any], path: str) -> None:
    """The performance profile of each algorithm's final and best scores, on one tau axis."""
    from markovrl.plots import performance_profiles
    from markovrl.report import profiles, score_matrix
    from markovrl.stats import performance_profile

    every = [r for g in groups.values() for r in g]
    taus = profiles(every)["taus"]
    curves = {}
    for algo, runs in groups.items():
        for which in ("final", "best"):
            m = score_matrix(runs, which)  # type: ignore[arg-type]
            if m is not None:
                curves[which if len(groups) == 1 else f"{algo} {which}"] = performance_profile(
                    m, taus
                )
    envs = sorted({r.env for r in every})
    performance_profiles(taus, curves, path, title=", ".join(envs))
