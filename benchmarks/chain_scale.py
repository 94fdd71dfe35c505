"""How markovrl.markov scales: classification, stationary distributions, absorption, walks.

The issue's bar: sparse chains of 10^4 states analysed in seconds (PyDTMC, the usual
Python tool, takes minutes at 2,000 states; it is not installed here, so there is no
side-by-side peer figure and none is claimed). Work per size ``n``: a random sparse chain
with 5 out-edges per state (uniform random targets plus a Hamiltonian cycle, so it is
irreducible and aperiodic), and a reducible one built from it (50 closed blocks and
``n/2`` transient states leaking into them). Timed: validation (construction), the
communicating classes with periods (on a fresh chain, since they are cached),
``stationary_distributions()``, ``absorption_probabilities()`` on the reducible chain,
and ``sample_many`` of 1,000 walks x 100 steps. At ``n = 1000`` the stationary solve is
also timed side by side with the textbook dense method (``numpy.linalg.eig`` of ``P^T``),
alternating, as a reference for what the sparse path saves. One thread everywhere.

    .venv/bin/python -m benchmarks.chain_scale            # 10^3, 10^4, 10^5 states
    .venv/bin/python -m benchmarks.chain_scale --quick    # 10^3, 10^4
"""

from __future__ import annotations

import argparse
from typing import Any

from benchmarks._common import set_threads

THREADS = set_threads(1)

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from benchmarks._common import (  # noqa: E402
    alternate,
    machine,
    md_table,
    ratio_median,
    summary,
    timed,
    write_results,
)
from markovrl.markov import MarkovChain  # noqa: E402

OUT_EDGES = 5
BLOCKS = 50


def random_chain(n: int, seed: int) -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    rows = np.repeat(np.arange(n), OUT_EDGES)
    cols = rng.integers(0, n, n * OUT_EDGES)
    cols[::OUT_EDGES] = (np.arange(n) + 1) % n
    W = sp.csr_matrix((rng.random(n * OUT_EDGES) + 0.01, (rows, cols)), shape=(n, n))
    return sp.csr_matrix(sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W)


def reducible_chain(n: int, seed: int) -> sp.csr_matrix:
    """``n/2`` transient states over ``BLOCKS`` closed blocks of ``n/(2 BLOCKS)`` states."""
    rng = np.random.default_rng(seed)
    half = n // 2
    size = half // BLOCKS
    rec = half
    rows, cols = [], []
    for b in range(BLOCKS):
        lo = rec + b * size
        hi = lo + size if b < BLOCKS - 1 else n
        m = hi - lo
        r = np.repeat(np.arange(lo, hi), OUT_EDGES)
        c = lo + rng.integers(0, m, m * OUT_EDGES)
        c[::OUT_EDGES] = lo + (np.arange(m) + 1) % m
        rows.append(r)
        cols.append(c)
    r = np.repeat(np.arange(half), OUT_EDGES)
    c = rng.integers(0, half, half * OUT_EDGES)
    c[::OUT_EDGES] = rng.integers(half, n, half)  # every transient state leaks out
    rows.append(r)
    cols.append(c)
    R, C = np.concatenate(rows), np.concatenate(cols)
    W = sp.csr_matrix((rng.random(R.size) + 0.01, (R, C)), shape=(n, n))
    return sp.csr_matrix(sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W)


def dense_eig_stationary(P: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eig(P.T)
    k = int(np.argmin(np.abs(w - 1.0)))
    pi = np.real(v[:, k])
    return pi / pi.sum()


def measure(n: int, reps: int) -> dict[str, Any]:
    P = random_chain(n, seed=n)
    R = reducible_chain(n, seed=n + 1)
    figs: dict[str, list[float]] = {
        k: [] for k in ("validate", "classes", "stationary", "absorption", "walks")
    }
    check: dict[str, float] = {}
    for rep in range(reps):
        t, chain = timed(lambda: MarkovChain(P))
        figs["validate"].append(t)
        t, classes = timed(chain.communicating_classes)
        figs["classes"].append(t)
        t, dists = timed(chain.stationary_distributions)
        figs["stationary"].append(t)
        red = MarkovChain(R)
        t, ab = timed(red.absorption_probabilities)
        figs["absorption"].append(t)
        rng = np.random.default_rng(rep)
        t, _ = timed(lambda chain=chain, rng=rng: chain.sample_many(0, 100, 1000, rng))
        figs["walks"].append(t)
        pi = dists[0]
        check = {
            "classes": float(len(classes)),
            "residual_pi_P_minus_pi": float(np.abs(chain.P.T @ pi - pi).max()),
            "reducible_classes": float(len(red.communicating_classes())),
            "reducible_recurrent": float(sum(c.recurrent for c in red.communicating_classes())),
            "absorption_row_sum_error": float(np.abs(ab.probabilities.sum(axis=1) - 1).max()),
        }
    return {"n": n, "nnz": int(P.nnz), **{k: summary(v) for k, v in figs.items()}, "check": check}


def dense_reference(n: int, pairs: int) -> dict[str, Any]:
    P = random_chain(n, seed=n)
    D = P.toarray()

    def ours() -> float:
        t, _ = timed(lambda: MarkovChain(P).stationary_distributions())
        return t

    def eig() -> float:
        t, _ = timed(lambda: dense_eig_stationary(D))
        return t

    a, b = alternate(ours, eig, pairs)
    pi = MarkovChain(P).stationary_distributions()[0]
    diff = float(np.abs(pi - dense_eig_stationary(D)).max())
    return {
        "n": n,
        "markovrl_sparse": summary(a),
        "numpy_dense_eig": summary(b),
        "ratio_eig_over_markovrl": ratio_median(b, a),
        "max_abs_difference": diff,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10^3 and 10^4 states only")
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    sizes = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000]
    results = [measure(n, args.reps) for n in sizes]
    ref = dense_reference(1_000, 3)
    data = {
        "name": "chain_scale",
        "machine": machine(),
        "threads": THREADS,
        "quick": args.quick,
        "out_edges": OUT_EDGES,
        "reducible_blocks": BLOCKS,
        "walks": "1000 walks x 100 steps",
        "results": results,
        "dense_reference": ref,
        "peer": "PyDTMC not installed: no side-by-side peer figure",
    }
    rows = [
        [
            f"{r['n']:,}",
            f"{r['nnz']:,}",
            r["validate"]["median"],
            r["classes"]["median"],
            r["stationary"]["median"],
            r["absorption"]["median"],
            r["walks"]["median"],
            f"{r['check']['residual_pi_P_minus_pi']:.1e}",
        ]
        for r in results
    ]
    table = md_table(
        [
            "states",
            "nnz",
            "validate s",
            "classes+periods s",
            "stationary s",
            "absorption s (reducible, 50 classes)",
            "1000x100 walks s",
            "max abs(pi P - pi)",
        ],
        rows,
    )
    table = (
        "### Markov chain analysis at scale (markovrl.markov, medians of "
        f"{args.reps}, 1 thread, {data['machine']['cpu']})\n\n"
        + table
        + "\n\nStationary distribution at 1,000 states, alternating "
        f"{ref['markovrl_sparse']['n']} pairs: markovrl {ref['markovrl_sparse']['median']:.4g} s, "
        f"numpy dense eig {ref['numpy_dense_eig']['median']:.4g} s "
        f"(median ratio {ref['ratio_eig_over_markovrl']:.3g}x; max difference "
        f"{ref['max_abs_difference']:.1e}).\n"
        "No PyDTMC figure: it is not installed here, so no comparison with it is claimed.\n"
    )
    write_results("chain_scale", data, table)
    print(table)


if __name__ == "__main__":
    main()
