"""Policy evaluation (text sections 2.1-2.2): the value ``V^pi`` of a fixed policy.

``V^pi`` is the unique solution of the Bellman expectation equation
``V = r^pi + gamma P^pi V`` with terminal states held at 0, i.e. of the linear system
``(I - gamma D P^pi D) V = D r^pi`` where ``D`` zeroes the terminal rows and columns.
``method="exact"`` solves it: a sparse direct solve (SuperLU) for small models, a Krylov
solver (BiCGSTAB, then GMRES if it stalls) for large sparse ones, where a direct solve's fill-in
makes it slow. Its tolerance is on the answer: the residual is driven below
``tol (1 - gamma)``, and since ``||(I - gamma P)^{-1}||_inf <= 1 / (1 - gamma)`` the values are
within ``tol`` of ``V^pi``. ``method="iterative"`` repeats the backup
:func:`markovrl.bellman.bellman_expectation_v` (or its compiled sweep) until the sup-norm
change is below ``tol (1 - gamma) / gamma``, so again ``||V - V^pi||_inf < tol``.

At ``gamma = 1`` the value is a total reward, which may be infinite:
:func:`~markovrl.planning.total_reward.total_reward_values` splits the policy's chain into the
states that end (in a terminal state or a loop of zero reward) with probability 1, whose values
solve the linear system above on those states (exactly, whichever ``method``), and the others,
worth ``+inf`` or ``-inf``; it raises only where the value is undefined.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from markovrl import bellman
from markovrl.errors import ConvergenceError
from markovrl.mdp import TabularMDP
from markovrl.planning import kernels
from markovrl.planning.common import (
    Backend,
    Model,
    check_choice,
    check_max_iter,
    check_mdp,
    check_tol,
    resolve_backend,
    sized_threads,
    sweep_budget,
)
from markovrl.planning.results import PlanningResult
from markovrl.planning.total_reward import total_reward_values

__all__ = ["DIRECT_SOLVE_MAX_STATES", "EVALUATION_METHODS", "evaluate_policy", "policy_evaluation"]

EvaluationMethod = Literal["exact", "iterative"]
EVALUATION_METHODS: tuple[str, ...] = ("exact", "iterative")
#: Above this many states ``method="exact"`` uses a Krylov solver instead of SuperLU: on a
#: random sparse model the LU factors fill in, and a direct solve soon costs far more.
DIRECT_SOLVE_MAX_STATES = 1_000


def solve_linear(
    mdp: TabularMDP,
    P_pi: sp.csr_matrix,
    r_pi: np.ndarray,
    tol: float,
    x0: np.ndarray | None = None,
    unknown: np.ndarray | None = None,
) -> np.ndarray:
    """Solve ``(I - gamma P^pi) V = r^pi`` on the ``unknown`` states, ``V = 0`` elsewhere.

    ``unknown`` defaults to the non-terminal states (see the module docstring). A direct
    solve (SuperLU) up to :data:`DIRECT_SOLVE_MAX_STATES` unknowns, Krylov beyond.
    """
    keep = ~mdp.terminal if unknown is None else unknown
    idx = np.flatnonzero(keep)
    out = np.zeros(mdp.n_states)
    if idx.size == 0:
        return out
    sub = sp.csr_matrix(P_pi[idx][:, idx])
    M = sp.csr_matrix(sp.identity(idx.size, format="csr") - mdp.gamma * sub)
    b = np.asarray(r_pi, dtype=np.float64)[idx]
    if idx.size <= DIRECT_SOLVE_MAX_STATES:
        out[idx] = spla.spsolve(sp.csc_matrix(M), b)
        return out
    scale = max(1.0, float(np.abs(b).max()))
    atol = tol * (1.0 - mdp.gamma) if mdp.gamma < 1.0 else 1e-12 * scale
    atol = max(atol, 1e-14 * scale)
    guess = np.zeros_like(b) if x0 is None else np.asarray(x0, dtype=np.float64)[idx]
    guess = np.where(np.isfinite(guess), guess, 0.0)
    x, info = spla.bicgstab(M, b, x0=guess, rtol=0.0, atol=atol, maxiter=10 * idx.size)
    if info != 0 or not np.all(np.isfinite(x)):
        x, info = spla.gmres(M, b, x0=guess, rtol=0.0, atol=atol, restart=50, maxiter=2000)
    if info != 0 or not np.all(np.isfinite(x)):
        raise ConvergenceError(
            f"the Krylov solve of (I - gamma P^pi) V = r^pi did not reach tol={tol} "
            f"(S={mdp.n_states}); try method='iterative'"
        )
    out[idx] = x
    return out


def total_reward_solver(
    mdp: TabularMDP, tol: float
) -> Callable[[sp.csr_matrix, np.ndarray, np.ndarray], np.ndarray]:
    """The linear solve that :func:`~markovrl.planning.total_reward.total_reward_values` calls."""

    def solve(P_pi: sp.csr_matrix, r_pi: np.ndarray, unknown: np.ndarray) -> np.ndarray:
        return solve_linear(mdp, P_pi, r_pi, tol, unknown=unknown)

    return solve


def _iterate(
    mdp: TabularMDP, pi: np.ndarray, tol: float, max_iter: int | None, backend: str
) -> tuple[np.ndarray, list[float], bool]:
    g = mdp.gamma
    thr = tol if g >= 1.0 else (np.inf if g == 0.0 else tol * (1.0 - g) / g)
    v = np.zeros(mdp.n_states)
    res: list[float] = []
    budget = max_iter
    m = Model.of(mdp)
    blocks = kernels.n_blocks(m.S)
    v_new = np.empty_like(v)
    while True:
        if backend == "numba":
            d = float(
                kernels.expectation_sweep(
                    m.indptr, m.indices, m.data, m.r, m.nonterminal, g, pi, v, v_new, blocks
                )
            )
            v, v_new = v_new, v
        else:
            nxt = bellman.bellman_expectation_v(mdp.r, g, mdp.P, v, pi, mdp.terminal)
            nxt = np.where(mdp.terminal, 0.0, nxt)
            d = float(np.max(np.abs(nxt - v)))
            v = nxt
        res.append(d)
        if not np.isfinite(d):
            raise ConvergenceError("policy evaluation diverged (non-finite values)")
        if d < thr:
            return v, res, True
        if budget is None:
            budget = sweep_budget(d, thr, g)
            auto = True
        else:
            auto = max_iter is None
        if len(res) >= budget:
            if auto:
                raise ConvergenceError(
                    f"policy evaluation did not converge in {len(res)} sweeps "
                    f"(last change {d:.3g}, needed < {thr:.3g})"
                )
            return v, res, False


def evaluate_policy(
    mdp: TabularMDP,
    pi: Any,
    method: EvaluationMethod = "exact",
    tol: float = 1e-10,
    max_iter: int | None = None,
    backend: Backend = "auto",
) -> np.ndarray:
    """``V^pi``, the value of policy ``pi[s, a] = pi(a|s)`` on ``mdp`` (0 at terminal states).

    Args:
        mdp: the model.
        pi: ``(S, A)`` policy (checked with :meth:`TabularMDP.check_policy`).
        method: ``"exact"`` (linear solve) or ``"iterative"`` (repeated backups).
        tol: the values returned are within ``tol`` of ``V^pi`` in sup-norm (for
            ``gamma < 1``; at ``gamma = 1`` the finite values are solved exactly, see the
            module docstring).
        max_iter: cap on sweeps for ``"iterative"`` (default: what the contraction needs).
        backend: ``"numba"`` (compiled sweep), ``"numpy"`` (:mod:`markovrl.bellman`) or ``"auto"``.

    Raises:
        InvalidPolicy: ``pi`` does not fit the MDP.
        ConvergenceError: ``gamma = 1`` and the value is undefined somewhere (the policy may
            end in loops worth ``+inf`` and ``-inf``, or in one whose rewards cancel).
            Values that are infinite are returned as ``inf`` / ``-inf``.

    Example:
        >>> import numpy as np
        >>> from markovrl.mdp import TabularMDP
        >>> P = np.array([[[0.0, 1.0]], [[0.0, 1.0]]])
        >>> mdp = TabularMDP(P, np.array([[1.0], [0.0]]), gamma=0.9, terminal=[1])
        >>> evaluate_policy(mdp, np.ones((2, 1))).tolist()
        [1.0, 0.0]
    """
    return policy_evaluation(mdp, pi, method, tol, max_iter, backend).V


@sized_threads
def policy_evaluation(
    mdp: TabularMDP,
    pi: Any,
    method: EvaluationMethod = "exact",
    tol: float = 1e-10,
    max_iter: int | None = None,
    backend: Backend = "auto",
) -> PlanningResult:
    """:func:`evaluate_policy` with the whole record: ``Q^pi``, sweeps, residuals, seconds.

    The result's ``policy`` is ``pi`` itself (not a greedy policy).
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    check_choice("evaluation method", method, EVALUATION_METHODS)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    be = resolve_backend(backend)
    arr = np.ascontiguousarray(mdp.check_policy(pi))
    converged = True
    if mdp.gamma >= 1.0:
        v = total_reward_values(mdp, mdp.P_pi(arr), mdp.r_pi(arr), total_reward_solver(mdp, tol))
        res: list[float] = []
        iterations = 1
    elif method == "exact":
        v = solve_linear(mdp, mdp.P_pi(arr), mdp.r_pi(arr), tol)
        v = np.where(mdp.terminal, 0.0, v)
        res = []
        iterations = 1
    else:
        v, res, converged = _iterate(mdp, arr, tol, max_iter, be)
        iterations = len(res)
    with np.errstate(invalid="ignore"):  # +inf and -inf successors: undefined, nan
        q = np.array(bellman.q_backup(mdp.r, mdp.gamma, mdp.P, v, mdp.terminal))
    q[mdp.terminal] = 0.0
    return PlanningResult(
        V=v,
        Q=q,
        policy=arr,
        actions=np.argmax(arr, axis=1).astype(np.int64),
        iterations=iterations,
        residuals=np.asarray(res, dtype=np.float64),
        converged=converged,
        seconds=time.perf_counter() - t0,
        method=f"evaluate-{method}",
        gamma=mdp.gamma,
        tol=tol,
    )
