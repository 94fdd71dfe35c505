"""Markov chains: the Markov property and the state transition matrix (text sections 1.1-1.2).

A Markov chain is a transition matrix ``P`` whose entry ``P[i, j]`` is
``P(S_{t+1} = j | S_t = i)``: rows are "from", columns are "to", and every row sums to 1
(the text's property ``sum_k p_ik = 1``). This module validates such matrices with
errors that name each offending row and its sum, samples random walks, and analyses the
chain (n-step matrices, stationary distributions, classes, absorption, hitting times).
The row check here is shared with :mod:`markovrl.mdp`, whose ``P(s' | s, a)`` rows obey
the same law.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from markovrl.errors import InvalidTransitionMatrix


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


def describe_bad_rows(
    sums: np.ndarray, bad: np.ndarray, label: Callable[[int], str], what: str, limit: int = 10
) -> str:
    """One message listing the rows ``bad`` (indices), each with its label and sum."""
    parts = [f"{label(int(i))} sums to {sums[i]:.6g}, not 1" for i in bad[:limit]]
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
