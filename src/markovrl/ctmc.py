"""Continuous-time Markov chains from a generator matrix ``Q`` (the text's chains, in continuous time).

A continuous-time chain on finitely many states is given by its generator ``Q``:
``Q[i, j] >= 0`` is the rate of jumping from ``i`` to ``j != i``, and each row sums to 0
(``Q[i, i] = -sum_{j != i} Q[i, j]``, minus the rate of leaving ``i``). Its transition
matrix over a time ``t`` is ``P(t) = expm(Q t)``; it holds in ``i`` for an exponential
time of rate ``-Q[i, i]`` and then jumps as its *embedded jump chain* says,
``J[i, j] = Q[i, j] / -Q[i, i]`` (an absorbing state, ``Q[i, i] = 0``, keeps ``J[i, i] = 1``).
A stationary distribution solves ``pi Q = 0``: it is that of the *uniformised* chain
``I + Q / lambda`` for any ``lambda >= max_i -Q[i, i]``, which is how it is computed here
(by :meth:`MarkovChain.stationary_distributions`, so by GTH where the class allows, which
reads only the off-diagonal rates). Communicating classes are those of the same chain.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from markovrl.chainfile import read_chain_file
from markovrl.errors import ChainFileError, InvalidTransitionMatrix, ValidationError
from markovrl.markov import CommunicatingClass, MarkovChain, row_sum_tolerance

__all__ = ["ContinuousTimeMarkovChain"]


class ContinuousTimeMarkovChain:
    """A finite continuous-time Markov chain with generator ``Q``.

    Args:
        Q: the generator (nested list, numpy array or scipy sparse matrix): square,
            finite, off-diagonal entries ``>= 0``, every row summing to 0 within a
            tolerance relative to the row's largest rate.
        states: labels of the states (default ``0 .. n-1``).

    Raises:
        InvalidTransitionMatrix: naming each offending row or entry.

    >>> c = ContinuousTimeMarkovChain([[-3, 3], [4, -4]])
    >>> c.stationary_distribution().round(12).tolist()  # (4/7, 3/7)
    [0.571428571429, 0.428571428571]
    >>> c.embedded_chain().dense().tolist()
    [[0.0, 1.0], [1.0, 0.0]]
    """

    def __init__(self, Q: Any, states: Sequence[Any] | None = None):
        Qd = Q.toarray() if sp.issparse(Q) else Q
        try:
            raw = np.asarray(Qd)
        except ValueError as exc:
            raise InvalidTransitionMatrix(f"Q is not a rectangular matrix: {exc}") from None
        if raw.dtype == object or not (np.issubdtype(raw.dtype, np.number) or raw.dtype == bool):
            raise InvalidTransitionMatrix(f"Q must hold numbers; got dtype {raw.dtype}")
        G = np.array(raw, dtype=np.float64)
        if G.ndim != 2 or G.shape[0] != G.shape[1] or G.shape[0] == 0:
            raise InvalidTransitionMatrix(f"Q must be a non-empty square matrix; got {G.shape}")
        n = G.shape[0]
        labels = tuple(range(n)) if states is None else tuple(states)
        if len(labels) != n:
            raise InvalidTransitionMatrix(f"{len(labels)} state labels for a {n}x{n} generator")
        if len(set(labels)) != n:
            raise InvalidTransitionMatrix(f"state labels must be distinct; got {list(labels)}")
        self.states = labels
        if not np.all(np.isfinite(G)):
            r, c = np.argwhere(~np.isfinite(G))[0]
            raise InvalidTransitionMatrix(
                f"Q has NaN or infinite rates: {self._row(int(r))}, column {int(c) + 1}"
            )
        off = G.copy()
        np.fill_diagonal(off, 0.0)
        neg = np.argwhere(off < 0)
        if neg.size:
            r, c = neg[0]
            raise InvalidTransitionMatrix(
                f"Q's off-diagonal rates must be >= 0: {self._row(int(r))}, column {int(c) + 1} "
                f"is {G[r, c]:.6g}" + (f" (and {len(neg) - 1} more)" if len(neg) > 1 else "")
            )
        out_rate = off.sum(axis=1)
        sums = G.sum(axis=1)
        scale = np.maximum(np.maximum(out_rate, np.abs(np.diag(G))), 1.0)
        tol = row_sum_tolerance(np.float64, n)
        bad = np.flatnonzero(np.abs(sums) > tol * scale)
        if bad.size:
            parts = [f"{self._row(int(i))} sums to {sums[i]:.6g}" for i in bad[:10]]
            more = f" (and {bad.size - 10} more rows)" if bad.size > 10 else ""
            raise InvalidTransitionMatrix(
                "every row of a generator Q must sum to 0: " + "; ".join(parts) + more
            )
        self.Q = G
        self.n_states = n
        self._out_rate = out_rate

    @classmethod
    def from_file(cls, path: Any, states: Sequence[Any] | None = None) -> ContinuousTimeMarkovChain:
        """Read a generator from CSV or JSON (key ``"Q"``), as :mod:`markovrl.chainfile` says."""
        matrix, labels = read_chain_file(path, key="Q")
        try:
            return cls(matrix, states=states if states is not None else labels)
        except InvalidTransitionMatrix as exc:
            raise ChainFileError(f"{path}: {exc}") from None

    def _row(self, i: int) -> str:
        label = self.states[i]
        same = isinstance(label, int | np.integer) and int(label) == i + 1
        return f"row {i + 1}" if same else f"row {i + 1} (state {label})"

    def index(self, state: Any) -> int:
        """The 0-based index of the state labelled ``state``."""
        return self.uniformized().index(state)

    def transition_matrix(self, t: float) -> np.ndarray:
        """``P(t) = expm(Q t)``: ``P(t)[i, j] = P(S_t = j | S_0 = i)`` (rows sum to 1).

        >>> c = ContinuousTimeMarkovChain([[-1, 1], [2, -2]])
        >>> P = c.transition_matrix(0.5)  # a two-state chain: exp(-3 t) mixing
        >>> bool(np.isclose(P[0, 1], (1 - np.exp(-1.5)) / 3))
        True
        """
        t = float(t)
        if not np.isfinite(t) or t < 0:
            raise ValidationError(f"t must be a finite time >= 0; got {t}")
        P = scipy.linalg.expm(self.Q * t)
        P = np.clip(P, 0.0, None)
        return np.asarray(P / P.sum(axis=1, keepdims=True))

    def embedded_chain(self) -> MarkovChain:
        """The jump chain ``J[i, j] = Q[i, j] / -Q[i, i]``; an absorbing state stays put."""
        J = self.Q.copy()
        np.fill_diagonal(J, 0.0)
        rate = self._out_rate
        moving = rate > 0
        J[moving] /= rate[moving, None]
        J[~moving] = 0.0
        J[np.flatnonzero(~moving), np.flatnonzero(~moving)] = 1.0
        return MarkovChain(J, states=self.states)

    def uniformized(self, rate: float | None = None) -> MarkovChain:
        """``I + Q / lambda``: the chain observed at the events of a Poisson clock of rate
        ``lambda`` (default twice the largest exit rate, so every state keeps a self-loop
        and the chain is aperiodic); same stationary distributions and classes as ``Q``."""
        lam = 2.0 * float(self._out_rate.max()) if rate is None else float(rate)
        if rate is not None and lam < float(self._out_rate.max()):
            raise ValidationError(
                f"a uniformisation rate must be >= the largest exit rate {self._out_rate.max():.6g}"
            )
        if lam <= 0:
            return MarkovChain(np.eye(self.n_states), states=self.states)
        U = self.Q / lam
        np.fill_diagonal(U, 0.0)
        np.fill_diagonal(U, np.clip(1.0 - U.sum(axis=1), 0.0, None))
        return MarkovChain(U, states=self.states)

    def communicating_classes(self) -> tuple[CommunicatingClass, ...]:
        """The communicating classes (periods are those of the uniformised chain: 1)."""
        return self.uniformized().communicating_classes()

    def stationary_distributions(self) -> list[np.ndarray]:
        """One ``pi`` per recurrent class with ``pi Q = 0``, ``sum pi = 1``."""
        return self.uniformized().stationary_distributions()

    def stationary_distribution(self) -> np.ndarray:
        """The unique stationary distribution (refused when there are several)."""
        return self.uniformized().stationary_distribution()
