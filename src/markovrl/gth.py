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
"""

from __future__ import annotations

import numpy as np
from numba import njit

from markovrl.errors import InvalidTransitionMatrix

__all__ = ["gth_solve", "gth_solve_banded", "gth_solve_reference", "to_band"]

# Back substitution starts from x_0 = 1; where the masses grow (a chain drifting up, pi_k
# geometric) the partial solution is scaled down whenever it passes _BIG, so nothing
# overflows and the entries that underflow are those below 1e-308 of the largest.
_BIG = 1e200
_SMALL = 1e-200


def _checked(A: np.ndarray) -> np.ndarray:
    M = np.array(A, dtype=np.float64, copy=True)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] == 0:
        raise InvalidTransitionMatrix(f"GTH needs a non-empty square matrix; got {M.shape}")
    return M


def _reducible(k: int) -> InvalidTransitionMatrix:
    return InvalidTransitionMatrix(
        f"GTH needs an irreducible chain: state {k} (0-based) cannot reach any state before it "
        "once the later ones are censored (or its rates underflow to 0)"
    )


def gth_solve_reference(A: np.ndarray) -> np.ndarray:
    """The stationary distribution of the irreducible chain with off-diagonal rates ``A``.

    ``A`` is a transition matrix or a generator (only its off-diagonal entries are read).
    Plain numpy, one rank-one update per eliminated state.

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
def _gth_dense(M: np.ndarray, x: np.ndarray) -> int:  # pragma: no cover - compiled
    n = M.shape[0]
    for k in range(n - 1, 0, -1):
        s = 0.0
        for j in range(k):
            s += M[k, j]
        if not s > 0.0:
            return k
        for i in range(k):
            M[i, k] /= s
        for i in range(k):
            a = M[i, k]
            if a != 0.0:
                for j in range(k):
                    M[i, j] += a * M[k, j]
    x[0] = 1.0
    for k in range(1, n):
        acc = 0.0
        for i in range(k):
            acc += x[i] * M[i, k]
        x[k] = acc
        if acc > _BIG:  # growing masses: rescale so that x never overflows
            for i in range(k + 1):
                x[i] *= _SMALL
    return -1


def gth_solve(A: np.ndarray) -> np.ndarray:
    """:func:`gth_solve_reference`, compiled: the stationary distribution of ``A``.

    >>> gth_solve(np.array([[0.0, 1.0], [1e-20, 1.0]])).tolist()  # pi_0 = 1e-20 pi_1
    [1e-20, 1.0]
    """
    M = _checked(A)
    x = np.empty(M.shape[0])
    bad = _gth_dense(M, x)
    if bad >= 0:
        raise _reducible(bad)
    with np.errstate(all="ignore"):  # a rate below 1e-308 overflows: the caller's check sees it
        return x / x.sum()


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
