"""Stationary distributions by GTH elimination (text section 1.2: ``pi P = pi``).

The Grassmann-Taksar-Heyman algorithm finds the stationary distribution of an
irreducible chain by censoring its states one at a time: removing state ``k`` sends each
path through ``k`` straight on to where it would go next, so the censored chain on the
remaining states keeps their stationary masses in the same ratios. Only sums, products
and quotients of non-negative numbers occur (the diagonal of ``P`` is never read, and no
``1 - p`` is ever formed), so every entry of ``pi``, even one of 1e-300, comes out to a
few units of rounding in relative terms however ill-conditioned ``I - P`` is.

Eliminating state ``k`` (from the last down to the second), with
``s_k = sum_{j<k} A[k, j]`` the censored chain's rate of leaving ``k`` for the states
left: ``A[i, k] /= s_k`` and ``A[i, j] += A[i, k] A[k, j]`` for ``i, j < k``. Back
substitution then gives ``x_0 = 1``, ``x_k = sum_{i<k} x_i A[i, k]`` (flow into ``k``
equals flow out), and ``pi = x / sum x``. (QuantEcon's ``gth_solve`` is the same
algorithm eliminating from the first state; the two orders give the same ``pi``.)

Three versions: :func:`gth_solve` (compiled, dense, ``n^3/3`` multiply-adds),
:func:`gth_solve_banded` (compiled, for a matrix whose non-zeros lie within ``w`` of the
diagonal: elimination keeps the band, so it costs ``n w^2``; a birth-death chain of
10^6 states is a band of width 1) and :func:`gth_solve_reference` (plain numpy, the
readable statement the compiled ones are tested against).

Two speed tricks sit behind :func:`gth_solve`, each tested against the reference. Any
order of elimination censors to the same ``pi``, so :func:`markowitz_order` picks one that
keeps a sparse chain sparse for as long as it can (each step censors the state whose
in-degree times out-degree, the fill it can create, is least), and the states eliminated
while the rest is still sparse skip their zeros. The dense rest is eliminated in panels
of ``_PANEL`` states: within a panel only the panel's own block is updated, with each
panel row's total rate to the states below the panel carried as one number (censoring
state ``k`` adds ``A[i, k] r_k`` to row ``i``'s total ``r_i``, so ``s_k`` is known without
updating the row); the rest of the panel's rows and columns then follow from two
triangular solves and the states below it from one matrix product. The triangular
matrices hold ``-A`` off the diagonal, so the solves add non-negative terms as the plain
loop does, and the product sums non-negative terms: no difference of two rates is ever
formed, and the accuracy argument above still holds.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import scipy.linalg as sla
from numba import njit

from markovrl.errors import InvalidTransitionMatrix

__all__ = [
    "gth_solve",
    "gth_solve_banded",
    "gth_solve_reference",
    "markowitz_order",
    "to_band",
]

# Back substitution starts from x_0 = 1; where the masses grow (a chain drifting up, pi_k
# geometric) the partial solution is scaled down whenever it passes _BIG, so nothing
# overflows and the entries that underflow are those below 1e-308 of the largest.
_BIG = 1e200
_SMALL = 1e-200
# States per panel of the blocked elimination; a dense part of at most two panels is
# eliminated state by state.
_PANEL = 96
# markowitz_order stops choosing once the states left are this dense (their off-diagonal
# non-zeros over m (m - 1)): past it every order fills in alike.
_DENSE_AT = 0.3


def _checked(A: Any, overwrite: bool = False) -> np.ndarray:
    import scipy.sparse as sp

    if sp.issparse(A):  # GTH fills the matrix in: it works on a dense copy
        return _checked(A.toarray(), overwrite=True)
    ours = overwrite and isinstance(A, np.ndarray) and A.dtype == np.float64
    ours = ours and A.flags.c_contiguous and A.flags.writeable
    M = A if ours else np.array(A, dtype=np.float64, copy=True)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] == 0:
        raise InvalidTransitionMatrix(f"GTH needs a non-empty square matrix; got {M.shape}")
    return M


def _reducible(k: int) -> InvalidTransitionMatrix:
    return InvalidTransitionMatrix(
        f"GTH needs an irreducible chain: state {k} (0-based) cannot reach any state before it "
        "once the later ones are censored (or its rates underflow to 0)"
    )


def gth_solve_reference(A: Any) -> np.ndarray:
    """The stationary distribution of the irreducible chain with off-diagonal rates ``A``.

    ``A`` is a transition matrix or a generator (only its off-diagonal entries are read),
    dense or scipy sparse. Plain numpy, one rank-one update per eliminated state.

    >>> gth_solve_reference(np.array([[0.4, 0.6], [0.2, 0.8]])).round(15).tolist()
    [0.25, 0.75]
    """
    M = _checked(A)
    n = M.shape[0]
    for k in range(n - 1, 0, -1):
        s = M[k, :k].sum()
        if not s > 0:
            raise _reducible(k)
        M[:k, k] /= s
        M[:k, :k] += np.outer(M[:k, k], M[k, :k])
    x = np.empty(n)
    x[0] = 1.0
    for k in range(1, n):
        x[k] = x[:k] @ M[:k, k]
        if x[k] > _BIG:
            x[: k + 1] *= _SMALL
    return x / x.sum()


@njit(cache=True)
def _eliminate(M: np.ndarray, lo: int, hi: int) -> int:  # pragma: no cover - compiled
    """Censor states ``hi - 1`` down to ``max(lo, 1)`` of ``M`` one at a time, in place.

    Returns the first state with no rate left to the states before it, or -1. The zeros
    of row ``k`` are skipped: adding ``a * 0`` changes no entry, so the result is the
    plain loop's, bit for bit."""
    nz = np.empty(M.shape[0], dtype=np.int64)
    for k in range(hi - 1, max(lo, 1) - 1, -1):
        s = 0.0
        c = 0
        for j in range(k):
            v = M[k, j]
            if v != 0.0:
                s += v
                nz[c] = j
                c += 1
        if not s > 0.0:
            return k
        for i in range(k):
            M[i, k] /= s
        for i in range(k):
            a = M[i, k]
            if a != 0.0:
                if 4 * c >= k:  # a dense row: the contiguous loop is faster
                    for j in range(k):
                        M[i, j] += a * M[k, j]
                else:
                    for q in range(c):
                        M[i, nz[q]] += a * M[k, nz[q]]
    return -1


@njit(cache=True)
def _panel(
    M: np.ndarray, lo: int, hi: int, r: np.ndarray, s: np.ndarray
) -> int:  # pragma: no cover - compiled
    """Censor states ``hi - 1`` down to ``lo`` within the block ``M[lo:hi, lo:hi]``.

    ``r[i - lo]`` enters as row ``i``'s total rate to the states below ``lo`` and is kept
    current; ``s`` receives each state's ``s_k``. Returns the first state with nothing
    left to leave by, or -1."""
    for k in range(hi - 1, lo - 1, -1):
        acc = r[k - lo]
        for j in range(lo, k):
            acc += M[k, j]
        if not acc > 0.0:
            return k
        s[k - lo] = acc
        for i in range(lo, k):
            M[i, k] /= acc
        for i in range(lo, k):
            a = M[i, k]
            if a != 0.0:
                for j in range(lo, k):
                    M[i, j] += a * M[k, j]
                r[i - lo] += a * r[k - lo]
    return -1


def _eliminate_blocked(M: np.ndarray, hi: int) -> int:
    """Censor states ``hi - 1`` down to 1 panel by panel (the module docstring), in place."""
    while hi - _PANEL > _PANEL:
        lo = hi - _PANEL
        outward = M[lo:hi, :lo].copy()  # the panel rows' rates to the states below it
        s = np.empty(hi - lo)
        bad = _panel(M, lo, hi, outward.sum(axis=1), s)
        if bad >= 0:
            return bad
        B = M[lo:hi, lo:hi]
        # row k of the panel, when k is censored: its own rates plus those it inherited
        # from the panel states above it, X = A + U X with U the panel's scaled columns
        X = sla.solve_triangular(
            -np.triu(B, 1), outward, lower=False, unit_diagonal=True, check_finite=False
        )
        # column k for the states below, scaled by s_k: Y (diag(s) - W) = A, with W the
        # panel rows' own rates to panel states below them
        L = -np.tril(B, -1)
        L[np.diag_indices_from(L)] = s
        Y = sla.solve_triangular(L, M[:lo, lo:hi].T, trans="T", lower=True, check_finite=False)
        M[:lo, lo:hi] = Y.T
        M[:lo, :lo] += Y.T @ X
        hi = lo
    return _eliminate(M, 1, hi)


@njit(cache=True)
def _back_substitute(M: np.ndarray, x: np.ndarray) -> None:  # pragma: no cover - compiled
    """``x_0 = 1``, ``x_k = sum_{i<k} x_i A[i, k]`` from the censored, scaled columns."""
    x[0] = 1.0
    for k in range(1, M.shape[0]):
        acc = 0.0
        for i in range(k):
            acc += x[i] * M[i, k]
        x[k] = acc
        if acc > _BIG:  # growing masses: rescale so that x never overflows
            for i in range(k + 1):
                x[i] *= _SMALL


def gth_solve(A: Any, dense: int | None = None, overwrite_a: bool = False) -> np.ndarray:
    """:func:`gth_solve_reference`, compiled: the stationary distribution of ``A``.

    States ``dense`` and beyond (none by default) are censored first, one at a time,
    skipping zeros: the order :func:`markowitz_order` returns keeps them sparse. The
    first ``dense`` states are censored in panels. With ``overwrite_a`` a writeable float64
    C-ordered ``A`` is worked on in place (as scipy.linalg's flag of that name).

    >>> gth_solve(np.array([[0.0, 1.0], [1e-20, 1.0]])).tolist()  # pi_0 = 1e-20 pi_1
    [1e-20, 1.0]
    """
    M = _checked(A, overwrite_a)
    n = M.shape[0]
    core = n if dense is None else min(max(int(dense), 1), n)
    bad = _eliminate(M, core, n)
    if bad < 0:
        bad = _eliminate_blocked(M, core)
    if bad >= 0:
        raise _reducible(bad)
    x = np.empty(n)
    _back_substitute(M, x)
    with np.errstate(all="ignore"):  # a rate below 1e-308 overflows: the caller's check sees it
        return x / x.sum()


@njit(cache=True)
def _markowitz(
    indptr: np.ndarray, indices: np.ndarray, n: int, dense_at: float
) -> tuple[np.ndarray, int]:  # pragma: no cover - compiled
    # out_of[i, j]: a rate i -> j among the states left; into[j, i] the same, by column
    out_of = np.zeros((n, n), dtype=np.bool_)
    into = np.zeros((n, n), dtype=np.bool_)
    n_out = np.zeros(n, dtype=np.int64)
    n_in = np.zeros(n, dtype=np.int64)
    for i in range(n):  # the rates of a canonical CSR matrix: each (i, j) once
        for j in indices[indptr[i] : indptr[i + 1]]:
            if j != i:
                out_of[i, j] = into[j, i] = True
                n_out[i] += 1
                n_in[j] += 1
    edges = n_out.sum()
    alive = np.ones(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.int64)
    succ = np.empty(n, dtype=np.int64)
    for step in range(n):
        left = n - step
        if edges >= dense_at * left * (left - 1):  # the rest, last first: natural order
            q = step
            for v in range(n - 1, -1, -1):
                if alive[v]:
                    order[q] = v
                    q += 1
            return order, left
        best, k = -1, -1
        for v in range(n):
            if alive[v] and (best < 0 or n_in[v] * n_out[v] < best):
                best, k = n_in[v] * n_out[v], v
        order[step] = k
        alive[k] = False
        c = 0
        for j in range(n):
            if out_of[k, j]:
                out_of[k, j] = into[j, k] = False
                n_in[j] -= 1
                edges -= 1
                succ[c] = j
                c += 1
        for i in range(n):
            if into[k, i]:
                into[k, i] = out_of[i, k] = False
                n_out[i] -= 1
                edges -= 1
                for q in range(c):  # i now reaches each successor of k directly
                    j = succ[q]
                    if j != i and not out_of[i, j]:
                        out_of[i, j] = into[j, i] = True
                        n_out[i] += 1
                        n_in[j] += 1
                        edges += 1
    return order, 0


def markowitz_order(A: object) -> tuple[np.ndarray, int]:
    """An order for :func:`gth_solve` that keeps a sparse matrix's fill small.

    Returns ``(perm, dense)``: ``gth_solve(A[perm][:, perm], dense)`` censors states in
    the order ``perm[::-1]``, each the state whose in-degree times out-degree among those
    left is least, until the states left are dense; they are the first ``dense`` of
    ``perm``. ``A`` is a dense or scipy sparse square matrix (its pattern is what counts).

    >>> markowitz_order(np.roll(np.eye(8), 1, axis=1))  # a cycle: censor 0 to 3, then dense
    (array([4, 5, 6, 7, 3, 2, 1, 0]), 4)
    """
    import scipy.sparse as sp

    shape = np.shape(cast(Any, A))  # a scipy matrix's own shape, or an array's
    if len(shape) != 2 or shape[0] != shape[1]:
        raise InvalidTransitionMatrix(f"an elimination order needs a square matrix; got {shape}")
    C = sp.csr_matrix(A, copy=True)  # its stored zeros and duplicates go, not the caller's
    C.sum_duplicates()
    C.eliminate_zeros()
    n = C.shape[0]
    order, dense = _markowitz(C.indptr.astype(np.int64), C.indices.astype(np.int64), n, _DENSE_AT)
    return np.ascontiguousarray(order[::-1]), int(dense)


def to_band(A: object, width: int) -> np.ndarray:
    """Band storage ``B[i, w + j - i] = A[i, j]`` for ``|i - j| <= w`` (``A`` sparse or dense)."""
    import scipy.sparse as sp

    C = sp.coo_matrix(A)
    n = C.shape[0]
    off = C.col - C.row
    if off.size and int(np.abs(off).max()) > width:
        raise InvalidTransitionMatrix(f"the matrix has entries outside a band of width {width}")
    B = np.zeros((n, 2 * width + 1))
    np.add.at(B, (C.row, width + off), C.data)
    return B


@njit(cache=True)
def _gth_band(B: np.ndarray, w: int, x: np.ndarray) -> int:  # pragma: no cover - compiled
    n = B.shape[0]
    for k in range(n - 1, 0, -1):
        lo = max(0, k - w)
        s = 0.0
        for j in range(lo, k):
            s += B[k, w + j - k]
        if not s > 0.0:
            return k
        for i in range(lo, k):
            B[i, w + k - i] /= s
        for i in range(lo, k):
            a = B[i, w + k - i]
            if a != 0.0:
                for j in range(lo, k):
                    B[i, w + j - i] += a * B[k, w + j - k]
    x[0] = 1.0
    for k in range(1, n):
        acc = 0.0
        for i in range(max(0, k - w), k):
            acc += x[i] * B[i, w + k - i]
        x[k] = acc
        if acc > _BIG:
            for i in range(k + 1):
                x[i] *= _SMALL
    return -1


def gth_solve_banded(B: np.ndarray, width: int) -> np.ndarray:
    """GTH on a band matrix stored as by :func:`to_band`: ``n w^2`` work, ``n w`` memory.

    >>> import scipy.sparse as sp
    >>> P = sp.diags([[0.5, 0.0], [0.5], [1.0]], [0, 1, -1])  # 0 -> 1 w.p. 1/2, 1 -> 0
    >>> gth_solve_banded(to_band(P, 1), 1).round(12).tolist()
    [0.666666666667, 0.333333333333]
    """
    M = np.array(B, dtype=np.float64, copy=True)
    if M.ndim != 2 or M.shape[1] != 2 * width + 1 or M.shape[0] == 0:
        raise InvalidTransitionMatrix(
            f"band storage of width {width} needs shape (n, {2 * width + 1})"
        )
    x = np.empty(M.shape[0])
    bad = _gth_band(M, int(width), x)
    if bad >= 0:
        raise _reducible(bad)
    with np.errstate(all="ignore"):  # a rate below 1e-308 overflows: the caller's check sees it
        return x / x.sum()
