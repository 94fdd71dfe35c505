"""Value iteration (text section 2.3): repeat the Bellman optimality backup until it settles.

``V_{k+1} = max_a [r(s, a) + gamma sum_s' P(s'|s, a) V_k(s')]`` (:func:`markovrl.bellman.
bellman_optimality_v`), and on action values ``Q_{k+1} = r + gamma P max_a' Q_k``
(:func:`markovrl.bellman.bellman_optimality_q`). Both are Jacobi iterations of a gamma
contraction. The stopping rule has a guarantee (Puterman 1994, Theorem 6.3.1; Williams &
Baird 1993): once ``||V_{k+1} - V_k||_inf < tol (1 - gamma) / (2 gamma)``,
``||V_{k+1} - V*||_inf < tol / 2`` and the greedy policy of ``V_{k+1}`` is tol-optimal,
``||V^pi - V*||_inf < tol``. (pymdptoolbox stops on the span of the change without this
correction and can return values far from ``V*``; markovrl does not.)

The span rule (Puterman 1994, section 6.6.3; MacQueen 1966): for any ``V``, ``V*`` lies
between ``L V + gamma / (1 - gamma) min_s (L V - V)(s)`` and ``L V + gamma / (1 - gamma) max_s
(L V - V)(s)``. So once ``span(L V - V) = max - min < tol (1 - gamma) / gamma``, the midpoint of
the bounds is within ``tol / 2`` of ``V*`` (the sup-norm rule's guarantee) and the greedy policy
of ``L V`` is tol-optimal (``V* - V^pi <= gamma span(L V - V) / (1 - gamma)``). markovrl applies
it on a model without terminal states (there it returns the midpoint; its last sweep is marked
``"jacobi-span"``): where the chain mixes, the span shrinks much faster than the sup-norm change
(by ``gamma`` times the chain's second eigenvalue each sweep, not by ``gamma``), so far fewer
sweeps are needed for the same guarantee. A terminal state pins ``L V - V`` at 0 there, so the
span cannot beat the sup-norm change and only the sup-norm rule is used.

At ``gamma = 1`` (an episodic MDP; :mod:`markovrl.planning.total_reward`) there is no
contraction: the sweeps stop when the change is below ``tol``, and the greedy policy is then
evaluated exactly and certified by Bellman's equation, which makes it optimal and ``V = V*``
up to the linear solve's rounding; otherwise the sweeps resume with ``tol / 10``.

Gauss-Seidel (``sweep="gauss-seidel"``, the default on the compiled backend, except on a model
without terminal states at ``gamma < 1``, where the default is Jacobi for the span rule, which
in-place sweeps do not serve; Puterman 1994, section 6.3.3): the backup is applied in place, state by state, each state reading the values
already updated in the same sweep, with the order alternating forward ``0..S-1`` and backward
``S-1..0``. On a row-major grid a forward sweep carries values down and right across the whole
grid and a backward one up and left (the "fast sweeping" idea), so far fewer sweeps reach
``V*`` (8 instead of 108 on the 100x100 8-move grid from ``V_0 = 0``). It helps most where
values rise towards ``V*`` along the sweep order; stale values above ``V*`` (costs from
``V_0 = 0``) and long cycles of wandering states still shrink at about ``gamma`` a sweep. The Gauss-Seidel operator is a gamma contraction with the same fixed point ``V*``, but
the stopping theorem above is stated for the Jacobi operator ``L``. So markovrl never stops on
a Gauss-Seidel change: once the in-place change falls below the threshold it CERTIFIES with a
Jacobi sweep ``V_{k+1} = L V_k`` and stops only if ``||L V_k - V_k||_inf < tol (1 - gamma) /
(2 gamma)``; otherwise it goes back to Gauss-Seidel with a tighter in-place threshold. The
returned ``V`` is that last Jacobi backup ``V_{k+1}`` and the policy its greedy policy, so the
guarantee is exactly the Jacobi one. ``residuals`` holds every sweep's change and
``sweeps`` says which kind each one was.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Final, Literal

import numpy as np

from markovrl import bellman
from markovrl.errors import ConvergenceError, ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning import kernels, total_reward
from markovrl.planning.common import (
    Backend,
    Model,
    Sweep,
    check_max_iter,
    check_mdp,
    check_tol,
    resolve_backend,
    resolve_sweep,
    sized_threads,
    stop_threshold,
    sweep_budget,
)
from markovrl.planning.results import PlanningResult
from markovrl.policies import deterministic

__all__ = ["greedy_from_v", "q_value_iteration", "value_iteration"]

Callback = Callable[[int, float], None]


def _q_of(mdp: TabularMDP, v: np.ndarray, backend: str) -> np.ndarray:
    if backend == "numba":
        m = Model.of(mdp)
        q = np.empty((m.S, m.A))
        kernels.q_from_v(m.indptr, m.indices, m.data, m.r, m.nonterminal, m.gamma, v, q)
        return q
    return np.asarray(bellman.q_backup(mdp.r, mdp.gamma, mdp.P, v, mdp.terminal))


@sized_threads
def greedy_from_v(
    mdp: TabularMDP, v: np.ndarray, backend: Backend = "auto"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Q, pi, actions)``: ``Q = r + gamma P V`` and its greedy policy (ties: lowest action).

    ``Q`` is 0 at terminal states, as ``V`` is.
    """
    q = _q_of(mdp, np.asarray(v, dtype=np.float64), resolve_backend(backend))
    q[mdp.terminal] = 0.0  # a terminal state has no future: Q(s, .) = 0 there
    actions = np.argmax(q, axis=1).astype(np.int64)
    pi = deterministic(actions, q.shape[1])
    return q, pi, actions


def greedy_result(
    mdp: TabularMDP,
    v: np.ndarray,
    backend: Backend,
    residuals: list[float],
    converged: bool,
    t0: float,
    method: str,
    gamma: float,
    tol: float,
    **fields: Any,
) -> PlanningResult:
    """The :class:`PlanningResult` of a planner that ends on ``V``: ``Q`` and its greedy policy."""
    q, _, actions = greedy_from_v(mdp, v, backend)
    return PlanningResult.of_solve(
        v, q, actions, residuals, converged, t0, method=method, gamma=gamma, tol=tol, **fields
    )


def _initial_v(mdp: TabularMDP, v0: np.ndarray | None) -> np.ndarray:
    if v0 is None:
        return np.zeros(mdp.n_states)
    v = np.array(v0, dtype=np.float64)
    if v.shape != (mdp.n_states,) or not np.all(np.isfinite(v)):
        raise ValidationError(
            f"v0 must be a finite array of shape ({mdp.n_states},); got {v.shape}"
        )
    v[mdp.terminal] = 0.0
    return v


#: At gamma = 1, how many times the sweeps resume with tol / 10 before giving up.
CERTIFY_ROUNDS: Final = 8


def solve_total_reward(
    mdp: TabularMDP,
    run: Callable[[TabularMDP, float, np.ndarray, Any], Round],
    v_init: np.ndarray,
    tol: float,
    backend: Backend,
    t0: float,
    method: str,
) -> PlanningResult:
    """The ``gamma = 1`` path of a sweeping planner (:mod:`markovrl.planning.total_reward`).

    ``run(model, tol, v, project)`` sweeps ``model`` from ``v`` until its change is below
    ``tol``; then the greedy policy (ties towards termination) is evaluated exactly and
    certified by Bellman's equation, or the sweeps resume with ``tol / 10``.
    """
    from markovrl.planning.evaluation import total_reward_solver

    st = total_reward.episodic_structure(mdp)
    m = st.model
    solve = total_reward_solver(m, tol)
    v = np.where(m.terminal, 0.0, v_init)
    res: list[float] = []
    kinds: list[str] = []
    t = tol
    for _ in range(CERTIFY_ROUNDS):
        v, r_k, k_k, converged = run(m, t, v, st.project)
        res += r_k
        kinds += k_k
        q, _, _ = greedy_from_v(m, v, backend)
        if not converged:  # max_iter ran out: the sweeps' values, uncertified
            v_out = np.where(st.minus_inf, -np.inf, v)
            q[st.minus_inf] = -np.inf
            return _total_result(v_out, q, np.argmax(q, axis=1), res, kinds, False, t0, method, tol)
        actions = total_reward.proper_greedy_actions(m, st, q, max(t, 1e-12))
        cert = total_reward.certified_values(st, actions, solve)
        if cert is not None:
            return _total_result(cert[0], cert[1], actions, res, kinds, True, t0, method, tol)
        t /= 10.0
    raise ConvergenceError(
        f"{method} at gamma=1: the greedy policy failed Bellman's equation after "
        f"{CERTIFY_ROUNDS} rounds down to tol={t * 10:.3g}; the model is not numerically sound"
    )


def _total_result(
    v: np.ndarray,
    q: np.ndarray,
    actions: np.ndarray,
    res: list[float],
    kinds: list[str],
    converged: bool,
    t0: float,
    method: str,
    tol: float,
) -> PlanningResult:
    actions = np.asarray(actions, dtype=np.int64)
    pi = deterministic(actions, q.shape[1])
    return PlanningResult(
        V=v,
        Q=q,
        policy=pi,
        actions=actions,
        iterations=len(res),
        residuals=np.asarray(res, dtype=np.float64),
        converged=converged,
        seconds=time.perf_counter() - t0,
        method=method,
        gamma=1.0,
        tol=tol,
        sweeps=tuple(kinds),
    )


JACOBI: Final = "jacobi"
JACOBI_SPAN: Final = "jacobi-span"
GAUSS_SEIDEL: Final = "gauss-seidel"


def iterate_certified(
    name: str,
    jacobi: Callable[[], float],
    gauss_seidel: Callable[[bool], float] | None,
    thr: float,
    gamma: float,
    max_iter: int | None,
    callback: Callback | None,
    span_met: Callable[[], bool] | None = None,
) -> tuple[list[float], list[str], bool]:
    """Sweep until a JACOBI sweep meets the stopping rule (see the module docstring).

    ``jacobi()`` applies ``L`` (its iterate becomes ``L V``) and returns ``||L V - V||_inf``;
    ``gauss_seidel(forward)`` applies one in-place sweep and returns its largest change.
    With ``gauss_seidel`` given, Gauss-Seidel sweeps (alternating order) run until their
    change is below ``thr``; then a Jacobi sweep certifies, and if it fails Gauss-Seidel resumes
    with a tighter threshold. ``span_met()``, when given, says after a Jacobi sweep whether the
    span rule holds (module docstring); it then also stops the iteration, its sweep marked
    ``"jacobi-span"``. Returns the changes, the kind of each sweep and whether a
    rule was met (False only when ``max_iter`` ran out).
    """
    res: list[float] = []
    kinds: list[str] = []
    budget = max_iter
    gs_thr = thr
    use_gs = gauss_seidel is not None
    forward = True
    while True:
        kind: Literal["jacobi", "gauss-seidel"]
        if use_gs and gauss_seidel is not None:
            d = float(gauss_seidel(forward))
            forward = not forward
            kind = GAUSS_SEIDEL
        else:
            d = float(jacobi())
            kind = JACOBI
        res.append(d)
        kinds.append(kind)
        if callback is not None:
            callback(len(res), d)
        if not np.isfinite(d):
            raise ConvergenceError(f"{name} diverged (non-finite values)")
        if kind == JACOBI:
            if d < thr:
                return res, kinds, True
            if span_met is not None and span_met():
                kinds[-1] = JACOBI_SPAN
                return res, kinds, True
            if gauss_seidel is not None:  # not certified: back to Gauss-Seidel, tighter
                use_gs = True
                gs_thr = gs_thr * max(0.5 * thr / d, 1e-3) if d > 0 else gs_thr
        elif d < gs_thr:
            use_gs = False  # certify with a Jacobi sweep
        if budget is None:
            budget = sweep_budget(d, thr, gamma)
        if len(res) >= budget:
            if max_iter is None:
                raise _budget_exceeded(name, len(res), d, thr)
            return res, kinds, False


def _budget_exceeded(name: str, k: int, d: float, thr: float) -> ConvergenceError:
    return ConvergenceError(
        f"{name} did not converge in {k} sweeps, more than the contraction needs "
        f"(last change {d:.3g}, needed < {thr:.3g}): the model or values are not numerically sound"
    )


@sized_threads
def value_iteration(
    mdp: TabularMDP,
    tol: float = 1e-6,
    max_iter: int | None = None,
    backend: Backend = "auto",
    v0: np.ndarray | None = None,
    callback: Callback | None = None,
    sweep: Sweep = "auto",
) -> PlanningResult:
    """Solve ``mdp`` by value iteration; the greedy policy returned is ``tol``-optimal.

    Args:
        mdp: the model (dense or sparse ``P``; :class:`TabularMDP` stores it sparse).
        tol: ``epsilon``: stop when ``||V_{k+1} - V_k||_inf < tol (1 - gamma) / (2 gamma)``.
        max_iter: cap on sweeps; when it runs out the result says ``converged=False``.
            By default the cap is what the contraction needs, and exceeding it raises.
        backend: ``"numba"`` (compiled parallel sweep), ``"numpy"`` (the pure
            :func:`markovrl.bellman.bellman_optimality_v`), or ``"auto"`` (numba).
        v0: starting values (default 0).
        callback: called as ``callback(k, change)`` after each sweep.
        sweep: ``"gauss-seidel"`` (in place, alternating order, certified by a Jacobi
            sweep before stopping: see the module docstring), ``"jacobi"``, or ``"auto"``
            (Gauss-Seidel with numba, Jacobi with numpy or on a model without terminal
            states). Both return a ``tol``-optimal
            greedy policy and ``V`` within ``tol / 2`` of ``V*``.

    Raises:
        ValidationError: a non-positive ``tol`` or ``max_iter``, an unknown backend or
            sweep, Gauss-Seidel with the numpy backend.
        ConvergenceError: ``gamma = 1`` and a policy can loop forever collecting a
            positive reward (``V*`` infinite or undefined; see
            :mod:`markovrl.planning.total_reward`).

    Example:
        >>> import numpy as np
        >>> from markovrl.mdp import TabularMDP
        >>> P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
        >>> mdp = TabularMDP(P, np.array([[0.0, 1.0], [0.0, 0.0]]), gamma=0.9, terminal=[1])
        >>> res = value_iteration(mdp)
        >>> res.V.tolist(), res.actions.tolist()
        ([1.0, 0.0], [1, 0])
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    be = resolve_backend(backend)
    kind = resolve_sweep(sweep, be, mdp)
    v_init = _initial_v(mdp, v0)

    def run(model: TabularMDP, t: float, v: np.ndarray, project: Project | None) -> Round:
        return value_iteration_sweeps(model, t, max_iter, be, kind, v, callback, project)

    if mdp.gamma >= 1.0:
        return solve_total_reward(mdp, run, v_init, tol, be, t0, "value-iteration")
    v, res, kinds, converged = run(mdp, tol, v_init, None)
    return greedy_result(
        mdp, v, be, res, converged, t0, "value-iteration", mdp.gamma, tol, sweeps=tuple(kinds)
    )


Project = Callable[[np.ndarray], None]
Round = tuple[np.ndarray, list[float], list[str], bool]


def value_iteration_sweeps(
    mdp: TabularMDP,
    tol: float,
    max_iter: int | None,
    be: Backend,
    kind: str,
    v_init: np.ndarray,
    callback: Callback | None,
    project: Project | None,
) -> Round:
    """Value iteration's sweeps from ``v_init`` until the stopping rule (or ``max_iter``).

    ``project`` (at ``gamma = 1``) is applied to ``V`` after each sweep, and the change it
    makes counts in the sweep's change.
    """
    g = mdp.gamma
    thr = stop_threshold(tol, g)
    state = {"v": v_init.copy()}
    bounds = np.zeros(2)  # min and max of L V - V after each Jacobi sweep
    gauss_seidel: Callable[[bool], float] | None = None
    if be == "numba":
        m = Model.of(mdp)
        blocks = kernels.n_blocks(m.S)
        spare = np.empty_like(state["v"])
        ell = m.ell
        compact = m.compact

        def jacobi() -> float:
            nonlocal spare
            v = state["v"]
            if compact is not None:
                d = kernels.optimality_sweep_offsets(
                    compact[0], compact[1], m.nonterminal, g, v, spare, blocks, bounds
                )
            elif ell is not None:
                d = kernels.optimality_sweep_ell(
                    ell[0], ell[1], m.r, m.nonterminal, g, v, spare, blocks, bounds
                )
            else:
                d = kernels.optimality_sweep(
                    m.indptr,
                    m.indices,
                    m.data,
                    m.r,
                    m.nonterminal,
                    g,
                    v,
                    spare,
                    blocks,
                    m.deterministic,
                    bounds,
                )
            state["v"], spare = spare, v
            return float(d)

        if kind == GAUSS_SEIDEL:

            def gauss_seidel(forward: bool) -> float:
                if compact is not None:
                    return float(
                        kernels.optimality_gs_sweep_offsets(
                            compact[0], compact[1], m.nonterminal, g, state["v"], forward
                        )
                    )
                if ell is not None:
                    return float(
                        kernels.optimality_gs_sweep_ell(
                            ell[0], ell[1], m.r, m.nonterminal, g, state["v"], forward
                        )
                    )
                return float(
                    kernels.optimality_gs_sweep(
                        m.indptr,
                        m.indices,
                        m.data,
                        m.r,
                        m.nonterminal,
                        g,
                        state["v"],
                        forward,
                        m.deterministic,
                    )
                )

    else:

        def jacobi() -> float:
            v = state["v"]
            nxt = bellman.bellman_optimality_v(mdp.r, g, mdp.P, v, mdp.terminal)
            nxt = np.where(mdp.terminal, 0.0, nxt)
            state["v"] = nxt
            bounds[:] = (np.min(nxt - v), np.max(nxt - v))
            return float(np.max(np.abs(nxt - v)))

    span_met: Callable[[], bool] | None = None
    if project is None and 0.0 < g < 1.0 and not mdp.terminal.any():
        span_thr = tol * (1.0 - g) / g

        def span_met() -> bool:
            return bool(bounds[1] - bounds[0] < span_thr)

    res, kinds, converged = iterate_certified(
        "value iteration",
        _projected(jacobi, state, project),
        None if gauss_seidel is None else _projected(gauss_seidel, state, project),
        thr,
        g,
        max_iter,
        callback,
        span_met,
    )
    if kinds and kinds[-1] == JACOBI_SPAN:  # the MacQueen bounds' midpoint
        state["v"] = state["v"] + g / (1.0 - g) * 0.5 * (bounds[0] + bounds[1])
    return state["v"], res, kinds, converged


def _projected(
    sweep: Callable[..., float], state: dict[str, np.ndarray], project: Project | None
) -> Callable[..., float]:
    """``sweep`` followed by ``project(state["v"])``, its change including the projection's."""
    if project is None:
        return sweep

    def run(*args: Any) -> float:
        before = state["v"].copy()
        sweep(*args)
        project(state["v"])
        return float(np.max(np.abs(state["v"] - before), initial=0.0))

    return run


@sized_threads
def q_value_iteration(
    mdp: TabularMDP,
    tol: float = 1e-6,
    max_iter: int | None = None,
    backend: Backend = "auto",
    q0: np.ndarray | None = None,
    callback: Callback | None = None,
    sweep: Sweep = "auto",
) -> PlanningResult:
    """Value iteration on action values, ``Q_{k+1} = r + gamma P max_a' Q_k`` (text 2.3).

    It stops when ``||Q_{k+1} - Q_k||_inf < tol (1 - gamma) / (2 gamma)``. Since
    ``||max Q_{k+1} - max Q_k||_inf <= ||Q_{k+1} - Q_k||_inf``, ``V = max_a Q_{k+1}`` then
    meets value iteration's rule, and the returned ``Q`` is one more backup of that ``V``,
    whose greedy policy is ``tol``-optimal. Arguments as :func:`value_iteration`; with
    ``sweep="gauss-seidel"`` the in-place sweeps update ``Q(s, .)`` row by row (``max_a Q(s, a)``
    refreshed after each row) and the stop is again certified by a Jacobi sweep.
    """
    t0 = time.perf_counter()
    check_mdp(mdp)
    tol = check_tol(tol)
    max_iter = check_max_iter(max_iter)
    be = resolve_backend(backend)
    kind = resolve_sweep(sweep, be)
    S, A = mdp.n_states, mdp.n_actions
    if q0 is None:
        q = np.zeros((S, A))
    else:
        q = np.array(q0, dtype=np.float64)
        if q.shape != (S, A) or not np.all(np.isfinite(q)):
            raise ValidationError(f"q0 must be a finite array of shape ({S}, {A}); got {q.shape}")
    q = np.where(mdp.feasible, q, -np.inf)
    if mdp.gamma >= 1.0:

        def run(model: TabularMDP, t: float, v: np.ndarray, project: Project | None) -> Round:
            qq = np.where(model.feasible, q, -np.inf) if not res_v else _q_of(model, v, be)
            res_v.append(True)
            qq, res, kinds, ok = q_value_iteration_sweeps(
                model, t, max_iter, be, kind, qq, callback, project
            )
            v_end = np.where(model.terminal, 0.0, np.asarray(bellman.greedy_value(qq)))
            if project is not None:
                project(v_end)
            return v_end, res, kinds, ok

        res_v: list[bool] = []
        v_init = np.where(mdp.terminal, 0.0, np.asarray(bellman.greedy_value(q)))
        return solve_total_reward(mdp, run, v_init, tol, be, t0, "q-value-iteration")
    q, res, kinds, converged = q_value_iteration_sweeps(
        mdp, tol, max_iter, be, kind, q, callback, None
    )
    v = np.where(mdp.terminal, 0.0, np.asarray(bellman.greedy_value(q)))
    return greedy_result(
        mdp, v, be, res, converged, t0, "q-value-iteration", mdp.gamma, tol, sweeps=tuple(kinds)
    )


def q_value_iteration_sweeps(
    mdp: TabularMDP,
    tol: float,
    max_iter: int | None,
    be: Backend,
    kind: str,
    q: np.ndarray,
    callback: Callback | None,
    project: Project | None,
) -> tuple[np.ndarray, list[float], list[str], bool]:
    """Q-value iteration's sweeps from ``q`` until the stopping rule (or ``max_iter``);
    ``project`` (at ``gamma = 1``) is applied to ``max_a Q`` before each Jacobi backup."""
    g = mdp.gamma
    thr = stop_threshold(tol, g)
    S = mdp.n_states
    state = {"q": q}
    gauss_seidel: Callable[[bool], float] | None = None
    if be == "numba":
        m = Model.of(mdp)
        blocks = kernels.n_blocks(S)
        spare = np.empty_like(q)
        v_cur = np.empty(S)
        fresh = [False]  # whether v_cur = max_a q holds (kept by the Gauss-Seidel sweeps)

        def jacobi() -> float:
            nonlocal spare
            qq = state["q"]
            v = qq.max(axis=1)
            if project is not None:
                project(v)
            d = kernels.optimality_q_sweep(
                m.indptr, m.indices, m.data, m.r, m.nonterminal, g, v, qq, spare, blocks
            )
            state["q"], spare = spare, qq
            fresh[0] = False
            return float(d)

        if kind == GAUSS_SEIDEL:

            def gauss_seidel(forward: bool) -> float:
                qq = state["q"]
                if not fresh[0]:
                    np.max(qq, axis=1, out=v_cur)
                    fresh[0] = True
                return float(
                    kernels.optimality_q_gs_sweep(
                        m.indptr, m.indices, m.data, m.r, m.nonterminal, g, v_cur, qq, forward
                    )
                )

    else:

        def jacobi() -> float:
            qq = state["q"]
            if project is None:
                nxt = np.asarray(bellman.bellman_optimality_q(mdp.r, g, mdp.P, qq, mdp.terminal))
            else:
                v = np.asarray(bellman.greedy_value(qq))
                project(v)
                nxt = np.asarray(bellman.q_backup(mdp.r, g, mdp.P, v, mdp.terminal))
            state["q"] = nxt
            return float(np.max(np.abs(nxt - qq), where=mdp.feasible, initial=0.0))

    res, kinds, converged = iterate_certified(
        "Q-value iteration", jacobi, gauss_seidel, thr, g, max_iter, callback
    )
    return state["q"], res, kinds, converged
