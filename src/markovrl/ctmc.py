"""Continuous-time Markov chains from a generator matrix ``Q`` (the text's chains, in continuous time).

A continuous-time chain on finitely many states is given by its generator ``Q``:
``Q[i, j] >= 0`` is the rate of jumping from ``i`` to ``j != i``, and each row sums to 0
(``Q[i, i] = -sum_{j != i} Q[i, j]``, minus the rate of leaving ``i``). Its transition
matrix over a time ``t`` is ``P(t) = expm(Q t)``; it holds in ``i`` for an exponential
time of rate ``-Q[i, i]`` and then jumps as its *embedded jump chain* says,
``J[i, j] = Q[i, j] / -Q[i, i]`` (an absorbing state, ``Q[i, i] = 0``, keeps ``J[i, i] = 1``).
A stationary distribution solves ``pi Q = 0``. It is that of the *uniformised* chain
``I + Q / lambda`` for any ``lambda >= max_i -Q[i, i]``, and equally the jump chain's
``nu`` (``nu J = nu``) weighted by each state's mean holding time, ``pi_i`` proportional to
``nu_i / -Q[i, i]``: that is how it is computed here (``nu`` by
:meth:`MarkovChain.stationary_distributions`, so by GTH), because ``J`` divides each
rate by its own row's, where ``I + Q / lambda`` divides every rate by the largest: rates
spanning more than the float range (1e200 beside 1e-200) would underflow there, and a
state the chain does return to would read as transient. Communicating classes are the
jump chain's (as a continuous-time chain has no period, each is reported aperiodic).
A sparse ``Q`` stays sparse throughout; for it, :meth:`ContinuousTimeMarkovChain.distribution_at`
moves one distribution (``p0 expm(Q t)`` by ``scipy.sparse.linalg.expm_multiply``) where
the dense ``P(t)`` would not fit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from markovrl.chainfile import read_chain_file
from markovrl.errors import ChainFileError, InvalidTransitionMatrix, ValidationError
from markovrl.markov import (
    DENSE_RESULT_LIMIT,
    CommunicatingClass,
    MarkovChain,
    numeric_matrix,
    row_sum_tolerance,
    rows_to_one,
    state_labels,
    the_stationary_distribution,
)

__all__ = ["ContinuousTimeMarkovChain"]

# ||Q|| t beyond which distribution_at squares the dense P(t / 2^k) rather than stepping
# expm_multiply's Taylor series (whose steps grow with ||Q|| t)
_LONG = 64.0


class ContinuousTimeMarkovChain:
    """A finite continuous-time Markov chain with generator ``Q``.

    Args:
        Q: the generator (nested list, numpy array or scipy sparse matrix, kept sparse): square,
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
        if sp.issparse(Q):
            G: Any = sp.csr_matrix(Q, dtype=np.float64)
            G.sum_duplicates()
            shape = G.shape
        else:
            G = np.array(numeric_matrix(Q, "Q"), dtype=np.float64)
            shape = G.shape
        if len(shape) != 2 or shape[0] != shape[1] or shape[0] == 0:
            raise InvalidTransitionMatrix(f"Q must be a non-empty square matrix; got {shape}")
        n = int(shape[0])
        self.states = state_labels(states, n, "generator")
        C = sp.coo_matrix(G)
        bad_cell = ~np.isfinite(C.data)
        if bad_cell.any():
            k = int(np.flatnonzero(bad_cell)[0])
            raise InvalidTransitionMatrix(
                f"Q has NaN or infinite rates: {self._row(int(C.row[k]))}, column {C.col[k] + 1}"
            )
        off_diag = C.row != C.col
        neg = np.flatnonzero(off_diag & (C.data < 0))
        if neg.size:
            k = int(neg[0])
            raise InvalidTransitionMatrix(
                f"Q's off-diagonal rates must be >= 0: {self._row(int(C.row[k]))}, column "
                f"{C.col[k] + 1} is {C.data[k]:.6g}"
                + (f" (and {neg.size - 1} more)" if neg.size > 1 else "")
            )
        out_rate = np.bincount(C.row[off_diag], weights=C.data[off_diag], minlength=n)
        diag = np.bincount(C.row[~off_diag], weights=C.data[~off_diag], minlength=n)
        sums = out_rate + diag
        scale = np.maximum(out_rate, np.abs(diag))
        scale = np.where(scale > 0, scale, 1.0)
        bad = np.flatnonzero(np.abs(sums) > row_sum_tolerance(np.float64, n) * scale)
        if bad.size:
            parts = [f"{self._row(int(i))} sums to {sums[i]:.6g}" for i in bad[:10]]
            more = f" (and {bad.size - 10} more rows)" if bad.size > 10 else ""
            raise InvalidTransitionMatrix(
                "every row of a generator Q must sum to 0: " + "; ".join(parts) + more
            )
        self.Q: Any = G
        self.n_states = n
        self._out_rate = out_rate
        off = sp.csr_matrix((C.data[off_diag], (C.row[off_diag], C.col[off_diag])), shape=(n, n))
        off.eliminate_zeros()
        self._off = off

    @property
    def is_sparse(self) -> bool:
        return sp.issparse(self.Q)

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

        Dense (for at most :data:`~markovrl.markov.DENSE_RESULT_LIMIT` states; for a
        large sparse chain, :meth:`distribution_at` moves one distribution instead).

        >>> c = ContinuousTimeMarkovChain([[-1, 1], [2, -2]])
        >>> P = c.transition_matrix(0.5)  # a two-state chain: exp(-3 t) mixing
        >>> bool(np.isclose(P[0, 1], (1 - np.exp(-1.5)) / 3))
        True
        """
        t = self._time(t)
        if self.n_states > DENSE_RESULT_LIMIT:
            raise ValidationError(
                f"P(t) is a dense {self.n_states} x {self.n_states} matrix; it is formed for at "
                f"most {DENSE_RESULT_LIMIT} states (use distribution_at)"
            )
        Qd = self.Q.toarray() if self.is_sparse else self.Q
        # P(t) = P(t / 2^k)^(2^k), with ||Q|| t / 2^k <= 1: expm stays accurate, and each
        # squaring's rows are scaled back to 1, so a time such as 1e100 (whose Q t expm
        # turned into NaN) gives the long-run rows; squaring stops once P(t) no longer changes
        norm = self._norm()
        k = max(0, math.ceil(math.log2(norm) + math.log2(t))) if norm > 0 and t > 0 else 0
        P = rows_to_one(np.clip(scipy.linalg.expm(Qd * math.ldexp(t, -k)), 0.0, None))
        for _ in range(k):
            nxt = rows_to_one(P @ P)
            if np.array_equal(nxt, P):
                break
            P = nxt
        return np.asarray(P)

    def _norm(self) -> float:
        """``||Q||_inf``: twice the largest exit rate."""
        return 2.0 * float(self._out_rate.max()) if self.n_states else 0.0

    def distribution_at(self, p0: Any, t: float) -> np.ndarray:
        """The distribution of ``S_t`` given that of ``S_0`` (a distribution or a label):
        ``p0 expm(Q t)``, computed without forming ``expm(Q t)`` (sparse-friendly), except
        for a long time (``||Q|| t`` over 64) on a chain of at most
        :data:`~markovrl.markov.DENSE_RESULT_LIMIT` states, where squaring ``P(t / 2^k)``
        takes ``log2(||Q|| t)`` products instead of about ``||Q|| t`` steps.

        >>> c = ContinuousTimeMarkovChain([[-1, 1], [2, -2]])
        >>> bool(np.allclose(c.distribution_at(0, 0.5), c.transition_matrix(0.5)[0]))
        True
        """
        t = self._time(t)
        uni = self.uniformized()
        d = uni.distribution_after(p0, 0)  # validated, as a vector
        if self._norm() * t > _LONG and self.n_states <= DENSE_RESULT_LIMIT:
            # expm_multiply takes about ||Q|| t steps (t = 1e5 took 43 s): square P instead
            return np.asarray(d @ self.transition_matrix(t))
        QT = sp.csr_matrix(self.Q).T.tocsr()
        out = np.clip(spla.expm_multiply(QT * t, d), 0.0, None)
        return np.asarray(out / out.sum())

    @staticmethod
    def _time(t: float) -> float:
        t = float(t)
        if not np.isfinite(t) or t < 0:
            raise ValidationError(f"t must be a finite time >= 0; got {t}")
        return t

    def embedded_chain(self) -> MarkovChain:
        """The jump chain ``J[i, j] = Q[i, j] / -Q[i, i]``; an absorbing state stays put."""
        rate = self._out_rate
        still = np.flatnonzero(rate == 0)
        inv = np.where(rate > 0, 1.0 / np.where(rate > 0, rate, 1.0), 0.0)
        J = sp.diags(inv) @ self._off + sp.csr_matrix(
            (np.ones(still.size), (still, still)), shape=self._off.shape
        )
        return MarkovChain(J if self.is_sparse else J.toarray(), states=self.states)

    def uniformized(self, rate: float | None = None) -> MarkovChain:
        """``I + Q / lambda``: the chain observed at the events of a Poisson clock of rate
        ``lambda`` (default twice the largest exit rate, so every state keeps a self-loop
        and the chain is aperiodic); same stationary distributions and classes as ``Q``."""
        top = float(self._out_rate.max())
        lam = 2.0 * top if rate is None else float(rate)
        if rate is not None and not lam >= top:
            raise ValidationError(
                f"a uniformisation rate must be >= the largest exit rate {top:.6g}"
            )
        if lam <= 0:
            return MarkovChain(np.eye(self.n_states), states=self.states)
        stay = np.clip(1.0 - self._out_rate / lam, 0.0, None)
        U = self._off / lam + sp.diags(stay)
        return MarkovChain(U if self.is_sparse else U.toarray(), states=self.states)

    def communicating_classes(self) -> tuple[CommunicatingClass, ...]:
        """The communicating classes: the jump chain's, each aperiodic (a continuous-time
        chain can be observed at any time, so no class has a period)."""
        return tuple(
            dataclasses.replace(c, period=1) for c in self.embedded_chain().communicating_classes()
        )

    def stationary_distributions(self) -> list[np.ndarray]:
        """One ``pi`` per recurrent class with ``pi Q = 0``, ``sum pi = 1``: the jump
        chain's ``nu`` weighted by the holding times, ``pi_i`` proportional to
        ``nu_i / -Q[i, i]`` (an absorbing state's class is its point mass)."""
        rate = self._out_rate
        out = []
        for nu in self.embedded_chain().stationary_distributions():
            held = (nu > 0) & (rate > 0)
            if not held.any():  # an absorbing state: nu is its point mass
                out.append(nu)
                continue
            # in logs: nu_i / rate_i may overflow (rate 1e-320) or underflow before scaling
            logw = np.full(nu.shape, -np.inf)
            logw[held] = np.log(nu[held]) - np.log(rate[held])
            w = np.exp(logw - logw[held].max())
            out.append(w / w.sum())
        return out

    def stationary_distribution(self) -> np.ndarray:
        """The unique stationary distribution (refused when there are several)."""
        return the_stationary_distribution(self.stationary_distributions())
