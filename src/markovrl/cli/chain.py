"""``markovrl chain``: load, check and analyse a Markov chain (text sections 1.1-1.2).

Reads a transition matrix from CSV or JSON, refuses it with one line naming every row
that does not sum to 1 (the text's own matrix among them), and prints the matrix, a
random walk written as the text writes one (``1 -> 2 -> 3``), ``P^n``, the stationary
distribution of each recurrent class and the classification of the states.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from markovrl.cli._common import print_json
from markovrl.errors import InvalidTransitionMatrix
from markovrl.markov import MarkovChain, _labels_arg

_SHOW_LIMIT = 12  # largest matrix printed in full


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "chain",
        help="check and analyse a Markov chain from a CSV or JSON file",
        description="Check a transition matrix (rows are 'from', columns are 'to'; every row "
        "sums to 1) and analyse the chain: random walks, P^n, stationary distributions, "
        "communicating classes. With no analysis flag, prints the matrix and the stationary "
        "distribution(s).",
    )
    p.add_argument("file", metavar="FILE", help="CSV (fractions like 1/3 allowed) or JSON file")
    p.add_argument(
        "--states",
        nargs="+",
        metavar="S",
        help="state labels, one per row (e.g. --states 1 2 3 or --states sun,rain)",
    )
    p.add_argument("--walk", type=int, metavar="STEPS", help="sample a random walk of STEPS steps")
    p.add_argument("--start", metavar="S", help="start state of the walk (default: the first)")
    p.add_argument("--seed", type=int, default=0, metavar="K", help="seed of the walk (default 0)")
    p.add_argument("--stationary", action="store_true", help="stationary distribution(s)")
    p.add_argument("--n-step", type=int, metavar="N", help="the n-step matrix P^N")
    p.add_argument("--classify", action="store_true", help="communicating classes, periods")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--plot", metavar="PNG", help="draw the state diagram to this file")
    p.set_defaults(func=run)


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _table(chain: MarkovChain, M: np.ndarray, title: str) -> str:
    labels = [str(s) for s in chain.states]
    cells = [[_fmt(float(v)) for v in row] for row in M]
    w = max(len(c) for c in [*labels, *(c for r in cells for c in r)])
    lw = max(len(s) for s in labels)
    lines = [title, " " * (lw + 3) + " ".join(s.rjust(w) for s in labels)]
    for lab, row in zip(labels, cells, strict=True):
        lines.append(f"{lab.rjust(lw)} | " + " ".join(c.rjust(w) for c in row))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    states = _labels_arg(args.states) if args.states else None
    try:
        chain = MarkovChain.from_file(args.file, states=states)
    except InvalidTransitionMatrix as exc:
        raise InvalidTransitionMatrix(f"{args.file}: {exc}") from None
    n = chain.n_states
    analyse = args.walk is not None or args.stationary or args.n_step is not None or args.classify
    stationary = args.stationary or not analyse
    result: dict[str, Any] = {
        "file": str(args.file),
        "n_states": n,
        "states": list(chain.states),
        "valid": True,
    }
    out: list[str] = []
    if n <= _SHOW_LIMIT:
        result["P"] = chain.dense()
        out.append(_table(chain, chain.dense(), f"P ({n} states; rows 'from', columns 'to'):"))
    else:
        nnz = chain.P.nnz if chain.is_sparse else int(np.count_nonzero(chain.P))
        out.append(f"P: {n} states, {nnz} non-zero transitions (every row sums to 1)")

    if args.walk is not None:
        start = chain.states[0] if args.start is None else chain.states[chain.index(args.start)]
        walk = chain.sample(start, args.walk, np.random.default_rng(args.seed))
        prob = chain.sequence_probability(walk)
        result["walk"] = {
            "start": start,
            "steps": args.walk,
            "seed": args.seed,
            "states": walk,
            "probability": prob,
        }
        out.append(
            f"\nrandom walk ({args.walk} steps from {start}, seed {args.seed}):\n  "
            + " -> ".join(str(s) for s in walk)
            + f"\n  probability given the start: {prob:.6g}"
        )

    if args.n_step is not None:
        Pn = chain.n_step(args.n_step)
        Pn_dense = Pn.toarray() if hasattr(Pn, "toarray") else np.asarray(Pn)
        if n <= _SHOW_LIMIT:
            result["n_step"] = {"n": args.n_step, "P": Pn_dense}
            out.append("\n" + _table(chain, Pn_dense, f"P^{args.n_step}:"))
        else:
            result["n_step"] = {"n": args.n_step, "nnz": int(np.count_nonzero(Pn_dense))}
            out.append(f"\nP^{args.n_step}: {result['n_step']['nnz']} non-zero entries")

    if stationary:
        dists = chain.stationary_distributions()
        rec = [c for c in chain.communicating_classes() if c.recurrent]
        result["stationary"] = [
            {"class": list(c.states), "pi": pi} for c, pi in zip(rec, dists, strict=True)
        ]
        head = "stationary distribution" + ("s, one per recurrent class" if len(dists) > 1 else "")
        out.append(f"\n{head} (pi P = pi):")
        for c, pi in zip(rec, dists, strict=True):
            if len(dists) > 1:
                out.append(f"  class {{{', '.join(str(s) for s in c.states)}}}:")
            shown = [i for i in c.indices][:_SHOW_LIMIT]
            out.append(
                "  "
                + "  ".join(f"pi({chain.states[i]}) = {pi[i]:.6g}" for i in shown)
                + ("  ..." if len(c.indices) > _SHOW_LIMIT else "")
            )

    if args.classify:
        info = chain.classification()
        result["classification"] = info
        out.append("\ncommunicating classes:")
        for c in chain.communicating_classes()[:_SHOW_LIMIT]:
            kind = "recurrent" if c.recurrent else "transient"
            if c.absorbing:
                kind = "absorbing"
            per = f"period {c.period}" if c.period else "no return"
            members = ", ".join(str(s) for s in c.states[:_SHOW_LIMIT])
            more = ", ..." if len(c.states) > _SHOW_LIMIT else ""
            out.append(f"  {{{members}{more}}}: {kind}, {per}")
        if len(chain.communicating_classes()) > _SHOW_LIMIT:
            out.append(f"  ... {len(chain.communicating_classes())} classes in all")
        out.append("  irreducible" if info["irreducible"] else "  not irreducible")

    if args.plot:
        from markovrl.plots import chain_diagram

        chain_diagram(chain, args.plot)
        result["plot"] = str(args.plot)
        out.append(f"\nstate diagram written to {args.plot}")

    if args.json:
        print_json(result)
    else:
        print("\n".join(out))
    return 0
