"""Shared checks of the planners: arguments, the model's arrays, termination at gamma = 1.

The stopping rule (Puterman 1994, Theorem 6.3.1; Williams & Baird 1993): if
``||V_{k+1} - V_k||_inf < epsilon (1 - gamma) / (2 gamma)`` then ``||V_{k+1} - V*||_inf <
epsilon / 2`` and the policy greedy with respect to ``V_{k+1}`` is epsilon-optimal,
``||V^pi - V*||_inf < epsilon``. At ``gamma = 1`` the contraction argument is gone: the
sweeps stop when the change is below ``epsilon`` and the greedy policy is then certified
exactly (:mod:`markovrl.planning.total_reward`).
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable
from typing import Any, Literal, ParamSpec, TypeVar

import numpy as np

from markovrl.errors import InvalidMDP, ValidationError
from markovrl.mdp import TabularMDP

_P = ParamSpec("_P")
_T = TypeVar("_T")

Backend = Literal["auto", "numba", "numpy"]
BACKENDS: tuple[str, ...] = ("auto", "numba", "numpy")
Sweep = Literal["auto", "gauss-seidel", "jacobi"]
SWEEPS: tuple[str, ...] = ("auto", "gauss-seidel", "jacobi")


def check_mdp(mdp: Any) -> TabularMDP:
    if not isinstance(mdp, TabularMDP):
        raise InvalidMDP(
            f"planning needs a markovrl.mdp.TabularMDP (use TabularMDP(P, R, gamma) for dense "
            f"arrays or TabularMDP.from_gymnasium(env)); got {type(mdp).__name__}"
        )
    return mdp


def check_tol(tol: float) -> float:
    t = float(tol)
    if not math.isfinite(t) or t <= 0.0:
        raise ValidationError(f"tol={tol} must be a positive finite number")
    return t


def check_max_iter(max_iter: int | None) -> int | None:
    if max_iter is None:
        return None
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or int(max_iter) < 1:
        raise ValidationError(f"max_iter={max_iter} must be a positive integer")
    return int(max_iter)


def check_choice(name: str, value: str, known: tuple[str, ...]) -> str:
    if value not in known:
        raise ValidationError(f"unknown {name} {value!r}; known: {', '.join(known)}")
    return value


def resolve_backend(backend: str) -> Backend:
    check_choice("backend", backend, BACKENDS)
    return "numba" if backend == "auto" else backend  # type: ignore[return-value]


def resolve_sweep(
    sweep: str, backend: Backend, mdp: TabularMDP | None = None
) -> Literal["gauss-seidel", "jacobi"]:
    """``"auto"`` is Gauss-Seidel on the compiled backend and Jacobi on the numpy reference.

    Given ``mdp``, value iteration's ``"auto"`` is Jacobi for a model without terminal states
    at ``gamma < 1``: there the span rule (:mod:`markovrl.planning.value_iteration`) stops
    Jacobi sweeps early, while in-place sweeps do not shrink that span.
    """
    check_choice("sweep", sweep, SWEEPS)
    if sweep == "auto":
        if mdp is not None and 0.0 < mdp.gamma < 1.0 and not mdp.terminal.any():
            return "jacobi"
        return "gauss-seidel" if backend == "numba" else "jacobi"
    if sweep == "gauss-seidel" and backend != "numba":
        raise ValidationError(
            "sweep='gauss-seidel' needs backend='numba' (the numpy reference sweeps are Jacobi)"
        )
    return sweep  # type: ignore[return-value]


def stop_threshold(tol: float, gamma: float) -> float:
    """The sup-norm change below which the greedy policy is ``tol``-optimal (see module doc)."""
    if gamma == 0.0:
        return math.inf
    if gamma >= 1.0:
        return tol
    return tol * (1.0 - gamma) / (2.0 * gamma)


def sweep_budget(first_residual: float, threshold: float, gamma: float) -> int:
    """Sweeps a contraction needs from its first change down to ``threshold`` (with slack)."""
    if gamma >= 1.0 or first_residual <= threshold or gamma == 0.0:
        return 1_000_000 if gamma >= 1.0 else 2
    k = math.log(threshold / first_residual) / math.log(gamma)
    return math.ceil(k) + 100


_MODELS: weakref.WeakKeyDictionary[TabularMDP, Model] = weakref.WeakKeyDictionary()

#: Widest row that the fixed-width (ELL) sweeps take.
ELL_MAX_WIDTH = 32


class Model:
    """The arrays a compiled sweep reads, taken once from a :class:`TabularMDP`.

    :meth:`of` keeps one per model (a :class:`TabularMDP` is not changed once built), so the
    planners called on the same model do not lay its arrays out again.
    """

    @classmethod
    def of(cls, mdp: TabularMDP) -> Model:
        """The :class:`Model` of ``mdp``, built on first use and then kept with it."""
        model = _MODELS.get(mdp)
        if model is None:
            model = cls(mdp)
            _MODELS[mdp] = model
        return model

    def __init__(self, mdp: TabularMDP) -> None:
        P = mdp.P
        self.S = mdp.n_states
        self.A = mdp.n_actions
        # one index dtype (int32 when it fits) so the compiled kernels have one signature
        idx = np.int32 if P.nnz < 2**31 - 1 and P.shape[0] < 2**31 - 1 else np.int64
        self.indptr = P.indptr.astype(idx, copy=False)
        self.indices = P.indices.astype(idx, copy=False)
        self.data = P.data
        self.r = np.ascontiguousarray(mdp.r, dtype=np.float64)
        self.terminal = np.ascontiguousarray(mdp.terminal, dtype=np.bool_)
        self.nonterminal = ~self.terminal
        self.gamma = mdp.gamma
        # one entry per row (probability 1): the compiled sweeps take a shorter path
        lengths = np.diff(P.indptr)
        self.deterministic = bool(P.nnz == self.S * self.A and np.all(lengths == 1))
        # a deterministic model whose moves are short and whose rewards are float32 numbers:
        # a compact copy (int16 offsets, float32 rewards) for the *_offsets sweeps
        self.compact: tuple[np.ndarray, np.ndarray] | None = None
        if self.deterministic and self.S > 1:
            off = self.indices.astype(np.int64) - np.repeat(np.arange(self.S), self.A)
            r32 = self.r.astype(np.float32)
            if np.abs(off).max() < 2**15 and np.array_equal(r32.astype(np.float64), self.r):
                self.compact = (off.astype(np.int16), r32)
        # rows of (nearly) one length: a fixed-width copy for the *_ell sweeps, padded with
        # probability 0 (pointing at the row's own state), when it costs at most 25% more
        self.ell: tuple[np.ndarray, np.ndarray] | None = None
        width = int(lengths.max()) if lengths.size else 0
        if (
            not self.deterministic
            and 1 < width <= ELL_MAX_WIDTH
            and width * P.shape[0] <= 1.25 * P.nnz
        ):
            rows = P.shape[0]
            idx2 = np.repeat((np.arange(rows) // self.A).astype(idx)[:, None], width, axis=1)
            prob2 = np.zeros((rows, width))
            pos = np.arange(P.nnz) - np.repeat(P.indptr[:-1], lengths)
            row_of = np.repeat(np.arange(rows), lengths)
            idx2[row_of, pos] = self.indices
            prob2[row_of, pos] = self.data
            self.ell = (idx2, prob2)


def sized_threads(fn: Callable[_P, _T]) -> Callable[_P, _T]:
    """Run a planner's compiled sweeps on one thread when its model (first argument) is small."""

    @functools.wraps(fn)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _T:
        from markovrl.planning import kernels

        mdp = args[0] if args else kwargs.get("mdp")
        nnz = int(mdp.P.nnz) if isinstance(mdp, TabularMDP) else kernels.PARALLEL_MIN_NNZ
        with kernels.threads_for(nnz):
            return fn(*args, **kwargs)

    return wrapper
