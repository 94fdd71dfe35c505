"""Markov chains: the Markov property and the state transition matrix (text sections 1.1-1.2).

A Markov chain is a transition matrix ``P`` whose entry ``P[i, j]`` is
``P(S_{t+1} = j | S_t = i)``: rows are "from", columns are "to", and every row sums to 1
(the text's property ``sum_k p_ik = 1``). This module validates such matrices with
errors that name each offending row and its sum, samples random walks, and analyses the
chain: n-step matrices, stationary distributions (by GTH elimination, :mod:`markovrl.gth`,
every answer checked against ``pi P = pi``), communicating and cyclic classes and periods,
and, as calls named after the maths, the fundamental matrices ``N`` and ``Z``, mean first
passage and recurrence times, absorption and hitting probabilities, hitting times and
expected visits (Grinstead & Snell, chapter 11). Chain files are read by
:mod:`markovrl.chainfile`; continuous-time chains live in :mod:`markovrl.ctmc`.
The row check here is shared with :mod:`markovrl.mdp`, whose ``P(s' | s, a)`` rows obey
the same law.

Two slips of the text's section 1.2 are caught or documented here. Its matrix
``[[1/4, 1/2, 1/4], [1/3, 0, 2/3], [1/4, 0, 1/2]]`` is not a transition matrix: the third
row sums to 3/4, and :class:`MarkovChain` refuses it naming that row. (The corrected
chain shipped as ``examples/text_chain_corrected.csv`` makes the third row
``(1/2, 0, 1/2)``: that is markovrl's choice, which keeps the printed 0 and the 1/2
self-loop.) The text also reads ``P(S_1 = 2 | S_0 = 1)`` as 1/3, but its matrix gives
1/2 there; 1/3 is ``P(S_1 = 1 | S_0 = 2)``, the (row 2, column 1) entry.

Example (the corrected chain, states labelled as in the text):
    >>> chain = MarkovChain([[1/4, 1/2, 1/4], [1/3, 0, 2/3], [1/2, 0, 1/2]], states=[1, 2, 3])
    >>> chain.transition_probability(1, 2)  # P(S_1 = 2 | S_0 = 1): 1/2, not the text's 1/3
    0.5
    >>> round(chain.sequence_probability([1, 2, 3, 3, 1]), 6)  # 1/2 * 2/3 * 1/2 * 1/2
    0.083333
    >>> chain.stationary_distribution().round(12).tolist()  # (6/16, 3/16, 7/16)
    [0.375, 0.1875, 0.4375]
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import numbers
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from markovrl.chainfile import read_chain_file
from markovrl.errors import ChainFileError, IllConditioned, InvalidTransitionMatrix, ValidationError
from markovrl.gth import gth_solve, gth_solve_banded, markowitz_order, to_band

__all__ = [
    "DENSE_RESULT_LIMIT",
    "MAX_WALK_STATES",
    "STATIONARY_TOL",
    "Absorption",
    "CommunicatingClass",
    "MarkovChain",
    "check_row_stochastic",
    "describe_bad_rows",
    "numeric_matrix",
    "row_sum_tolerance",
    "rows_to_one",
    "state_labels",
    "the_stationary_distribution",
]

# Below this many states a class is analysed with dense linear algebra.
_DENSE_LIMIT = 500
DENSE_RESULT_LIMIT = 5000
"""The most states for which a dense n x n result (N, Z, mean first passage times) is formed."""
MAX_WALK_STATES = 2**28
"""The most states one call of :meth:`MarkovChain.sample_indices` returns (2 GiB as int64)."""


def numeric_matrix(M: Any, name: str) -> np.ndarray:
    """``M`` (a dense matrix given as nested lists or an array) as a numpy array of numbers,
    its dtype kept.

    Raises:
        InvalidTransitionMatrix: ragged rows, or entries that are not numbers (named ``name``).
    """
    try:
        raw = np.asarray(M)
    except ValueError as exc:
        raise InvalidTransitionMatrix(f"{name} is not a rectangular matrix: {exc}") from None
    if raw.dtype == object or not (np.issubdtype(raw.dtype, np.number) or raw.dtype == bool):
        raise InvalidTransitionMatrix(f"{name} must hold numbers; got dtype {raw.dtype}")
    if np.iscomplexobj(raw):  # (a cast to float would drop the imaginary parts, warning)
        raise InvalidTransitionMatrix(f"{name} must hold real numbers; got dtype {raw.dtype}")
    return raw


def state_labels(states: Sequence[Any] | None, n: int, what: str) -> tuple[Any, ...]:
    """The labels of ``n`` states (``0 .. n-1`` when ``states`` is None) of an n x n ``what``.

    Raises:
        InvalidTransitionMatrix: as many labels as states are needed, all distinct.
    """
    if states is None:
        return tuple(range(n))
    labels = tuple(states)
    if len(labels) != n:
        raise InvalidTransitionMatrix(f"{len(labels)} state labels for a {n}x{n} {what}")
    if len(set(labels)) != n:
        raise InvalidTransitionMatrix(f"state labels must be distinct; got {list(labels)}")
    return labels


def row_sum_tolerance(dtype: np.dtype | type, n: int) -> float:
    """The tolerance on ``|sum_k p_ik - 1|`` that suits a row of ``n`` entries of ``dtype``.

    A row normalised in floating point (``x / x.sum()``) is off from 1 by a few units of
    rounding per level of pairwise summation, so the bound grows with ``log2(n)`` and with
    the dtype's machine epsilon; it never drops below 1e-10 so that decimal input such as
    ``[0.1, 0.2, 0.7]`` passes.

    >>> row_sum_tolerance(np.float64, 3) < 1e-9
    True
    >>> row_sum_tolerance(np.float32, 3) > 1e-7
    True
    """
    eps = float(np.finfo(np.dtype(dtype) if np.issubdtype(dtype, np.floating) else np.float64).eps)
    return max(1e-10, 16.0 * eps * (1.0 + math.log2(max(n, 1))))


def _distinct_from_one(x: float) -> str:
    """``x`` with the fewest significant digits (6 to 17) that do not read as 1."""
    for digits in range(6, 18):
        text = f"{x:.{digits}g}"
        if float(text) != 1.0:
            return text
    return repr(x)


def describe_bad_rows(
    sums: np.ndarray, bad: np.ndarray, label: Callable[[int], str], what: str, limit: int = 10
) -> str:
    """One message listing the rows ``bad`` (indices), each with its label and sum.

    A sum is shown with as many digits as it takes to tell it from 1 (at least 6):

    >>> describe_bad_rows(np.array([1.0000001, 0.75]), np.array([0, 1]), str, "P")
    'P: 0 sums to 1.0000001, not 1; 1 sums to 0.75, not 1'
    """
    parts = [
        f"{label(int(i))} sums to {_distinct_from_one(float(sums[i]))}, not 1" for i in bad[:limit]
    ]
    more = f" (and {len(bad) - limit} more rows)" if len(bad) > limit else ""
    return f"{what}: " + "; ".join(parts) + more


def check_row_stochastic(
    sums: np.ndarray,
    label: Callable[[int], str],
    what: str,
    dtype: np.dtype | type = np.float64,
    n: int | None = None,
    atol: float | None = None,
    error: type[Exception] = InvalidTransitionMatrix,
) -> None:
    """Raise ``error`` naming every row whose sum is not 1 within tolerance.

    ``sums`` holds each row's sum; ``label(i)`` names row ``i`` in the message (for a
    chain "row 3 (state 2)", for an MDP "P[s=1, a=2]").
    """
    tol = atol if atol is not None else row_sum_tolerance(dtype, n if n is not None else 1)
    bad = np.flatnonzero(np.abs(np.asarray(sums, dtype=np.float64) - 1.0) > tol)
    if bad.size:
        raise error(describe_bad_rows(np.asarray(sums), bad, label, what))


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class CommunicatingClass:
    """One communicating class of a chain: states that can each reach all the others.

    Attributes:
        states: the labels of its states, in index order.
        indices: their 0-based indices into ``P``.
        recurrent: True when the class is closed (no transition leaves it); a finite
            chain's closed classes are exactly its recurrent ones, the rest are transient.
        period: ``gcd`` of the lengths of the cycles through the class (1 = aperiodic);
            0 for a single state that cannot return to itself.
    """

    states: tuple[Any, ...]
    indices: tuple[int, ...]
    recurrent: bool
    period: int

    @property
    def absorbing(self) -> bool:
        """A recurrent class of one state: once there, the chain stays."""
        return self.recurrent and len(self.indices) == 1


@dataclass(frozen=True)
class Absorption:
    """Where the chain ends up from each transient state.

    ``probabilities[i, c]`` is the probability that the chain started in transient state
    ``transient[i]`` is eventually caught in recurrent class ``classes[c]`` (for an
    absorbing state, that it is absorbed there). Each row sums to 1.
    """

    transient: tuple[Any, ...]
    classes: tuple[tuple[Any, ...], ...]
    probabilities: np.ndarray

    def probability(self, start: Any, recurrent_state: Any) -> float:
        """The probability of ending in the recurrent class that holds ``recurrent_state``."""
        i = self.transient.index(start)
        for c, cls in enumerate(self.classes):
            if recurrent_state in cls:
                return float(self.probabilities[i, c])
        raise ValidationError(f"{recurrent_state!r} is not a recurrent state")


# --------------------------------------------------------------------------- helpers
def _krylov(op: Any, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray | None:
    """BiCGSTAB, then restarted GMRES; the solution, or None when neither converged."""
    scale = float(np.abs(b).max()) or 1.0
    for method in ("bicgstab", "gmres"):
        with np.errstate(all="ignore"):
            if method == "bicgstab":
                x, _ = spla.bicgstab(op, b, x0=x0, rtol=1e-13, atol=1e-11 * scale, maxiter=3000)
            else:
                x, _ = spla.gmres(
                    op, b, x0=x0, rtol=1e-13, atol=1e-11 * scale, restart=100, maxiter=20
                )
            if np.all(np.isfinite(x)) and float(np.abs(op @ x - b).max()) <= 1e-9 * scale:
                return np.asarray(x, dtype=np.float64)
    return None


def _band(M: Any) -> tuple[np.ndarray, int]:
    """A reverse Cuthill-McKee ordering of ``M``'s graph and the band width it leaves.

    After ``perm``, every non-zero ``M[i, j]`` lies within ``width`` of the diagonal.
    """
    G = sp.csr_matrix(M)
    G = sp.csr_matrix(G + G.T)
    perm = csgraph.reverse_cuthill_mckee(G, symmetric_mode=True)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)
    coo = G.tocoo()
    width = int(np.abs(inv[coo.row] - inv[coo.col]).max()) if coo.nnz else 0
    return np.asarray(perm, dtype=np.int64), width


def _lu_is_cheap(M: Any) -> bool:
    """Whether ``M`` can be permuted (reverse Cuthill-McKee) into a narrow band.

    A band of width ``w`` bounds LU's fill by ``m * w`` entries and its work by ``m * w^2``,
    so narrow-banded systems (paths, birth-death chains, small grids) go straight to LU,
    where Krylov methods would crawl; random graphs, whose band stays wide, do not.
    """
    m = M.shape[0]
    width = _band(M)[1]
    return m * (width + 1) <= 20_000_000 and m * (width + 1) ** 2 <= 200_000_000


def _singular(exc: Exception, m: int) -> IllConditioned:
    return IllConditioned(
        f"a linear system of {m} unknowns from this chain is numerically singular ({exc}): "
        "the chain is too ill-conditioned for a floating-point solve"
    )


def _solve(M: Any, b: np.ndarray) -> np.ndarray:
    """Solve ``M x = b`` (``b`` 1-D or 2-D): dense when small, else Krylov then sparse LU.

    Random sparse chains make a direct LU fill in catastrophically (measured: 41 s at 10^4
    states) while Krylov methods converge in a few dozen products; slowly mixing chains
    (long paths, birth-death chains) are the other way round, and banded, where LU is
    cheap. So BiCGSTAB and GMRES go first and LU catches what they do not finish. A
    singular factorisation is an :class:`IllConditioned` error, never a raw LinAlgError.
    """
    m = M.shape[0]
    if m == 0:
        return np.zeros_like(b, dtype=np.float64)
    try:
        if m <= _DENSE_LIMIT:
            dense = M.toarray() if sp.issparse(M) else np.asarray(M)
            x = np.asarray(np.linalg.solve(dense, b), dtype=np.float64)
        else:
            x = _solve_sparse(sp.csr_matrix(M), b)
    except (np.linalg.LinAlgError, RuntimeError) as exc:
        raise _singular(exc, m) from None
    if not np.all(np.isfinite(x)):
        raise _singular(ValueError("the solution is not finite"), m)
    return x


def _solve_sparse(Ms: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
    m = Ms.shape[0]
    cols = b.reshape(m, -1)
    out = np.empty(cols.shape, dtype=np.float64)
    lu = spla.splu(sp.csc_matrix(Ms)) if _lu_is_cheap(Ms) else None
    for j in range(cols.shape[1]):
        rhs = np.ascontiguousarray(cols[:, j], dtype=np.float64)
        x = _krylov(Ms, rhs) if lu is None else None
        if x is None:
            if lu is None:
                lu = spla.splu(sp.csc_matrix(Ms))
            x = lu.solve(rhs)
        out[:, j] = x
    return out.reshape(b.shape)


# GTH on the dense class when it has at most this many states and a banded GTH is no
# cheaper (n^3/3 work at most: in Markowitz's order a sparse class censors many of its
# states one by one before the rest turns dense); banded GTH while its n w^2 work and n w
# memory stay below these; the rest (large classes of wide band: random graphs, where
# Krylov methods take a few dozen sparse products) by Krylov, then sparse LU.
_GTH_DENSE_LIMIT = 1000
_GTH_BAND_WORK = 2_000_000_000
_GTH_BAND_CELLS = 50_000_000
STATIONARY_TOL = 1e-9
"""The largest ``||pi P - pi||_1`` a stationary distribution is returned with."""


def _dense_in_order(coo: sp.coo_matrix, perm: np.ndarray) -> np.ndarray:
    """``P[perm][:, perm]`` as a dense array, from ``P``'s triplets."""
    at = np.empty_like(perm)
    at[perm] = np.arange(perm.size)
    return sp.coo_matrix((coo.data, (at[coo.row], at[coo.col])), shape=coo.shape).toarray()


def _stationary_of_class(Pc: sp.csr_matrix, tol: float = STATIONARY_TOL) -> np.ndarray:
    """The stationary distribution of an irreducible (sub)chain ``Pc``, normalised.

    By GTH (:mod:`markovrl.gth`, exact to rounding whatever the conditioning) when the
    class is small or can be permuted into a narrow band; otherwise by a Krylov method on
    ``(I - P + 1 v^T)^T pi = v`` (``v`` uniform: the rank-one term moves the eigenvalue 0
    of ``I - P`` to 1), then sparse LU of the system with ``pi_0`` fixed. Whatever ran,
    the answer is returned only if it is non-negative and ``||pi P - pi||_1 <= tol``;
    otherwise :class:`IllConditioned` says how far off it is and why.
    """
    m = Pc.shape[0]
    if m == 1:
        return np.ones(1)
    coo = Pc.tocoo()
    natural = int(np.abs(coo.row - coo.col).max()) if coo.nnz else 0
    orders = [(np.arange(m), natural)]
    if m > 64 and natural > 1:
        perm, width = _band(Pc)
        if width < natural:
            orders.append((perm, width))
            orders.sort(key=lambda o: o[1])
    tried: list[str] = []
    best: tuple[float, np.ndarray | None] = (np.inf, None)

    def accurate(method: str, pi: np.ndarray) -> bool:
        """Whether ``pi`` passes the residual check; if not, it is noted (the best kept)."""
        nonlocal best
        r = _accuracy(Pc, pi)
        if r <= tol:
            return True
        tried.append(f"{method} (residual {r:.2g})")
        best = min(best, (r, pi), key=lambda b: b[0])
        return False

    width = orders[0][1]
    if m <= _GTH_DENSE_LIMIT and width < m - 1:  # dense GTH first if cheaper, else last
        dense_first = m**3 / 3 <= m * (width + 1) ** 2
        orders = [(np.arange(m), m - 1)] if dense_first else [*orders, (np.arange(m), m - 1)]
    for perm, width in orders:
        if m * (width + 1) ** 2 > _GTH_BAND_WORK or m * (2 * width + 1) > _GTH_BAND_CELLS:
            continue
        dense = width == m - 1
        method = "GTH elimination" if dense else f"banded GTH elimination (band width {width})"
        pi = np.empty(m)
        try:
            if dense:  # in an order that keeps a sparse class sparse as long as it can
                perm, core = markowitz_order(Pc)
                pi[perm] = gth_solve(_dense_in_order(coo, perm), core, overwrite_a=True)
            else:
                pi[perm] = gth_solve_banded(to_band(Pc[perm][:, perm], width), width)
        except InvalidTransitionMatrix:  # a censored rate underflowed to 0 in this order
            tried.append(f"{method} (a censored rate underflowed)")
            continue
        if accurate(method, pi):
            return pi
    PT = Pc.T.tocsr()
    v = np.full(m, 1.0 / m)
    op = spla.LinearOperator((m, m), matvec=lambda x: x - PT @ x + v * x.sum(), dtype=np.float64)
    x = _krylov(op, v, x0=v.copy())
    if x is not None and x.min() > -1e-12:
        pi = np.clip(x, 0.0, None)
        pi /= pi.sum()
        if accurate("Krylov", pi):
            return pi
    else:
        tried.append("Krylov (did not converge)")
    A = (sp.identity(m, format="csr") - Pc).T.tocsr()
    b = np.asarray(Pc[0, 1:].toarray()).ravel()
    try:
        sol = np.concatenate(([1.0], _solve(A[1:, 1:], b)))
        sol = np.clip(sol, 0.0, None)
        with np.errstate(all="ignore"):
            pi = sol / sol.sum()
        if accurate("sparse LU", pi):
            return pi
    except IllConditioned:
        tried.append("sparse LU (numerically singular)")
    raise _inaccurate(m, width, tried, best, tol)


def _accuracy(Pc: sp.csr_matrix, pi: np.ndarray) -> float:
    """``||pi P - pi||_1`` of a distribution ``pi`` (``inf`` if it is not one)."""
    if not (np.all(np.isfinite(pi)) and float(pi.min()) >= 0.0):
        return float("inf")
    if abs(float(pi.sum()) - 1.0) > 1e-12 * Pc.shape[0] + 1e-14:
        return float("inf")
    with np.errstate(all="ignore"):
        return float(np.abs(Pc.T @ pi - pi).sum())


def _inaccurate(
    m: int, width: int, tried: list[str], best: tuple[float, np.ndarray | None], tol: float
) -> IllConditioned:
    facts = [f"{m} states", f"band width {width}"]
    r, pi = best
    if pi is not None:
        pos = pi[pi > 0]
        facts.append(f"stationary masses from {pos.min():.2g} to {pos.max():.2g}")
        facts.append(f"best residual {r:.2g}")
    return IllConditioned(
        "the stationary distribution of a recurrent class could not be found to "
        f"||pi P - pi||_1 <= {tol:g} by {'; '.join(tried)}: the class is too ill-conditioned "
        f"for that accuracy ({', '.join(facts)})"
    )


def _reachable(adj: sp.csr_matrix, sources: np.ndarray) -> np.ndarray:
    """Boolean mask of the states reachable from any of ``sources`` along ``adj``'s edges."""
    n = adj.shape[0]
    src = np.asarray(sources, dtype=np.int64)
    extra = sp.csr_matrix((np.ones(src.size), (np.full(src.size, n), src)), shape=(n + 1, n + 1))
    g = sp.csr_matrix(sp.bmat([[adj, None], [None, sp.csr_matrix((1, 1))]])) + extra
    order = csgraph.breadth_first_order(g, n, directed=True, return_predecessors=False)
    mask = np.zeros(n + 1, dtype=bool)
    mask[order] = True
    return mask[:n]


# --------------------------------------------------------------------------- the chain


def the_stationary_distribution(dists: list[np.ndarray]) -> np.ndarray:
    """The one distribution of ``dists`` (one per recurrent class), or a refusal naming how
    many there are: a chain with several recurrent classes has no unique one."""
    if len(dists) != 1:
        raise ValidationError(
            f"the chain has {len(dists)} recurrent classes, so {len(dists)} stationary "
            "distributions (see stationary_distributions())"
        )
    return dists[0]


def rows_to_one(M: Any) -> Any:
    """A product of transition matrices (dense or scipy sparse) with its rows scaled back to
    sum 1: the product is one, so the scaling undoes only what rounding moved."""
    sums = np.asarray(M.sum(axis=1), dtype=np.float64).ravel()
    if sp.issparse(M):
        return sp.csr_matrix(sp.diags(1.0 / sums) @ M)
    return M / sums[:, None]


def _stochastic_power(P: Any, n: int) -> Any:
    """``P^n`` of a transition matrix (dense or scipy sparse) by repeated squaring, each
    product's rows scaled back to sum 1 (:func:`rows_to_one`).

    Without the scaling the row sums drift by a factor ``(1 + e)`` per squaring,
    compounded over the ``log2 n`` of them, so that ``P^(10^18)`` came out with rows
    summing to about 10^14 (or to 0).
    """
    result = None
    base = P
    while n:
        if n & 1:
            result = base if result is None else rows_to_one(result @ base)
        n >>= 1
        if n:
            base = rows_to_one(base @ base)
    if result is None:  # P^0 = I
        size = P.shape[0]
        return sp.identity(size, format="csr") if sp.issparse(P) else np.eye(size)
    return result.copy() if result is P else result


class MarkovChain:
    """A finite, time-homogeneous Markov chain ``P[i, j] = P(S_{t+1} = j | S_t = i)``.

    Args:
        P: the transition matrix: a nested list, a numpy array or a scipy sparse matrix,
            square, finite, non-negative, each row summing to 1 (within
            :func:`row_sum_tolerance` of its dtype and size).
        states: labels of the states, one per row (default ``0 .. n-1``). The text's
            states are ``states=[1, 2, 3]``; methods take and return labels.
        atol: override the row-sum tolerance.

    Raises:
        InvalidTransitionMatrix: naming every offending row by its 1-based position (and
            its label where the two differ) and its sum.

    ``P`` is kept as a float64 numpy array when given dense, as a CSR matrix when given
    sparse; analysis is sparse throughout (graph algorithms from ``scipy.sparse.csgraph``,
    sparse solves), so chains of 10^4-10^5 states take seconds.

    >>> MarkovChain([[1/4, 1/2, 1/4], [1/3, 0, 2/3], [1/4, 0, 1/2]])
    Traceback (most recent call last):
    ...
    markovrl.errors.InvalidTransitionMatrix: every row of P must sum to 1: row 3 (state 2) sums to 0.75, not 1
    """

    def __init__(self, P: Any, states: Sequence[Any] | None = None, atol: float | None = None):
        if sp.issparse(P):
            dtype: Any = P.dtype
            Pm: Any = sp.csr_matrix(P, dtype=np.float64)
            Pm.sum_duplicates()
            Pm.eliminate_zeros()
            Pm.sort_indices()
            shape = Pm.shape
            values = Pm.data
        else:
            raw = numeric_matrix(P, "P")
            dtype = raw.dtype if np.issubdtype(raw.dtype, np.floating) else np.float64
            Pm = np.array(raw, dtype=np.float64)
            shape = Pm.shape
            values = Pm
        if len(shape) != 2 or shape[0] != shape[1]:
            raise InvalidTransitionMatrix(f"P must be a square matrix; got shape {tuple(shape)}")
        n = int(shape[0])
        if n == 0:
            raise InvalidTransitionMatrix("P must have at least one state")
        labels = state_labels(states, n, "matrix")
        self.states = labels
        self._index = {s: i for i, s in enumerate(labels)}
        if not np.all(np.isfinite(values)):
            raise InvalidTransitionMatrix(
                "P has NaN or infinite entries: " + self._cells(~np.isfinite(Pm), "non-finite")
            )
        if np.any(values < 0):
            raise InvalidTransitionMatrix(
                "P has negative probabilities: " + self._cells(Pm < 0, "negative")
            )
        sums = np.asarray(Pm.sum(axis=1), dtype=np.float64).ravel()
        check_row_stochastic(
            sums, self.row_name, "every row of P must sum to 1", dtype=dtype, n=n, atol=atol
        )
        self.P: Any = Pm
        self.n_states = n

    # ----------------------------------------------------------------- naming
    def row_name(self, i: int) -> str:
        """``row 3 (state 2)``: a row by its 1-based position, and its label when different."""
        label = self.states[i]
        same = isinstance(label, int | np.integer) and int(label) == i + 1
        return f"row {i + 1}" if same else f"row {i + 1} (state {label})"

    def _cells(self, mask: Any, what: str) -> str:
        m = sp.coo_matrix(mask) if sp.issparse(mask) else None
        if m is not None:
            r, c = m.row[m.data.astype(bool)], m.col[m.data.astype(bool)]
        else:
            r, c = np.nonzero(np.asarray(mask))
        cells = [
            f"{self.row_name(int(i))}, column {int(j) + 1}"
            for i, j in zip(r[:10], c[:10], strict=True)
        ]
        return "; ".join(cells) + (
            f" (and {len(r) - 10} more {what} entries)" if len(r) > 10 else ""
        )

    def index(self, state: Any) -> int:
        """The 0-based index of the state labelled ``state`` (a label, or its text)."""
        if state in self._index:
            return self._index[state]
        text = str(state).strip()
        for label, i in self._index.items():
            if str(label) == text:
                return i
        shown = list(self.states[:10]) + (["..."] if self.n_states > 10 else [])
        raise ValidationError(f"{state!r} is not a state of this chain (states: {shown})")

    @property
    def is_sparse(self) -> bool:
        return sp.issparse(self.P)

    def _csr(self) -> sp.csr_matrix:
        return self.P if sp.issparse(self.P) else sp.csr_matrix(self.P)

    def dense(self) -> np.ndarray:
        """``P`` as a dense array."""
        return np.asarray(self.P.toarray() if sp.issparse(self.P) else self.P)

    def __repr__(self) -> str:
        kind = f"sparse, nnz={self.P.nnz}" if self.is_sparse else "dense"
        return f"MarkovChain(n_states={self.n_states}, {kind})"

    # ----------------------------------------------------------------- files
    @classmethod
    def from_file(
        cls, path: str | os.PathLike[str], states: Sequence[Any] | None = None
    ) -> MarkovChain:
        """Read a chain from CSV or JSON (chosen by the suffix; ``.json`` is JSON).

        The formats and the limits on what a file may hold are those of
        :mod:`markovrl.chainfile`; ``states`` overrides the file's labels. Every refusal,
        of the file or of the matrix in it, is a :class:`ChainFileError` naming the file.

        >>> import tempfile, pathlib
        >>> f = pathlib.Path(tempfile.mkdtemp()) / "c.csv"
        >>> _ = f.write_text("1/2,1/2\\n0,1\\n")
        >>> MarkovChain.from_file(f).P.tolist()
        [[0.5, 0.5], [0.0, 1.0]]
        """
        matrix, labels = read_chain_file(path)
        try:
            return cls(matrix, states=states if states is not None else labels)
        except InvalidTransitionMatrix as exc:
            raise ChainFileError(f"{path}: {exc}") from None

    def _default_labels(self) -> bool:
        return self.states == tuple(range(self.n_states))

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write ``P`` as CSV (with a ``# states:`` line unless the labels are ``0..n-1``)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        if not self._default_labels():
            buf.write("# states: " + ",".join(str(s) for s in self.states) + "\n")
        for row in self.dense():
            w.writerow([repr(float(x)) for x in row])
        out = Path(path)
        out.write_text(buf.getvalue())
        return out

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write ``{"P": [[...]], "states": [...]}``."""
        out = Path(path)
        out.write_text(json.dumps({"P": self.dense().tolist(), "states": list(self.states)}) + "\n")
        return out

    # ----------------------------------------------------------------- random walks
    def _cumulative(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cached = getattr(self, "_cum_cache", None)
        if cached is not None:
            return cached  # type: ignore[no-any-return]
        P = self._csr()
        rows = np.repeat(np.arange(self.n_states), np.diff(P.indptr))
        within = np.cumsum(P.data)
        start = np.concatenate(([0.0], within))[P.indptr[:-1]]
        within = within - np.repeat(start, np.diff(P.indptr))
        totals = within[P.indptr[1:] - 1]
        within = within / np.repeat(totals, np.diff(P.indptr))
        keys = rows + within  # row r's cumulative distribution, shifted into [r, r + 1]
        out = (keys, P.indices.astype(np.int64), P.indptr.astype(np.int64))
        self._cum_cache = out
        return out

    def sample_indices(
        self, start: int | np.ndarray, steps: int, n: int, rng: Any = None
    ) -> np.ndarray:
        """``n`` walks of ``steps`` steps from state index ``start``: an ``(n, steps + 1)`` int array.

        Vectorised over the walks: at each step one ``searchsorted`` inverts every walk's
        cumulative row at its uniform, so there is no Python loop per walk. Walk ``i``
        consumes the ``i``-th run of ``steps`` uniforms, so the first walk of a seed is the
        same for every ``n`` (and equals :meth:`sample`). ``rng`` is a
        ``numpy.random.Generator``, or a seed for one (None: fresh entropy).
        """
        for name, v in (("steps", steps), ("n", n)):
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise ValidationError(f"{name} must be a whole number; got {v!r}")
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if steps < 0 or n < 0:
            raise ValidationError(f"steps and n must be >= 0; got steps={steps}, n={n}")
        if n * (steps + 1) > MAX_WALK_STATES:
            raise ValidationError(
                f"{n} walks of {steps} steps would hold {n * (steps + 1)} states, more than "
                f"the {MAX_WALK_STATES} a sample may hold ({8 * MAX_WALK_STATES // 2**30} GiB)"
            )
        keys, cols, indptr = self._cumulative()
        out = np.empty((n, steps + 1), dtype=np.int64)
        out[:, 0] = np.broadcast_to(np.asarray(start, dtype=np.int64), (n,))
        # Walk i uses the i-th run of `steps` uniforms of the stream, so walk 0 is the same
        # whatever n is; blocks of walks keep the uniforms' memory bounded.
        block = max(1, 4_000_000 // max(steps, 1))
        for lo in range(0, n, block):
            hi = min(n, lo + block)
            u = rng.random((hi - lo, steps))
            cur = out[lo:hi, 0].copy()
            for t in range(1, steps + 1):
                pos = np.searchsorted(keys, cur + u[:, t - 1], side="right")
                pos = np.clip(pos, indptr[cur], indptr[cur + 1] - 1)
                cur = cols[pos]
                out[lo:hi, t] = cur
        return out

    def sample(self, start: Any, steps: int, rng: Any = None) -> list[Any]:
        """A random walk (text 1.2): ``steps`` transitions from the state labelled ``start``.

        Returns the ``steps + 1`` visited labels. ``rng`` is a ``numpy.random.Generator``
        or a seed (None: fresh entropy). The same seed gives the same walk, and the same
        walk as the first of :meth:`sample_many`.

        >>> chain = MarkovChain([[0, 1], [1, 0]], states=["a", "b"])
        >>> chain.sample("a", 3, np.random.default_rng(0))
        ['a', 'b', 'a', 'b']
        >>> chain.sample("a", 2, rng=7)
        ['a', 'b', 'a']
        """
        idx = self.sample_indices(self.index(start), steps, 1, rng)[0]
        return [self.states[i] for i in idx]

    def sample_many(self, start: Any, steps: int, n: int, rng: Any = None) -> np.ndarray:
        """``n`` independent walks from ``start``: an ``(n, steps + 1)`` array of labels
        (``rng`` as for :meth:`sample`)."""
        idx = self.sample_indices(self.index(start), steps, n, rng)
        labels = np.asarray(self.states, dtype=object)
        if all(isinstance(s, int | np.integer) for s in self.states):
            labels = np.asarray(self.states, dtype=np.int64)
        return labels[idx]

    def transition_probability(self, i: Any, j: Any) -> float:
        """``P(S_{t+1} = j | S_t = i)`` for labels ``i`` and ``j``."""
        return float(self.P[self.index(i), self.index(j)])

    def sequence_probability(self, path: Sequence[Any], initial: Any = None) -> float:
        """The probability of the labelled path ``s0 -> s1 -> ... -> sT``.

        By the Markov property it is ``prod_t P[s_t, s_{t+1}]``, given ``S_0 = s0``; with
        ``initial`` (a distribution over the states) it is multiplied by ``initial[s0]``.

        >>> chain = MarkovChain([[1/4, 1/2, 1/4], [1/3, 0, 2/3], [1/2, 0, 1/2]], states=[1, 2, 3])
        >>> chain.sequence_probability([1, 1, 3, 1])  # 1/4 * 1/4 * 1/2
        0.03125
        """
        idx = [self.index(s) for s in path]
        if not idx:
            raise ValidationError("a path needs at least one state")
        P = self.P
        prob = 1.0
        for a, b in itertools.pairwise(idx):
            prob *= float(P[a, b])
        if initial is not None:
            prob *= float(self._distribution(initial)[idx[0]])
        return prob

    # ----------------------------------------------------------------- n steps
    def n_step(self, n: int) -> Any:
        """``P^n``, whose ``[i, j]`` entry is ``P(S_{t+n} = j | S_t = i)`` (Chapman-Kolmogorov).

        Dense for a dense chain, CSR for a sparse one (which may fill in).

        >>> MarkovChain([[0, 1], [1, 0]]).n_step(3).tolist()
        [[0.0, 1.0], [1.0, 0.0]]
        """
        if int(n) != n or n < 0:
            raise ValidationError(f"n must be a non-negative integer; got {n}")
        if self.is_sparse:
            return sp.csr_matrix(_stochastic_power(self._csr(), int(n)))
        return _stochastic_power(np.asarray(self.P, dtype=np.float64), int(n))

    def _distribution(self, p0: Any) -> np.ndarray:
        if np.ndim(p0) == 0 or (not isinstance(p0, list | tuple | np.ndarray)):
            d = np.zeros(self.n_states)
            d[self.index(p0)] = 1.0
            return d
        d = np.asarray(p0, dtype=np.float64)
        if d.shape != (self.n_states,):
            raise ValidationError(
                f"a distribution over this chain needs {self.n_states} entries; got {d.shape}"
            )
        if not np.all(np.isfinite(d)) or np.any(d < 0) or abs(d.sum() - 1.0) > 1e-8:
            raise ValidationError(f"p0 must be non-negative and sum to 1; it sums to {d.sum():.6g}")
        return d

    def distribution_after(self, p0: Any, n: int) -> np.ndarray:
        """The distribution of ``S_n`` given that of ``S_0``: ``p0 P^n`` (a row vector).

        ``p0`` is a distribution (length ``n_states``) or a state label (a point mass).

        >>> MarkovChain([[0.5, 0.5], [0.0, 1.0]]).distribution_after(0, 2).tolist()
        [0.25, 0.75]
        """
        d = self._distribution(p0)
        if int(n) != n or n < 0:
            raise ValidationError(f"n must be a non-negative integer; got {n}")
        S, k = self.n_states, int(n)
        if S <= DENSE_RESULT_LIMIT and k * self._csr().nnz > 4 * k.bit_length() * S**3:
            # log2(n) products of P^j (S^3 each) cost less than n vector steps (n may be 10^18)
            return np.asarray(self.n_step(k).T @ d, dtype=np.float64).ravel()
        PT = self._csr().T.tocsr()
        for _ in range(int(n)):
            nxt = PT @ d
            if np.array_equal(nxt, d):  # a fixed point: every later step gives it again
                break
            d = nxt
        return np.asarray(d, dtype=np.float64)

    # ----------------------------------------------------------------- structure
    def communicating_classes(self) -> tuple[CommunicatingClass, ...]:
        """The communicating classes (strongly connected components of the transition graph).

        Sorted by their smallest state index. Each says whether it is recurrent (closed)
        and gives its period.

        >>> classes = MarkovChain([[0.5, 0.5, 0], [0, 0, 1], [0, 1, 0]]).communicating_classes()
        >>> [(c.states, c.recurrent, c.period) for c in classes]
        [((0,), False, 1), ((1, 2), True, 2)]
        """
        cached = getattr(self, "_classes_cache", None)
        if cached is not None:
            return cached  # type: ignore[no-any-return]
        P = self._csr()
        n = self.n_states
        k, comp = csgraph.connected_components(P, directed=True, connection="strong")
        # renumber components by their smallest member
        first = np.full(k, n, dtype=np.int64)
        np.minimum.at(first, comp, np.arange(n))
        order = np.argsort(first)
        rank = np.empty(k, dtype=np.int64)
        rank[order] = np.arange(k)
        comp = rank[comp]
        self._component = comp
        rows = np.repeat(np.arange(n), np.diff(P.indptr))
        cols = P.indices
        leaves = comp[rows] != comp[cols]
        closed = np.ones(k, dtype=bool)
        closed[comp[rows[leaves]]] = False
        periods = self._periods(comp, k, rows[~leaves], cols[~leaves])
        members = np.argsort(comp, kind="stable")
        bounds = np.searchsorted(comp[members], np.arange(k + 1))
        out = []
        for c in range(k):
            idx = members[bounds[c] : bounds[c + 1]]
            out.append(
                CommunicatingClass(
                    states=tuple(self.states[i] for i in idx),
                    indices=tuple(int(i) for i in idx),
                    recurrent=bool(closed[c]),
                    period=int(periods[c]),
                )
            )
        result = tuple(out)
        self._classes_cache = result
        return result

    def _periods(self, comp: np.ndarray, k: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Period of every class at once: BFS levels from one root per class, then gcd.

        For a strongly connected graph with BFS levels ``l``, the period is the gcd of
        ``l[u] + 1 - l[v]`` over its edges ``u -> v``. One BFS from a super-source joined to
        every class's root covers all classes, since only intra-class edges are kept.
        """
        n = self.n_states
        roots = np.full(k, n, dtype=np.int64)
        np.minimum.at(roots, comp, np.arange(n))
        g = sp.csr_matrix(
            (
                np.ones(rows.size + k),
                (np.concatenate([rows, np.full(k, n)]), np.concatenate([cols, roots])),
            ),
            shape=(n + 1, n + 1),
        )
        level = csgraph.shortest_path(g, method="D", unweighted=True, indices=n)[:n] - 1
        self._levels = level  # distance from the class's root: cyclic classes by level mod d
        periods = np.zeros(k, dtype=np.int64)
        if rows.size:
            diff = np.abs(level[rows] + 1 - level[cols]).astype(np.int64)
            ec = comp[rows]
            srt = np.argsort(ec, kind="stable")
            ec, diff = ec[srt], diff[srt]
            starts = np.flatnonzero(np.r_[True, ec[1:] != ec[:-1]])
            periods[ec[starts]] = np.gcd.reduceat(diff, starts)
        return periods

    @property
    def recurrent_states(self) -> tuple[Any, ...]:
        """Labels of the recurrent states (members of closed classes), in index order."""
        return tuple(self.states[i] for i in sorted(self._recurrent_indices()))

    @property
    def transient_states(self) -> tuple[Any, ...]:
        """Labels of the transient states, in index order."""
        rec = set(self._recurrent_indices())
        return tuple(s for i, s in enumerate(self.states) if i not in rec)

    @property
    def absorbing_states(self) -> tuple[Any, ...]:
        """Labels of the absorbing states (``P[i, i] = 1``).

        >>> MarkovChain([[1, 0], [0.5, 0.5]], states=["home", "away"]).absorbing_states
        ('home',)
        """
        return tuple(c.states[0] for c in self.communicating_classes() if c.absorbing)

    def _recurrent_indices(self) -> list[int]:
        return [i for c in self.communicating_classes() if c.recurrent for i in c.indices]

    @property
    def is_irreducible(self) -> bool:
        """One communicating class: every state reaches every other."""
        return len(self.communicating_classes()) == 1

    @property
    def period(self) -> int:
        """The period of the chain: the lcm of its recurrent classes' periods.

        For an irreducible chain, the period of its one class; for a reducible one, the
        smallest ``d`` with ``P^(n + d) = P^n`` on the recurrent classes eventually, as
        QuantEcon and PyDTMC define it.

        >>> MarkovChain([[0, 1, 0], [1, 0, 0], [0, 0, 1]]).period  # periods 2 and 1
        2
        """
        rec = [c.period for c in self.communicating_classes() if c.recurrent]
        return math.lcm(*rec)

    @property
    def is_aperiodic(self) -> bool:
        """Period 1."""
        return self.period == 1

    def cyclic_classes(self, state: Any = None) -> tuple[tuple[Any, ...], ...]:
        """The cyclic classes ``D_0, ..., D_{d-1}`` of a communicating class of period ``d``.

        Every transition from ``D_r`` goes to ``D_{r+1 mod d}``; ``D_0`` holds the class's
        first state. ``state`` picks the class (any of its states); without it the chain
        must be irreducible.

        >>> MarkovChain(np.roll(np.eye(3), 1, axis=1)).cyclic_classes()
        ((0,), (1,), (2,))
        >>> MarkovChain([[0, 0.5, 0.5], [1, 0, 0], [1, 0, 0]]).cyclic_classes()
        ((0,), (1, 2))
        """
        classes = self.communicating_classes()
        if state is None:
            if len(classes) != 1:
                raise ValidationError(
                    f"the chain has {len(classes)} communicating classes; name a state of the "
                    "class whose cyclic classes you want"
                )
            cls = classes[0]
        else:
            i = self.index(state)
            cls = next(c for c in classes if i in c.indices)
        d = cls.period
        if d == 0:
            return (cls.states,)
        idx = np.asarray(cls.indices)
        phase = self._levels[idx].astype(np.int64) % d
        return tuple(tuple(self.states[i] for i in idx[phase == r]) for r in range(d))

    # ----------------------------------------------------------------- stationary
    def stationary_distributions(self, tol: float = STATIONARY_TOL) -> list[np.ndarray]:
        """One stationary distribution per recurrent class: ``pi P = pi``, ``sum pi = 1``.

        Each ``pi`` has ``n_states`` entries and is zero outside its class; every
        stationary distribution of the chain is a mixture of these. A class is solved by
        GTH elimination (:mod:`markovrl.gth`: no subtractions, so even masses of 1e-300
        come out to rounding) when it is small or narrow-banded, otherwise by Krylov and
        sparse LU; whatever ran, each ``pi`` is checked (``pi >= 0``,
        ``||pi P - pi||_1 <= tol``) and a failed check is an :class:`IllConditioned`
        error naming the class's size, band and masses.

        >>> [p.tolist() for p in MarkovChain([[1, 0, 0], [0.5, 0, 0.5], [0, 0, 1]]).stationary_distributions()]
        [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        >>> MarkovChain([[0, 1], [1e-20, 1]]).stationary_distributions()[0].tolist()
        [1e-20, 1.0]
        """
        P = self._csr()
        out = []
        for c in self.communicating_classes():
            if not c.recurrent:
                continue
            idx = np.asarray(c.indices)
            pi = np.zeros(self.n_states)
            pi[idx] = _stationary_of_class(sp.csr_matrix(P[idx][:, idx]), tol)
            out.append(pi)
        return out

    def stationary_distribution(self) -> np.ndarray:
        """The unique stationary distribution (refused when there are several)."""
        return the_stationary_distribution(self.stationary_distributions())

    # ----------------------------------------------------------------- absorption
    def absorption_probabilities(self) -> Absorption:
        """From each transient state, the probability of ending in each recurrent class.

        With ``Q`` the transient-to-transient block and ``R[t, c] = sum_{j in C_c} P[t, j]``,
        the answer is ``B = (I - Q)^{-1} R`` (the fundamental matrix times ``R``).

        Gambler's ruin with a fair coin: from 1 of 3, ruin has probability 2/3.

        >>> P = [[1, 0, 0, 0], [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [0, 0, 0, 1]]
        >>> a = MarkovChain(P).absorption_probabilities()
        >>> a.transient, a.classes
        ((1, 2), ((0,), (3,)))
        >>> a.probabilities.round(4).tolist()
        [[0.6667, 0.3333], [0.3333, 0.6667]]
        """
        classes = [c for c in self.communicating_classes() if c.recurrent]
        rec = self._recurrent_indices()
        trans = np.setdiff1d(np.arange(self.n_states), np.asarray(rec, dtype=np.int64))
        P = self._csr()
        cls_of = np.full(self.n_states, -1, dtype=np.int64)
        for k, c in enumerate(classes):
            cls_of[list(c.indices)] = k
        if trans.size == 0:
            probs = np.zeros((0, len(classes)))
        elif len(classes) == 1:  # a finite chain leaves its transient states surely
            probs = np.ones((trans.size, 1))
        else:
            Pt = P[trans]
            Q = Pt[:, trans]
            # R aggregated by class: (|T|, n) @ (n, k) membership
            member = sp.csr_matrix(
                (np.ones(len(rec)), (np.asarray(rec), cls_of[rec])),
                shape=(self.n_states, len(classes)),
            )
            R = np.asarray((Pt @ member).toarray())
            M = sp.identity(trans.size, format="csr") - Q
            probs = _solve(M, R)
            probs = np.clip(probs, 0.0, 1.0)
        return Absorption(
            transient=tuple(self.states[i] for i in trans),
            classes=tuple(c.states for c in classes),
            probabilities=probs,
        )

    def expected_hitting_times(self, target: Any) -> np.ndarray:
        """``h[i] = E[min{t >= 0 : S_t in target} | S_0 = i]`` for every state.

        ``target`` is a label or a collection of labels; ``h`` is 0 on the target and
        ``inf`` where the target is not reached with probability 1. Elsewhere it solves
        ``h = 1 + P h`` off the target.

        >>> MarkovChain([[0.5, 0.5], [0, 1]]).expected_hitting_times(1).tolist()
        [2.0, 0.0]
        """
        tgt = self._target(target)
        n = self.n_states
        P = self._csr()
        is_t = np.zeros(n, dtype=bool)
        is_t[tgt] = True
        # edges out of the target do not matter: the walk has stopped there
        keep = ~is_t[np.repeat(np.arange(n), np.diff(P.indptr))]
        G = sp.csr_matrix((P.data * keep, P.indices.copy(), P.indptr.copy()), shape=P.shape)
        G.eliminate_zeros()
        reaches = _reachable(G.T.tocsr(), tgt)  # can reach the target
        stuck = np.flatnonzero(~reaches)
        fails = _reachable(G.T.tocsr(), stuck) if stuck.size else np.zeros(n, dtype=bool)
        finite = ~fails & ~is_t
        h = np.full(n, np.inf)
        h[is_t] = 0.0
        idx = np.flatnonzero(finite)
        if idx.size:
            M = sp.identity(idx.size, format="csr") - G[idx][:, idx]
            h[idx] = _solve(M, np.ones(idx.size))
        return h

    # ----------------------------------------------------------------- fundamental matrices
    def _transient_indices(self) -> np.ndarray:
        rec = np.asarray(self._recurrent_indices(), dtype=np.int64)
        return np.setdiff1d(np.arange(self.n_states), rec)

    def _dense_limit(self, m: int, what: str) -> None:
        if m > DENSE_RESULT_LIMIT:
            raise ValidationError(
                f"{what} is a dense {m} x {m} matrix; it is computed for at most "
                f"{DENSE_RESULT_LIMIT} states (use expected_hitting_times or "
                "hitting_probabilities for one target at a time)"
            )

    def fundamental_matrix(self) -> np.ndarray:
        """``N = (I - Q)^{-1}``, ``Q`` the transient-to-transient block (an absorbing chain).

        ``N[i, j]`` is the expected number of visits to transient state ``j`` (counting
        time 0) from transient state ``i``, rows and columns in the order of
        :attr:`transient_states` (Grinstead & Snell, Theorem 11.4). The drunkard's walk
        on 0..4, absorbing at 0 and 4:

        >>> P = [[1, 0, 0, 0, 0], [.5, 0, .5, 0, 0], [0, .5, 0, .5, 0], [0, 0, .5, 0, .5], [0, 0, 0, 0, 1]]
        >>> (MarkovChain(P).fundamental_matrix() * 2).round(12).tolist()
        [[3.0, 2.0, 1.0], [2.0, 4.0, 2.0], [1.0, 2.0, 3.0]]
        """
        trans = self._transient_indices()
        if trans.size == 0:
            raise ValidationError("the chain has no transient states, so no fundamental matrix N")
        self._dense_limit(trans.size, "the fundamental matrix N")
        Q = self._csr()[trans][:, trans]
        M = sp.identity(trans.size, format="csr") - Q
        return _solve(M, np.eye(trans.size))

    def expected_time_to_absorption(self) -> np.ndarray:
        """``t = N 1``: the expected number of steps from each transient state until the
        chain enters a recurrent class (Grinstead & Snell, Theorem 11.5), in the order of
        :attr:`transient_states`.

        >>> P = [[1, 0, 0, 0, 0], [.5, 0, .5, 0, 0], [0, .5, 0, .5, 0], [0, 0, .5, 0, .5], [0, 0, 0, 0, 1]]
        >>> MarkovChain(P).expected_time_to_absorption().round(12).tolist()
        [3.0, 4.0, 3.0]
        """
        trans = self._transient_indices()
        if trans.size == 0:
            return np.zeros(0)
        Q = self._csr()[trans][:, trans]
        return _solve(sp.identity(trans.size, format="csr") - Q, np.ones(trans.size))

    def ergodic_fundamental_matrix(self) -> np.ndarray:
        """``Z = (I - P + 1 pi)^{-1}`` of an irreducible chain (Kemeny & Snell; Grinstead &
        Snell, section 11.5), ``pi`` its stationary distribution as a row.

        >>> oz = MarkovChain([[.5, .25, .25], [.5, 0, .5], [.25, .25, .5]], states=list("RNS"))
        >>> (oz.ergodic_fundamental_matrix() * 75).round(9).tolist()
        [[86.0, 3.0, -14.0], [6.0, 63.0, 6.0], [-14.0, 3.0, 86.0]]
        """
        if not self.is_irreducible:
            raise ValidationError(
                f"Z needs an irreducible chain; this one has {len(self.communicating_classes())} "
                "communicating classes"
            )
        n = self.n_states
        self._dense_limit(n, "the fundamental matrix Z")
        pi = self.stationary_distribution()
        A = np.eye(n) - self.dense() + np.outer(np.ones(n), pi)
        return _solve(A, np.eye(n))

    def mean_first_passage_times(self) -> np.ndarray:
        """``M[i, j] = E[min{t >= 0 : S_t = j} | S_0 = i]``, ``0`` on the diagonal.

        For an irreducible chain ``m_ij = (z_jj - z_ij) / pi_j`` from :meth:`ergodic_fundamental_matrix`
        (Grinstead & Snell, Theorem 11.16); otherwise column ``j`` is
        :meth:`expected_hitting_times` of ``j``, ``inf`` where ``j`` may never be reached.
        The Land of Oz (Grinstead & Snell, Example 11.24):

        >>> oz = MarkovChain([[.5, .25, .25], [.5, 0, .5], [.25, .25, .5]], states=list("RNS"))
        >>> (oz.mean_first_passage_times() * 3).round(9).tolist()
        [[0.0, 12.0, 10.0], [8.0, 0.0, 8.0], [10.0, 12.0, 0.0]]
        """
        n = self.n_states
        self._dense_limit(n, "the mean first passage matrix")
        if not self.is_irreducible:
            return np.column_stack([self.expected_hitting_times(s) for s in self.states])
        Z = self.ergodic_fundamental_matrix()
        pi = self.stationary_distribution()
        # a tiny pi_j would amplify the rounding of z_jj - z_ij: solve for that column
        tiny = pi < 1e-100
        with np.errstate(all="ignore"):
            M = (np.diag(Z)[None, :] - Z) / np.where(tiny, 1.0, pi)[None, :]
        for j in np.flatnonzero(tiny):
            M[:, j] = self.expected_hitting_times(self.states[j])
        np.fill_diagonal(M, 0.0)
        return np.asarray(M)

    def mean_recurrence_times(self) -> np.ndarray:
        """``r_i = E[min{t >= 1 : S_t = i} | S_0 = i]``: ``1 / pi_i`` on a recurrent class
        (Kac), ``inf`` for a transient state (it may never return).

        >>> oz = MarkovChain([[.5, .25, .25], [.5, 0, .5], [.25, .25, .5]], states=list("RNS"))
        >>> oz.mean_recurrence_times().round(12).tolist()
        [2.5, 5.0, 2.5]
        """
        r = np.full(self.n_states, np.inf)
        for pi in self.stationary_distributions():
            on = pi > 0
            r[on] = 1.0 / pi[on]
        return r

    def _target(self, target: Any) -> np.ndarray:
        if isinstance(target, list | tuple | set | frozenset | np.ndarray):
            tgt = np.unique(np.asarray([self.index(t) for t in target], dtype=np.int64))
        else:
            tgt = np.asarray([self.index(target)], dtype=np.int64)
        if tgt.size == 0:
            raise ValidationError("target must name at least one state")
        return tgt

    def hitting_probabilities(self, target: Any) -> np.ndarray:
        """``h[i] = P(S_t in target for some t >= 0 | S_0 = i)`` for every state.

        ``h`` is 1 on the target and 0 where no path leads there; elsewhere it solves
        ``h = P h`` with those boundary values (the minimal non-negative solution, as in
        Norris, Theorem 1.3.2). The drunkard's walk, from 1, reaches 4 with probability 1/4:

        >>> P = [[1, 0, 0, 0, 0], [.5, 0, .5, 0, 0], [0, .5, 0, .5, 0], [0, 0, .5, 0, .5], [0, 0, 0, 0, 1]]
        >>> MarkovChain(P).hitting_probabilities(4).round(12).tolist()
        [0.0, 0.25, 0.5, 0.75, 1.0]
        """
        tgt = self._target(target)
        n = self.n_states
        P = self._csr()
        is_t = np.zeros(n, dtype=bool)
        is_t[tgt] = True
        reaches = _reachable(P.T.tocsr(), tgt)
        h = np.zeros(n)
        h[is_t] = 1.0
        idx = np.flatnonzero(reaches & ~is_t)
        if idx.size:
            # every state of idx leaks towards the target, so I - Q is non-singular
            Q = P[idx][:, idx]
            b = np.asarray(P[idx][:, tgt].sum(axis=1)).ravel()
            h[idx] = np.clip(_solve(sp.identity(idx.size, format="csr") - Q, b), 0.0, 1.0)
        return h

    def expected_visits(self) -> np.ndarray:
        """``V[i, j] = E[number of t >= 0 with S_t = j | S_0 = i]``.

        ``N[i, j]`` (:meth:`fundamental_matrix`) for transient ``j`` from transient ``i``;
        ``inf`` for a recurrent ``j`` that ``i`` can reach (a recurrent state, once hit, is
        visited infinitely often); 0 where ``j`` cannot be reached.

        >>> MarkovChain([[0.5, 0.5], [0, 1]]).expected_visits().tolist()
        [[2.0, inf], [0.0, inf]]
        """
        n = self.n_states
        self._dense_limit(n, "the expected-visits matrix")
        V = np.zeros((n, n))
        trans = self._transient_indices()
        if trans.size:
            V[np.ix_(trans, trans)] = self.fundamental_matrix()
        PT = self._csr().T.tocsr()
        for c in self.communicating_classes():
            if c.recurrent:
                reach = _reachable(PT, np.asarray(c.indices))
                V[np.ix_(np.flatnonzero(reach), np.asarray(c.indices))] = np.inf
        return V

    def classification(self) -> dict[str, Any]:
        """A plain summary (JSON-ready) of classes, recurrence, absorption and periods."""
        return {
            "classes": [
                {"states": list(c.states), "recurrent": c.recurrent, "period": c.period}
                for c in self.communicating_classes()
            ],
            "recurrent_states": list(self.recurrent_states),
            "transient_states": list(self.transient_states),
            "absorbing_states": list(self.absorbing_states),
            "irreducible": self.is_irreducible,
        }
