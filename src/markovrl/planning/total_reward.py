"""Undiscounted episodic problems (gamma = 1): the total-reward criterion of a stochastic shortest path.

At ``gamma = 1`` the value ``V^pi(s) = E[sum_t R_{t+1}]`` need not exist, and the Bellman
operator is no contraction. Bertsekas & Tsitsiklis (1991, "An analysis of stochastic shortest
path problems") show that ``V*`` is the unique solution of Bellman's equation, and that value
and policy iteration find it, when some policy terminates from every state and every policy
that does not is worth ``-inf``. markovrl reduces a finite MDP to that case, exactly, on the
graph of the model:

1. The *end components* (de Alfaro 1997): sets of states, each with actions that keep every
   successor inside and connect them all, in which a policy can stay forever. If an action
   with positive reward ``r(s, a) > 0`` lies in one, a policy can loop and collect it forever:
   ``V*`` there is ``+inf`` or undefined, and markovrl refuses the MDP, naming the state and
   action. (A loop whose positive rewards are outweighed by negative ones is refused too:
   its total is ``-inf``, but telling the two apart is an average-reward question.)
2. The end components made only of zero-reward actions: staying there forever is worth 0,
   and every state of one has the same value (each reaches the others for free). The
   planners hold them at ``max(0, best value in the component)`` after each sweep, which is
   value iteration on the MDP with each such component merged into one state that may also
   stop with 0 (the quotient MDP of the model-checking literature).
3. The states from which no policy ends, with probability 1, in a terminal state or such a
   component: every policy stays, with positive probability, in an end component with a
   negative reward, so ``V* = -inf`` there; an action that may lead to them is worth
   ``-inf`` too.

What remains is a stochastic shortest path in Bertsekas & Tsitsiklis' sense. Its stopping
rule, with its guarantee: the sweeps run until the change is below ``tol``; the policy greedy
with respect to those values (ties broken towards termination) is then evaluated exactly
(:func:`total_reward_values`), and the solve stops only if no action improves on that
policy's values by more than ``1e-9 max(1, ||V||_inf)`` and the merged components hold equal
values of at least 0. Bellman's equation then holds for the policy's own values, whose
unique solution is ``V*``: the policy returned is optimal and ``V = V^pi = V*`` up to the
rounding of that linear solve. Otherwise the sweeps resume with ``tol / 10``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from markovrl.errors import ConvergenceError
from markovrl.mdp import TabularMDP

__all__ = [
    "EpisodicStructure",
    "end_components",
    "episodic_structure",
    "proper_greedy_actions",
    "total_reward_values",
]

#: Relative slack of the optimality check on a policy's exact values (rounding of the solve).
CERTIFY_RTOL = 1e-9


def _entries(P: sp.csr_matrix, A: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(row, source state, next state)`` of every stored transition."""
    row = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
    return row, row // A, P.indices


def _count_rows(row: np.ndarray, flag: np.ndarray, n_rows: int) -> np.ndarray:
    return np.bincount(row, weights=flag.astype(np.float64), minlength=n_rows)


def end_components(P: sp.csr_matrix, n_actions: int, allowed: np.ndarray) -> np.ndarray:
    """The maximal end components of the sub-MDP of the ``allowed`` rows ``s*A + a`` of ``P``.

    Returns, per state, the index of its maximal end component (``-1`` for none). Computed by
    the classical refinement: strongly connected components of the allowed rows' graph, then
    drop every row that can leave its component, until nothing changes.
    """
    S = P.shape[1]
    n_rows = P.shape[0]
    row, src, dst = _entries(P, n_actions)
    ok = allowed.copy()
    while True:
        e = ok[row]
        G = sp.csr_matrix((np.ones(int(e.sum())), (src[e], dst[e])), shape=(S, S))
        _, lab = csgraph.connected_components(G, directed=True, connection="strong")
        leaves = _count_rows(row, lab[dst] != lab[src], n_rows) > 0
        new = ok & ~leaves
        if np.array_equal(new, ok):
            break
        ok = new
    has = np.bincount(np.arange(n_rows) // n_actions, weights=ok, minlength=S) > 0
    _, compact = np.unique(np.where(has, lab, -1), return_inverse=True)
    labels = np.where(has, compact - (0 if (~has).sum() == 0 else 1), -1)
    return labels.astype(np.int64)


def _reaching(
    P_rows: sp.csr_matrix, A: int, rows_ok: np.ndarray, targets: np.ndarray
) -> np.ndarray:
    """States with a path of positive probability into ``targets`` using only ``rows_ok``."""
    S = targets.shape[0]
    row, src, dst = _entries(P_rows, A)
    e = rows_ok[row]
    t = np.flatnonzero(targets)
    # reversed edges (next state -> state), plus a source node S pointing at every target
    G = sp.csr_matrix(
        (
            np.ones(int(e.sum()) + t.size),
            (np.concatenate([dst[e], np.full(t.size, S)]), np.concatenate([src[e], t])),
        ),
        shape=(S + 1, S + 1),
    )
    seen = np.zeros(S + 1, dtype=bool)
    seen[csgraph.breadth_first_order(G, S, directed=True, return_predecessors=False)] = True
    return seen[:S] | targets


@dataclass(frozen=True)
class EpisodicStructure:
    """What the graph of a ``gamma = 1`` model says about ``V*`` (see the module docstring).

    Attributes:
        minus_inf: states with ``V* = -inf``.
        zero_component: per state, the index of its zero-reward end component, or ``-1``.
        stay: per state of a zero-reward component, an action that stays inside it.
        model: the MDP the sweeps run on: the original one with the actions that may lead to
            a ``-inf`` state made infeasible and the ``-inf`` states held as terminal.
    """

    minus_inf: np.ndarray
    zero_component: np.ndarray
    stay: np.ndarray
    model: TabularMDP

    @property
    def n_zero(self) -> int:
        return int(self.zero_component.max()) + 1 if self.zero_component.size else 0

    def project(self, v: np.ndarray) -> None:
        """Hold each zero-reward component at ``max(0, max of its values)``, in place."""
        if self.n_zero == 0:
            return
        z = self.zero_component
        m = z >= 0
        top = np.zeros(self.n_zero)
        np.maximum.at(top, z[m], v[m])
        v[m] = top[z[m]]


def episodic_structure(mdp: TabularMDP) -> EpisodicStructure:
    """Classify the states of a ``gamma = 1`` MDP (module docstring, steps 1-3).

    Raises:
        ConvergenceError: an end component holds an action of positive reward (``V*`` is
            ``+inf`` or undefined there).
    """
    P, A, S = mdp.P, mdp.n_actions, mdp.n_states
    n_rows = S * A
    row, src, dst = _entries(P, A)
    feasible = mdp.feasible.ravel()
    term = mdp.terminal
    to_terminal = _count_rows(row, term[dst], n_rows) > 0
    closed = feasible & ~to_terminal & ~np.repeat(term, A)
    ec = end_components(P, A, closed)
    r = mdp.r.ravel()
    in_ec = closed & (np.repeat(ec, A) >= 0)
    # rows of an end component that stay in it: only those can be repeated forever
    stays = in_ec & (_count_rows(row, ec[dst] != ec[src], n_rows) == 0)
    pos = np.flatnonzero(stays & (r > 0))
    if pos.size:
        k = int(pos[0])
        s, a = k // A, k % A
        raise ConvergenceError(
            f"gamma=1: from state {s} a policy can loop forever without terminating and "
            f"collect r(s={s}, a={a}) = {r[k]:.6g} > 0 on each visit (an end component of "
            f"{int((ec == ec[s]).sum())} states), so V* is infinite or undefined there; use "
            "gamma < 1 or the average-reward criterion"
        )
    zero_rows = closed & (r == 0.0) & (_count_rows(row, mdp.transition_rewards != 0, n_rows) == 0)
    zc = end_components(P, A, zero_rows)
    stay = np.full(S, -1, dtype=np.int64)
    zstays = (
        zero_rows & (np.repeat(zc, A) >= 0) & (_count_rows(row, zc[dst] != zc[src], n_rows) == 0)
    )
    ks = np.flatnonzero(zstays)
    stay[ks[::-1] // A] = ks[::-1] % A  # the lowest staying action of each state
    # almost-sure reachability of terminal states and zero-reward components
    goal = term | (zc >= 0)
    x = np.ones(S, dtype=bool)
    while True:
        safe = feasible & ~np.repeat(term, A) & (_count_rows(row, ~x[dst], n_rows) == 0)
        y = _reaching(P, A, safe, goal) & x
        if np.array_equal(y, x):
            break
        x = y
    minus_inf = ~x
    safe_rows = feasible & (_count_rows(row, minus_inf[dst], n_rows) == 0)
    model = mdp
    if minus_inf.any():
        R = sp.csr_matrix((mdp.transition_rewards.copy(), P.indices, P.indptr), shape=P.shape)
        R.data[~safe_rows[row]] = -np.inf
        model = TabularMDP(P, R, 1.0, terminal=term | minus_inf, initial=mdp.initial)
    return EpisodicStructure(minus_inf, zc, stay, model)


def _gain_sign(P_cc: sp.csr_matrix, r_c: np.ndarray) -> float:
    """The gain ``mu r`` of an irreducible class (its stationary distribution ``mu``)."""
    if np.all(r_c <= 0) or np.all(r_c >= 0):
        return float(np.sign(r_c.sum()))
    n = r_c.shape[0]
    M = sp.lil_matrix((sp.identity(n) - P_cc).T)
    M[0, :] = np.ones(n)
    b = np.zeros(n)
    b[0] = 1.0
    mu = sp.linalg.spsolve(sp.csc_matrix(M), b)
    g = float(mu @ r_c)
    return 0.0 if abs(g) <= 1e-12 * float(np.abs(r_c).max()) else float(np.sign(g))


def total_reward_values(
    mdp: TabularMDP,
    P_pi: sp.csr_matrix,
    r_pi: np.ndarray,
    solve: Callable[[sp.csr_matrix, np.ndarray, np.ndarray], np.ndarray],
) -> np.ndarray:
    """``V^pi = E[sum_t R_{t+1}]`` of a policy at ``gamma = 1``, finite or ``+-inf``.

    The chain ``P^pi`` is split into its closed classes of non-terminal states: one whose
    rewards are all 0 is worth 0; another is worth ``+inf`` or ``-inf`` by the sign of its
    gain ``mu r^pi``. A state that reaches a ``+inf`` class with positive probability is worth
    ``+inf``, one that reaches a ``-inf`` class ``-inf``; the others end in a terminal state
    or a zero class with probability 1, and ``solve(P_pi, r_pi, unknown)`` gives their values
    (the linear system ``(I - P^pi) V = r^pi`` on the ``unknown`` states, 0 elsewhere).

    Raises:
        ConvergenceError: from some state the policy reaches both a ``+inf`` and a ``-inf``
            class, or a class whose rewards cancel (gain 0 with non-zero rewards): the value
            is undefined there.
    """
    S = mdp.n_states
    term = mdp.terminal
    C = sp.csr_matrix(P_pi)
    C.eliminate_zeros()
    row = np.repeat(np.arange(S), np.diff(C.indptr))
    live = ~term[row]
    G = sp.csr_matrix((np.ones(int(live.sum())), (row[live], C.indices[live])), shape=(S, S))
    _, lab = csgraph.connected_components(G, directed=True, connection="strong")
    leaves = np.bincount(
        lab[row], weights=(lab[C.indices] != lab[row]) | term[C.indices], minlength=lab.max() + 1
    )
    closed_class = (leaves == 0) & (np.bincount(lab, weights=term, minlength=lab.max() + 1) == 0)
    plus = np.zeros(S, dtype=bool)
    minus = np.zeros(S, dtype=bool)
    zero = np.zeros(S, dtype=bool)
    for c in np.flatnonzero(closed_class):
        members = np.flatnonzero(lab == c)
        rc = r_pi[members]
        if np.all(rc == 0):
            zero[members] = True
            continue
        sign = _gain_sign(C[members][:, members], rc)
        if sign == 0:
            raise ConvergenceError(
                f"gamma=1: under this policy state {int(members[0])} is in a closed class of "
                f"{members.size} states that never terminates and whose rewards cancel on "
                "average, so its total reward is undefined; use gamma < 1"
            )
        (plus if sign > 0 else minus)[members] = True
    reverse = sp.csr_matrix((np.ones(C.nnz), (C.indices, row)), shape=(S, S))
    rp = _state_reach(reverse, plus, term)
    rm = _state_reach(reverse, minus, term)
    both = rp & rm
    if both.any():
        s = int(np.flatnonzero(both)[0])
        raise ConvergenceError(
            f"gamma=1: under this policy state {s} may end in a loop worth +inf or in one worth "
            "-inf, so its total reward is undefined; use gamma < 1"
        )
    unknown = ~term & ~zero & ~rp & ~rm
    v = np.zeros(S)
    if unknown.any():
        v = np.asarray(solve(C, r_pi, unknown), dtype=np.float64)
        v[~unknown] = 0.0
    v[rp] = np.inf
    v[rm] = -np.inf
    return v


def _state_reach(reverse: sp.csr_matrix, target: np.ndarray, term: np.ndarray) -> np.ndarray:
    """States with a path into ``target`` (``reverse`` holds the edges next -> current)."""
    S = target.shape[0]
    t = np.flatnonzero(target)
    if t.size == 0:
        return target.copy()
    coo = reverse.tocoo()
    keep = ~term[coo.col]  # a terminal state goes nowhere
    G = sp.csr_matrix(
        (
            np.ones(int(keep.sum()) + t.size),
            (
                np.concatenate([coo.row[keep], np.full(t.size, S)]),
                np.concatenate([coo.col[keep], t]),
            ),
        ),
        shape=(S + 1, S + 1),
    )
    seen = np.zeros(S + 1, dtype=bool)
    seen[csgraph.breadth_first_order(G, S, directed=True, return_predecessors=False)] = True
    return seen[:S] | target


def proper_greedy_actions(
    mdp: TabularMDP, structure: EpisodicStructure, q: np.ndarray, rtol: float
) -> np.ndarray:
    """A greedy action per state, ties (within ``rtol``) broken towards termination.

    Among the actions within ``rtol max(1, |max_a q|)`` of the best, each state takes one with
    a positive probability of moving closer (in the breadth-first layers from the terminal
    states, over those actions) to a terminal state; a state of a zero-reward component from
    which no greedy action leads towards termination stays in its component.
    """
    S, A = mdp.n_states, mdp.n_actions
    best = q.max(axis=1)
    with np.errstate(invalid="ignore"):
        tie = (q >= (best - rtol * np.maximum(1.0, np.abs(best)))[:, None]) & np.isfinite(q)
    P = mdp.P
    row, src, dst = _entries(P, A)
    tie_rows = tie.ravel()
    term = mdp.terminal | structure.minus_inf
    layer = np.full(S, -1, dtype=np.int64)
    layer[term] = 0
    actions = np.argmax(q, axis=1).astype(np.int64)
    # reversed graph of greedy rows: next state -> row
    e = tie_rows[row] & ~term[src]
    G = sp.csr_matrix((np.ones(int(e.sum())), (dst[e], row[e])), shape=(S, S * A))
    frontier = np.flatnonzero(term)
    k = 0
    while frontier.size:
        k += 1
        rows_hit = np.unique(G[frontier].indices)
        states = rows_hit // A
        fresh = layer[states] < 0
        rows_hit, states = rows_hit[fresh], states[fresh]
        # first (lowest) action per new state
        _, first = np.unique(states, return_index=True)
        new_states = states[first]
        actions[new_states] = rows_hit[first] % A
        layer[new_states] = k
        frontier = new_states
    lost = (layer < 0) & (structure.stay >= 0)
    actions[lost] = structure.stay[lost]
    return actions


def certified_values(
    structure: EpisodicStructure,
    actions: np.ndarray,
    solve: Callable[[sp.csr_matrix, np.ndarray, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(V^pi, Q)`` of the deterministic policy ``actions`` if Bellman's equation certifies it.

    ``V^pi`` is computed exactly on ``structure.model`` (:func:`total_reward_values`); the
    policy is certified when it is finite on every state not worth ``-inf``, no action improves
    on it by more than ``CERTIFY_RTOL max(1, ||V^pi||_inf)``, and each zero-reward component
    holds one value of at least 0 (module docstring). ``None`` otherwise.
    """
    from markovrl import bellman

    m = structure.model
    S, A = m.n_states, m.n_actions
    rows = np.arange(S) * A + actions
    P_pi = sp.csr_matrix(m.P[rows])
    r_pi = np.where(m.terminal, 0.0, m.r[np.arange(S), actions])
    if not np.all(np.isfinite(r_pi)):
        return None
    try:
        v = total_reward_values(m, P_pi, r_pi, solve)
    except ConvergenceError:
        return None
    if not np.all(np.isfinite(v)):
        return None
    q = np.asarray(bellman.q_backup(m.r, 1.0, m.P, v, m.terminal))
    slack = CERTIFY_RTOL * max(1.0, float(np.abs(v).max()))
    live = ~m.terminal
    if live.any() and float((q.max(axis=1) - v)[live].max()) > slack:
        return None
    w = v.copy()
    structure.project(w)
    if float(np.abs(w - v).max()) > slack:
        return None
    q[m.terminal] = 0.0
    v = v.copy()
    v[structure.minus_inf] = -np.inf
    q[structure.minus_inf] = -np.inf
    return v, q
