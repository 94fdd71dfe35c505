"""``markovrl demo``: a short tour of the text's ladder, each rung a real command.

Markov chain (1.2: the text's matrix refused, a corrected one walked and solved), the
maze solved by value iteration (2.3), the text's Q-learning numbers (4.3), Q-learning
trained on the maze and evaluated (4), DQN trained on CartPole with its delivered (best)
policy evaluated (5) and the taxonomy (3.4). Files go to a temporary folder (or
``--out DIR``: a new or empty folder, or with ``--force`` an earlier tour's, which
``demo.json`` marks; a folder holding anything else is never written into).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from markovrl.cli.helptext import plain_text
from markovrl.engine import check_new_out
from markovrl.runs import atomic_write_json, make_folder

#: the file that marks a folder as a tour's (``--force`` may replace such a folder)
MARKER = "demo.json"

#: the exit status of an interrupted command, and so of an interrupted tour
INTERRUPTED = 130

TEXT_MATRIX = "1/4,1/2,1/4\n1/3,0,2/3\n1/4,0,1/2\n"
CORRECTED = "1/4,1/2,1/4\n1/3,0,2/3\n1/2,0,1/2\n"


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo", help="a short tour: chain, DP, Q-learning, DQN", description=plain_text(__doc__)
    )
    p.add_argument("--out", default=None, metavar="DIR", help="keep the tour's files here")
    p.add_argument(
        "--force", action="store_true", help="replace the earlier tour kept in --out DIR"
    )
    p.add_argument(
        "--dqn-steps",
        type=int,
        default=50_000,
        help="steps of the DQN run, 0 skips it (default: 50000)",
    )
    p.set_defaults(func=run)


def _step(title: str, argv: list[str]) -> int:
    from markovrl.cli import main

    print(f"\n\033[1m== {title}\033[0m" if sys.stdout.isatty() else f"\n== {title}")
    print("$ markovrl " + " ".join(argv), flush=True)
    t0 = time.perf_counter()
    rc = main(argv)
    print(f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return rc


def run(args: argparse.Namespace) -> int:
    keep = args.out is not None
    if keep:  # before anything is written: a user's folder is never written into
        check_new_out(args.out, force=args.force, marker=MARKER, what="demo", resumable=False)
        if Path(args.out).is_dir() and any(Path(args.out).iterdir()):
            shutil.rmtree(args.out)
    root = Path(args.out) if keep else Path(tempfile.mkdtemp(prefix="markovrl-demo-"))
    make_folder(root, "demo folder")
    atomic_write_json(root / MARKER, {"command": "demo", "steps": []})  # first: a tour's now
    (root / "text_chain.csv").write_text(TEXT_MATRIX)
    (root / "corrected_chain.csv").write_text(CORRECTED)
    steps: list[tuple[str, list[str], int]] = [
        (
            "1.2  The text's transition matrix: its third row sums to 3/4, so it is refused",
            ["chain", str(root / "text_chain.csv"), "--states", "1", "2", "3"],
            2,
        ),
        (
            "1.2  A corrected matrix: a random walk and the stationary distribution",
            [
                "chain",
                str(root / "corrected_chain.csv"),
                "--states",
                "1",
                "2",
                "3",
                "--walk",
                "10",
                "--start",
                "1",
                "--seed",
                "0",
                "--stationary",
            ],
            0,
        ),
        (
            "2.3  Value iteration on the text's 5x5 maze (gamma 0.9)",
            ["solve", "markovrl/GridMaze-v0", "--gamma", "0.9", "--quiet"],
            0,
        ),
        ("4.3  The text's worked Q-learning example, step by step", ["walkthrough"], 0),
        (
            "4    Tabular Q-learning on the maze, then its greedy policy",
            [
                "train",
                "q-learning",
                "--env",
                "markovrl/GridMaze-v0",
                "--episodes",
                "3000",
                "--seed",
                "0",
                "--quiet",
                "--out",
                str(root / "q-learning"),
            ],
            0,
        ),
        ("4    Evaluating the learned greedy policy", ["eval", str(root / "q-learning")], 0),
    ]
    if args.dqn_steps > 0:
        steps.append(
            (
                f"5    DQN on CartPole-v1 (preset cartpole), {args.dqn_steps} steps",
                [
                    "train",
                    "dqn",
                    "--preset",
                    "cartpole",
                    "--steps",
                    str(args.dqn_steps),
                    "--seed",
                    "0",
                    "--quiet",
                    "--out",
                    str(root / "dqn"),
                ],
                0,
            )
        )
        steps.append(
            ("5    Evaluating DQN's delivered policy (best/)", ["eval", str(root / "dqn")], 0)
        )
    steps.append(("3.4  Where each algorithm sits in the text's taxonomy", ["algorithms"], 0))
    failures = 0
    record = []
    interrupted = False
    for title, argv, expected in steps:
        rc = _step(title, argv)
        record.append({"title": title, "argv": argv, "status": rc, "expected": expected})
        if rc == INTERRUPTED:  # Ctrl-C (or SIGTERM) ends the tour, not just its step
            interrupted = True
            break
        if rc != expected:
            failures += 1
            print(f"(unexpected exit status {rc}; expected {expected})")
    atomic_write_json(
        root / MARKER, {"command": "demo", "steps": record, "interrupted": interrupted}
    )
    if interrupted:
        print(f"\nThe tour was interrupted at: {record[-1]['title']}", flush=True)
        if not keep:
            shutil.rmtree(root, ignore_errors=True)
        return INTERRUPTED
    print(f"\nThe tour's files are in {root}" if keep else "")
    if not keep:
        shutil.rmtree(root, ignore_errors=True)
    return 1 if failures else 0
