"""``markovrl chain``: load, check and analyse a Markov chain (text sections 1.1-1.2).

Reads a transition matrix from CSV or JSON (untrusted data: :mod:`markovrl.chainfile`
bounds what a file may hold), refuses it with one line naming every row that does not
sum to 1 (the text's own matrix among them), and prints the matrix, a random walk written
as the text writes one (``1 -> 2 -> 3``), ``P^n``, the stationary distribution of each
recurrent class, the classification of the states (periods, cyclic classes), the
fundamental matrices, first passage and hitting. With ``--generator`` the file is a
continuous-time chain's generator ``Q`` (:mod:`markovrl.ctmc`). Flag values that cannot
work (a walk too long to print, a directory as ``--plot``) are refused before any work.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.chainfile import parse_labels
from markovrl.cli._common import check_figure_file, print_json
from markovrl.ctmc import ContinuousTimeMarkovChain
from markovrl.errors import ValidationError
from markovrl.markov import DENSE_RESULT_LIMIT, MarkovChain

_SHOW_LIMIT = 12  # largest matrix printed in full
MAX_WALK = 1_000_000
"""The longest walk ``--walk`` prints (one state per step)."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "chain",
        help="check and analyse a Markov chain from a CSV or JSON file",
        description="Check a transition matrix (rows are 'from', columns are 'to'; every row "
        "sums to 1) and analyse the chain: random walks, P^n, stationary distributions, "
        "communicating and cyclic classes, fundamental matrices, first passage and hitting. "
        "With --generator the file is a continuous-time chain's generator Q (rows sum to 0). "
        "With no analysis flag, prints the matrix and the stationary distribution(s).",
    )
    p.add_argument(
        "file",
        metavar="FILE",
        help="CSV (fractions like 1/3 allowed; the states named by a first line of labels, "
        "or by the first column too, as pandas' to_csv writes a table) or JSON file",
    )
    p.add_argument(
        "--states",
        nargs="+",
        metavar="S",
        help="state labels, one per row (e.g. --states 1 2 3 or --states sun,rain; "
        "default: the file's labels, else 0..n-1)",
    )
    p.add_argument(
        "--walk",
        type=int,
        metavar="STEPS",
        help=f"sample a random walk of STEPS steps (at most {MAX_WALK}; default: no walk)",
    )
    p.add_argument("--start", metavar="S", help="start state of the walk (default: the first)")
    p.add_argument("--seed", type=int, default=0, metavar="K", help="seed of the walk (default: 0)")
    p.add_argument("--stationary", action="store_true", help="stationary distribution(s)")
    p.add_argument("--n-step", type=int, metavar="N", help="the n-step matrix P^N (default: none)")
    p.add_argument(
        "--classify", action="store_true", help="communicating classes, periods, cyclic classes"
    )
    p.add_argument(
        "--fundamental",
        action="store_true",
        help="fundamental matrix: N = (I - Q)^-1 over the transient states, with the expected "
        "time to absorption N 1 and the absorption probabilities; for an irreducible chain "
        "Z = (I - P + 1 pi)^-1",
    )
    p.add_argument(
        "--first-passage",
        action="store_true",
        help="mean first passage times m_ij (0 on the diagonal) and mean recurrence times",
    )
    p.add_argument(
        "--hitting",
        nargs="+",
        metavar="S",
        help="probability of ever reaching the states S, and the expected time to, from "
        "every state (default: none)",
    )
    p.add_argument(
        "--generator",
        action="store_true",
        help="FILE holds the generator Q of a continuous-time chain (off-diagonal rates >= 0, "
        "rows sum to 0; a JSON object's key 'Q'); prints Q, its stationary distribution and "
        "its embedded jump chain",
    )
    p.add_argument(
        "--time",
        type=float,
        metavar="T",
        help="with --generator: the transition matrix P(T) = expm(Q T) (default: none)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print the result as one JSON object (an infinite time or count is null)",
    )
    p.add_argument(
        "--plot",
        metavar="FILE",
        help="draw the state diagram to this .png, .svg or .pdf file (default: no plot)",
    )
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    """Refuse impossible flag values before any file is read or anything is allocated."""
    if args.walk is not None and not 0 <= args.walk <= MAX_WALK:
        raise ValidationError(
            f"--walk {args.walk}: a walk has 0 to {MAX_WALK} steps (it is printed state by state)"
        )
    if args.seed < 0:
        raise ValidationError(f"--seed {args.seed}: a seed is an integer >= 0")
    if args.n_step is not None and args.n_step < 0:
        raise ValidationError(f"--n-step {args.n_step}: n is an integer >= 0")
    if args.time is not None:
        if not args.generator:
            raise ValidationError("--time T needs --generator (P(T) = expm(Q T))")
        if not (math.isfinite(args.time) and args.time >= 0):
            raise ValidationError(f"--time {args.time}: a time is a finite number >= 0")
    if args.generator:
        used = [
            flag
            for flag, on in (
                ("--walk", args.walk is not None),
                ("--n-step", args.n_step is not None),
                ("--fundamental", args.fundamental),
                ("--first-passage", args.first_passage),
                ("--hitting", args.hitting is not None),
                ("--plot", args.plot is not None),
            )
            if on
        ]
        if used:
            raise ValidationError(
                f"{used[0]} applies to a discrete-time chain, not to a generator (--generator)"
            )
    if args.plot is not None:
        check_figure_file("--plot", args.plot)
        target = Path(args.plot)
        if not target.parent.is_dir():
            raise ValidationError(f"--plot {args.plot}: no such directory {target.parent}")


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _table(labels: Any, M: np.ndarray, title: str, row_labels: Any = None) -> str:
    cols = [str(s) for s in labels]
    rows = cols if row_labels is None else [str(s) for s in row_labels]
    cells = [[_fmt(float(v)) for v in row] for row in M]
    w = max(len(c) for c in [*cols, *(c for r in cells for c in r)])
    lw = max(len(s) for s in rows)
    lines = [title, " " * (lw + 3) + " ".join(s.rjust(w) for s in cols)]
    for lab, row in zip(rows, cells, strict=True):
        lines.append(f"{lab.rjust(lw)} | " + " ".join(c.rjust(w) for c in row))
    return "\n".join(lines)


def _values(labels: Any, v: np.ndarray, name: str) -> str:
    shown = [f"{name}({s}) = {float(x):.6g}" for s, x in zip(labels, v, strict=True)]
    more = "  ..." if len(shown) > _SHOW_LIMIT else ""
    return "  " + "  ".join(shown[:_SHOW_LIMIT]) + more


def _matrix_or_size(
    result: dict[str, Any], key: str, labels: Any, M: np.ndarray, title: str, row_labels: Any = None
) -> str:
    result[key] = M
    if max(M.shape) <= _SHOW_LIMIT:
        return "\n" + _table(labels, M, title, row_labels)
    return f"\n{title} a {M.shape[0]} x {M.shape[1]} matrix (shown with --json)"


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    states = parse_labels(args.states) if args.states else None
    if args.generator:
        return _run_generator(args, states)
    chain = MarkovChain.from_file(args.file, states=states)
    n = chain.n_states
    analyse = (
        args.walk is not None
        or args.stationary
        or args.n_step is not None
        or args.classify
        or args.fundamental
        or args.first_passage
        or args.hitting is not None
    )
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
        out.append(
            _table(chain.states, chain.dense(), f"P ({n} states; rows 'from', columns 'to'):")
        )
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
            out.append("\n" + _table(chain.states, Pn_dense, f"P^{args.n_step}:"))
        else:
            result["n_step"] = {"n": args.n_step, "nnz": int(np.count_nonzero(Pn_dense))}
            out.append(f"\nP^{args.n_step}: {result['n_step']['nnz']} non-zero entries")

    if stationary:
        _stationary(chain, chain.stationary_distributions(), result, out)

    if args.classify:
        _classify(chain, result, out)

    if args.fundamental:
        _fundamental(chain, result, out)

    if args.first_passage:
        if n > DENSE_RESULT_LIMIT:
            raise ValidationError(
                f"--first-passage forms an n x n matrix; this chain has {n} states "
                f"(at most {DENSE_RESULT_LIMIT})"
            )
        M = chain.mean_first_passage_times()
        r = chain.mean_recurrence_times()
        fp: dict[str, Any] = {}
        out.append(
            _matrix_or_size(fp, "M", chain.states, M, "mean first passage times m_ij (i -> j):")
        )
        fp["recurrence"] = r
        result["first_passage"] = fp
        out.append("mean recurrence times (1 / pi_i on a recurrent class, inf if transient):")
        out.append(_values(chain.states, r, "r"))

    if args.hitting is not None:
        target = parse_labels(args.hitting)
        tgt = [chain.states[chain.index(t)] for t in target]
        h = chain.hitting_probabilities(tgt)
        k = chain.expected_hitting_times(tgt)
        result["hitting"] = {"target": tgt, "probability": h, "expected_time": k}
        shown = ", ".join(str(s) for s in tgt)
        out.append(f"\nreaching {{{shown}}}: probability, then expected time (inf if not sure):")
        out.append(_values(chain.states, h, "h"))
        out.append(_values(chain.states, k, "k"))

    if args.plot:
        from markovrl.plots import chain_diagram

        chain_diagram(chain, args.plot)
        result["plot"] = str(args.plot)
        out.append(f"\nstate diagram written to {args.plot}")

    _emit(args, result, out)
    return 0


def _emit(args: argparse.Namespace, result: dict[str, Any], out: list[str]) -> None:
    if args.json:
        print_json(result)
    else:
        print("\n".join(out))


def _stationary(
    chain: MarkovChain,
    dists: list[np.ndarray],
    result: dict[str, Any],
    out: list[str],
    law: str = "pi P = pi",
) -> None:
    rec = [c for c in chain.communicating_classes() if c.recurrent]
    result["stationary"] = [
        {"class": list(c.states), "pi": pi} for c, pi in zip(rec, dists, strict=True)
    ]
    head = "stationary distribution" + ("s, one per recurrent class" if len(dists) > 1 else "")
    out.append(f"\n{head} ({law}):")
    for c, pi in zip(rec, dists, strict=True):
        if len(dists) > 1:
            out.append(f"  class {{{', '.join(str(s) for s in c.states)}}}:")
        shown = list(c.indices)[:_SHOW_LIMIT]
        out.append(
            "  "
            + "  ".join(f"pi({chain.states[i]}) = {pi[i]:.6g}" for i in shown)
            + ("  ..." if len(c.indices) > _SHOW_LIMIT else "")
        )
    recurrent = {i for c in rec for i in c.indices}
    transient = [chain.states[i] for i in range(chain.n_states) if i not in recurrent]
    if transient:  # a stationary distribution puts no mass on a transient state
        named = ", ".join(str(s) for s in transient[:_SHOW_LIMIT])
        more = ", ..." if len(transient) > _SHOW_LIMIT else ""
        if len(transient) == 1:
            out.append(f"  pi = 0 on the transient state {named}")
        else:
            out.append(f"  pi = 0 on the {len(transient)} transient states: {named}{more}")


def _classify(chain: MarkovChain, result: dict[str, Any], out: list[str]) -> None:
    info = chain.classification()
    classes = chain.communicating_classes()
    cyclic = [[list(d) for d in chain.cyclic_classes(c.states[0])] for c in classes]
    for entry, cyc in zip(info["classes"], cyclic, strict=True):
        entry["cyclic_classes"] = cyc
    info["period"] = chain.period
    result["classification"] = info
    out.append("\ncommunicating classes:")
    for c, cyc in list(zip(classes, cyclic, strict=True))[:_SHOW_LIMIT]:
        kind = "recurrent" if c.recurrent else "transient"
        if c.absorbing:
            kind = "absorbing"
        per = f"period {c.period}" if c.period else "no return"
        members = ", ".join(str(s) for s in c.states[:_SHOW_LIMIT])
        more = ", ..." if len(c.states) > _SHOW_LIMIT else ""
        line = f"  {{{members}{more}}}: {kind}, {per}"
        if c.period > 1 and len(c.states) <= _SHOW_LIMIT:
            line += "; cyclic classes " + " -> ".join(
                "{" + ", ".join(str(s) for s in d) + "}" for d in cyc
            )
        out.append(line)
    if len(classes) > _SHOW_LIMIT:
        out.append(f"  ... {len(classes)} classes in all")
    out.append("  irreducible" if info["irreducible"] else "  not irreducible")
    out.append(f"  period of the chain: {info['period']} (lcm of the recurrent classes' periods)")


def _fundamental(chain: MarkovChain, result: dict[str, Any], out: list[str]) -> None:
    trans = chain.transient_states
    fm: dict[str, Any] = {}
    if trans:
        N = chain.fundamental_matrix()
        out.append(
            _matrix_or_size(
                fm, "N", trans, N, "fundamental matrix N = (I - Q)^-1 (expected visits):"
            )
        )
        t = chain.expected_time_to_absorption()
        fm["transient"] = list(trans)
        fm["time_to_absorption"] = t
        out.append("expected steps until a recurrent class is entered (t = N 1):")
        out.append(_values(trans, t, "t"))
        ab = chain.absorption_probabilities()
        fm["absorption"] = {"classes": [list(c) for c in ab.classes], "B": ab.probabilities}
        names = ["{" + ", ".join(str(s) for s in c) + "}" for c in ab.classes]
        out.append(
            _matrix_or_size(
                fm["absorption"],
                "B",
                names,
                ab.probabilities,
                "absorption probabilities B = N R (transient state -> recurrent class):",
                row_labels=trans,
            )
        )
    elif chain.is_irreducible:
        Z = chain.ergodic_fundamental_matrix()
        out.append(
            _matrix_or_size(fm, "Z", chain.states, Z, "fundamental matrix Z = (I - P + 1 pi)^-1:")
        )
    else:
        raise ValidationError(
            f"{chain.n_states} states in {len(chain.communicating_classes())} closed classes and "
            "none transient: neither N (needs transient states) nor Z (needs an irreducible "
            "chain) is defined"
        )
    result["fundamental"] = fm


def _run_generator(args: argparse.Namespace, states: list[Any] | None) -> int:
    ctmc = ContinuousTimeMarkovChain.from_file(args.file, states=states)
    n = ctmc.n_states
    result: dict[str, Any] = {
        "file": str(args.file),
        "n_states": n,
        "states": list(ctmc.states),
        "valid": True,
        "generator": True,
    }
    out: list[str] = []
    out.append(
        _matrix_or_size(
            result, "Q", ctmc.states, ctmc.Q, f"Q ({n} states; rates, rows sum to 0):"
        ).lstrip("\n")
    )
    jump = ctmc.embedded_chain()
    out.append(
        _matrix_or_size(
            result, "jump_chain", ctmc.states, jump.dense(), "embedded jump chain J = Q / -diag(Q):"
        )
    )
    if args.time is not None:
        Pt = ctmc.transition_matrix(args.time)
        out.append(
            _matrix_or_size(result, "P_t", ctmc.states, Pt, f"P({args.time:g}) = expm(Q t):")
        )
        result["time"] = args.time
    # the classes are the jump chain's (ctmc.communicating_classes), whose pi Q = 0 it weights
    _stationary(jump, ctmc.stationary_distributions(), result, out, law="pi Q = 0")
    if args.classify:
        info = jump.classification()
        for entry in info["classes"]:
            entry.pop("period", None)
        result["classification"] = info
        out.append("\ncommunicating classes:")
        for c in jump.communicating_classes()[:_SHOW_LIMIT]:
            kind = "absorbing" if c.absorbing else ("recurrent" if c.recurrent else "transient")
            members = ", ".join(str(s) for s in c.states[:_SHOW_LIMIT])
            out.append(f"  {{{members}}}: {kind}")
    _emit(args, result, out)
    return 0
