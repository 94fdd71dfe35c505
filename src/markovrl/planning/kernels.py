"""Compiled (numba) sweeps of the Bellman operators of text section 2.3 over a sparse model.

Each kernel restates, in one loop over the CSR arrays of :attr:`TabularMDP.P`, a backup
that :mod:`markovrl.bellman` defines once as a pure function; the tests check every kernel
against that function on random MDPs (the pure function is the reference). The parallel
sweeps are Jacobi sweeps (``v_new`` from ``v`` only), the operator ``L`` of the stopping
theorem of :mod:`markovrl.planning`; the ``*_gs_sweep`` kernels are single-threaded in-place
Gauss-Seidel sweeps in a forward or backward state order (Puterman 1994, section 6.3.3), used
to get near ``V*`` in fewer sweeps, after which a Jacobi sweep certifies the stop. Each Jacobi sweep
fuses the backup, the max over actions and the sup-norm change ``||v_new - v||_inf`` into one
pass, parallel over blocks of states, and also reports ``min`` and ``max`` of ``v_new - v`` for
the span rule. Terminal states keep value 0, so a terminal successor contributes 0 exactly as
``discount = gamma * (1 - terminal[s'])`` says. An infeasible action has reward ``-inf``, which
no maximum picks.

Three layouts of the optimality sweep, each tested equal to the bit to the CSR one: CSR (any
model); ``*_ell``, a fixed-width copy of ``P`` for rows of nearly one length (a random MDP with
``k`` successors each: the inner loop has a fixed trip count and no row pointers to load, which
is where the CSR sweep loses time on short rows); ``*_offsets``, a deterministic model with
short moves as ``int16`` offsets and ``float32`` rewards where those are exact (a large grid:
a sweep there is bound by memory traffic, and this layout reads half the bytes).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numba import get_num_threads, njit, prange, set_num_threads

__all__ = [
    "evaluate_functional",
    "expectation_sweep",
    "improve",
    "n_blocks",
    "optimality_gs_sweep",
    "optimality_gs_sweep_ell",
    "optimality_gs_sweep_offsets",
    "optimality_q_gs_sweep",
    "optimality_q_sweep",
    "optimality_sweep",
    "optimality_sweep_ell",
    "optimality_sweep_offsets",
    "policy_gs_sweep",
    "policy_sweep",
    "q_from_v",
    "threads_for",
]


def n_blocks(n_states: int) -> int:
    """How many blocks of states a parallel sweep splits into (a few per thread)."""
    return max(1, min(n_states, 8 * get_num_threads()))


#: Below this many stored transitions a sweep runs on one thread: starting the other
#: threads would cost more than the work (and much more on a busy machine).
PARALLEL_MIN_NNZ = 1 << 20


@contextmanager
def threads_for(nnz: int) -> Iterator[None]:
    """Run the enclosed kernels on one thread when the model is small (see PARALLEL_MIN_NNZ)."""
    if nnz >= PARALLEL_MIN_NNZ:
        yield
        return
    before = get_num_threads()
    set_num_threads(1)
    try:
        yield
    finally:
        set_num_threads(before)


# ----------------------------------------------------------------- one state's backups
# Each restates one backup of markovrl.bellman for state s (or the pair (s, a)); every sweep
# below is a loop of them, Jacobi (parallel, v_new from v) or Gauss-Seidel (in place).


@njit(cache=True, inline="always")
def _backup(indptr, indices, data, r, gamma, v, s, a):  # type: ignore[no-untyped-def]
    # [r + gamma P v](s, a) over CSR row s*A + a
    row = s * r.shape[1] + a
    acc = 0.0
    for k in range(indptr[row], indptr[row + 1]):
        acc += data[k] * v[indices[k]]
    return r[s, a] + gamma * acc


@njit(cache=True, inline="always")
def _backup_live(indptr, indices, data, r, nonterminal, gamma, v, s, a):  # type: ignore[no-untyped-def]
    # _backup with terminal successors counting 0 (bellman.q_backup)
    row = s * r.shape[1] + a
    acc = 0.0
    for k in range(indptr[row], indptr[row + 1]):
        j = indices[k]
        if nonterminal[j]:
            acc += data[k] * v[j]
    return r[s, a] + gamma * acc


@njit(cache=True, inline="always")
def _max_backup(indptr, indices, data, r, nonterminal, gamma, v, s, deterministic):  # type: ignore[no-untyped-def]
    # max_a [r + gamma P v](s, a), 0 at a terminal state; a deterministic model's row
    # s*A + a is its one entry
    if not nonterminal[s]:
        return 0.0
    A = r.shape[1]
    best = -np.inf
    if deterministic:
        for a in range(A):
            q = r[s, a] + gamma * v[indices[s * A + a]]
            if q > best:
                best = q
    else:
        for a in range(A):
            q = _backup(indptr, indices, data, r, gamma, v, s, a)
            if q > best:
                best = q
    return best


@njit(cache=True, inline="always")
def _max_backup_ell(idx, prob, r, nonterminal, gamma, v, s):  # type: ignore[no-untyped-def]
    # _max_backup over the fixed-width rows (idx, prob) of optimality_sweep_ell
    best = 0.0
    if nonterminal[s]:
        A = r.shape[1]
        K = idx.shape[1]
        best = -np.inf
        for a in range(A):
            row = s * A + a
            acc = 0.0
            for j in range(K):
                acc += prob[row, j] * v[idx[row, j]]
            q = r[s, a] + gamma * acc
            if q > best:
                best = q
    return best


@njit(cache=True, inline="always")
def _max_backup_offsets(offset, r32, nonterminal, gamma, v, s):  # type: ignore[no-untyped-def]
    # _max_backup of the compact deterministic model of optimality_sweep_offsets
    best = 0.0
    if nonterminal[s]:
        A = r32.shape[1]
        best = -np.inf
        base = s * A
        for a in range(A):
            q = np.float64(r32[s, a]) + gamma * v[s + offset[base + a]]
            if q > best:
                best = q
    return best


@njit(cache=True, inline="always")
def _policy_backup(indptr, indices, data, r, nonterminal, gamma, actions, v, s):  # type: ignore[no-untyped-def]
    # [r + gamma P v](s, pi(s)) for a deterministic policy, 0 at a terminal state
    if not nonterminal[s]:
        return 0.0
    return _backup(indptr, indices, data, r, gamma, v, s, actions[s])


@njit(cache=True, inline="always")
def _track(m, lo, hi, e):  # type: ignore[no-untyped-def]
    # a block's running max |e|, min e and max e over the changes e = v_new(s) - v(s)
    d = abs(e)
    if d > m:
        m = d
    return m, min(lo, e), max(hi, e)


# ----------------------------------------------------------------- the Jacobi sweep
# Each layout's backup of one state, as the sweep below takes it: (model, v, s) -> value.


@njit(cache=True, inline="always")
def _csr_max(model, v, s):  # type: ignore[no-untyped-def]
    indptr, indices, data, r, nonterminal, gamma, deterministic = model
    return _max_backup(indptr, indices, data, r, nonterminal, gamma, v, s, deterministic)


@njit(cache=True, inline="always")
def _ell_max(model, v, s):  # type: ignore[no-untyped-def]
    idx, prob, r, nonterminal, gamma = model
    return _max_backup_ell(idx, prob, r, nonterminal, gamma, v, s)


@njit(cache=True, inline="always")
def _offsets_max(model, v, s):  # type: ignore[no-untyped-def]
    offset, r32, nonterminal, gamma = model
    return _max_backup_offsets(offset, r32, nonterminal, gamma, v, s)


@njit(cache=True, inline="always")
def _csr_policy(model, v, s):  # type: ignore[no-untyped-def]
    indptr, indices, data, r, nonterminal, gamma, actions = model
    return _policy_backup(indptr, indices, data, r, nonterminal, gamma, actions, v, s)


@njit(cache=True, inline="always")
def _csr_expectation(model, v, s):  # type: ignore[no-untyped-def]
    # sum_a pi(a|s) [r + gamma P v](s, a), 0 at a terminal state
    indptr, indices, data, r, nonterminal, gamma, pi = model
    x = 0.0
    if nonterminal[s]:
        for a in range(r.shape[1]):
            w = pi[s, a]
            if w != 0.0:
                x += w * _backup(indptr, indices, data, r, gamma, v, s, a)
    return x


@njit(inline="always")
def _jacobi_sweep(backup, model, S, v, v_new, blocks, bounds):  # type: ignore[no-untyped-def]
    # v_new(s) = backup(model, v, s) for every s, parallel over blocks of states; returns
    # ||v_new - v||_inf and puts min_s and max_s of v_new - v into bounds
    size = (S + blocks - 1) // blocks
    res = np.zeros(blocks)
    los = np.full(blocks, np.inf)
    his = np.full(blocks, -np.inf)
    for b in prange(blocks):
        lo = b * size
        hi = min(S, lo + size)
        m = 0.0
        dlo = np.inf
        dhi = -np.inf
        for s in range(lo, hi):
            x = backup(model, v, s)
            v_new[s] = x
            m, dlo, dhi = _track(m, dlo, dhi, x - v[s])
        res[b] = m
        los[b] = dlo
        his[b] = dhi
    bounds[0] = los.min()
    bounds[1] = his.max()
    return res.max()


@njit(cache=True, inline="always")
def _gs_sweep(backup, model, S, v, forward):  # type: ignore[no-untyped-def]
    # v(s) <- backup(model, v, s) in place, states 0..S-1 (forward) or S-1..0; returns the
    # largest in-place change
    m = 0.0
    for i in range(S):
        s = i if forward else S - 1 - i
        x = backup(model, v, s)
        d = abs(x - v[s])
        if d > m:
            m = d
        v[s] = x
    return m


@njit(parallel=True, cache=True, fastmath=False)
def optimality_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    v_new: Any,
    blocks: int,
    deterministic: bool,
    bounds: Any,
) -> float:  # pragma: no cover - compiled
    """``v_new = max_a [r + gamma P v]`` (0 at terminal states); return ``||v_new - v||_inf``.

    ``deterministic`` says every row of ``P`` holds one entry (probability 1), so the
    next state of row ``s*A + a`` is ``indices[s*A + a]``: the same sum, read with less
    memory traffic. ``bounds`` receives ``min_s`` and ``max_s`` of ``v_new - v`` (the
    MacQueen bounds' ingredients).
    """
    model = (indptr, indices, data, r, nonterminal, gamma, deterministic)
    return _jacobi_sweep(_csr_max, model, r.shape[0], v, v_new, blocks, bounds)


@njit(parallel=True, cache=True, fastmath=False)
def optimality_sweep_ell(
    idx: Any,
    prob: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    v_new: Any,
    blocks: int,
    bounds: Any,
) -> float:  # pragma: no cover - compiled
    """:func:`optimality_sweep` over ``P`` stored with a fixed number ``K`` of entries per
    row (``idx``, ``prob``: ``(S*A, K)``, padded with probability 0): the inner loop has a
    fixed length and no row pointers to read, which is what a model whose rows hold the same
    number of next states (a random MDP, a slippery grid) makes possible."""
    model = (idx, prob, r, nonterminal, gamma)
    return _jacobi_sweep(_ell_max, model, r.shape[0], v, v_new, blocks, bounds)


@njit(parallel=True, cache=True, fastmath=False)
def optimality_sweep_offsets(
    offset: Any,
    r32: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    v_new: Any,
    blocks: int,
    bounds: Any,
) -> float:  # pragma: no cover - compiled
    """:func:`optimality_sweep` of a deterministic model stored compactly: the next state of
    row ``s*A + a`` is ``s + offset[s*A + a]`` (``int16``) and the rewards are ``float32``
    (used only where that is exact, so the sums are the same to the bit). A sweep of a large
    grid reads half the bytes, and a sweep there is bound by memory traffic."""
    model = (offset, r32, nonterminal, gamma)
    return _jacobi_sweep(_offsets_max, model, r32.shape[0], v, v_new, blocks, bounds)


@njit(cache=True, fastmath=False)
def optimality_gs_sweep_offsets(
    offset: Any, r32: Any, nonterminal: Any, gamma: float, v: Any, forward: bool
) -> float:  # pragma: no cover - compiled
    """:func:`optimality_gs_sweep` over the compact deterministic model of
    :func:`optimality_sweep_offsets`."""
    model = (offset, r32, nonterminal, gamma)
    return _gs_sweep(_offsets_max, model, r32.shape[0], v, forward)


@njit(cache=True, fastmath=False)
def optimality_gs_sweep_ell(
    idx: Any, prob: Any, r: Any, nonterminal: Any, gamma: float, v: Any, forward: bool
) -> float:  # pragma: no cover - compiled
    """:func:`optimality_gs_sweep` over the fixed-width rows of :func:`optimality_sweep_ell`."""
    model = (idx, prob, r, nonterminal, gamma)
    return _gs_sweep(_ell_max, model, r.shape[0], v, forward)


@njit(parallel=True, cache=True, fastmath=False)
def improve(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    actions: Any,
    new_actions: Any,
    rel_noise: float,
) -> int:  # pragma: no cover - compiled
    """Policy improvement: ``new_actions[s] = argmax_a [r + gamma P v]``, keeping
    ``actions[s]`` unless another action is better by more than ``rel_noise * max(1, |q|)``.

    Returns how many states changed action. ``v`` must be 0 at terminal states.
    """
    S, A = r.shape
    changed = np.zeros(S, dtype=np.int64)
    for s in prange(S):
        cur = actions[s]
        if not nonterminal[s]:
            new_actions[s] = cur
            continue
        best = -np.inf
        best_a = 0
        q_cur = 0.0
        for a in range(A):
            q = _backup(indptr, indices, data, r, gamma, v, s, a)
            if a == cur:
                q_cur = q
            if q > best:
                best = q
                best_a = a
        if best - q_cur > rel_noise * max(1.0, abs(best)):
            new_actions[s] = best_a
            changed[s] = 1
        else:
            new_actions[s] = cur
    return changed.sum()


@njit(cache=True)
def evaluate_functional(
    nxt: Any, r_pi: Any, nonterminal: Any, gamma: float
) -> Any:  # pragma: no cover - compiled
    """Exact ``V^pi`` when every state has one successor ``nxt[s]`` (a deterministic policy
    on a deterministic model): ``V(s) = r^pi(s) + gamma V(nxt[s])``, 0 at terminals.

    The successor graph is a forest of paths into terminals or cycles; a cycle
    ``c_0 .. c_{L-1}`` has ``V(c_0) = sum_k gamma^k r(c_k) / (1 - gamma^L)``. Linear time.
    """
    S = nxt.shape[0]
    v = np.zeros(S)
    state = np.zeros(S, dtype=np.int8)  # 0 new, 1 on the current path, 2 done
    path = np.empty(S, dtype=np.int64)
    for s0 in range(S):
        if state[s0] == 2:
            continue
        top = 0
        s = s0
        while state[s] == 0 and nonterminal[s]:
            state[s] = 1
            path[top] = s
            top += 1
            s = nxt[s]
        if not nonterminal[s] and state[s] != 2:
            v[s] = 0.0
            state[s] = 2
        elif state[s] == 1:  # a cycle: path[i..top) with path[i] == s
            i = top - 1
            while path[i] != s:
                i -= 1
            acc = 0.0
            disc = 1.0
            for k in range(i, top):
                acc += disc * r_pi[path[k]]
                disc *= gamma
            v[s] = acc / (1.0 - disc)
            state[s] = 2
            for k in range(top - 1, i, -1):
                x = path[k]
                v[x] = r_pi[x] + gamma * v[nxt[x]]
                state[x] = 2
            top = i
        for k in range(top - 1, -1, -1):
            x = path[k]
            v[x] = r_pi[x] + gamma * v[nxt[x]]
            state[x] = 2
    return v


@njit(parallel=True, cache=True, fastmath=False)
def optimality_q_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    q: Any,
    q_new: Any,
    blocks: int,
) -> float:  # pragma: no cover - compiled
    """``q_new = r + gamma P v`` with ``v = max_a q`` given; return ``||q_new - q||_inf``."""
    S, A = r.shape
    size = (S + blocks - 1) // blocks
    res = np.zeros(blocks)
    for b in prange(blocks):
        lo = b * size
        hi = min(S, lo + size)
        m = 0.0
        for s in range(lo, hi):
            for a in range(A):
                x = _backup_live(indptr, indices, data, r, nonterminal, gamma, v, s, a)
                q_new[s, a] = x
                d = abs(x - q[s, a])
                if d > m:
                    m = d
        res[b] = m
    return res.max()


@njit(parallel=True, cache=True, fastmath=False)
def expectation_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    pi: Any,
    v: Any,
    v_new: Any,
    blocks: int,
) -> float:  # pragma: no cover - compiled
    """``v_new = sum_a pi(a|s) [r + gamma P v]`` (0 at terminals); return ``||v_new - v||_inf``."""
    model = (indptr, indices, data, r, nonterminal, gamma, pi)
    return _jacobi_sweep(_csr_expectation, model, r.shape[0], v, v_new, blocks, np.empty(2))


@njit(parallel=True, cache=True, fastmath=False)
def policy_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    actions: Any,
    v: Any,
    v_new: Any,
    blocks: int,
) -> float:  # pragma: no cover - compiled
    """``v_new = r(s, pi(s)) + gamma P(. | s, pi(s)) v`` for a deterministic policy."""
    model = (indptr, indices, data, r, nonterminal, gamma, actions)
    return _jacobi_sweep(_csr_policy, model, r.shape[0], v, v_new, blocks, np.empty(2))


@njit(parallel=True, cache=True, fastmath=False)
def q_from_v(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    q: Any,
) -> None:  # pragma: no cover - compiled
    """``q = r + gamma P v`` with terminal successors counting 0 (``bellman.q_backup``)."""
    S, A = r.shape
    for s in prange(S):
        for a in range(A):
            q[s, a] = _backup_live(indptr, indices, data, r, nonterminal, gamma, v, s, a)


# ----------------------------------------------------------------- Gauss-Seidel sweeps
# In-place sweeps on one thread (a parallel in-place sweep would race on ``v``). State ``s``
# is backed up from the values already updated in this sweep (``s' < s`` forward,
# ``s' > s`` backward) and the old ones elsewhere; the returned change is the in-place
# ``max_s |v_new(s) - v_old(s)|``, which is NOT the Jacobi change ``||L v - v||_inf`` that the
# stopping theorem needs: the planners certify with a Jacobi sweep before they stop.


@njit(cache=True, fastmath=False)
def optimality_gs_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    forward: bool,
    deterministic: bool,
) -> float:  # pragma: no cover - compiled
    """One in-place Gauss-Seidel sweep of ``v(s) <- max_a [r + gamma P v](s)`` (0 at terminals),
    states in order ``0..S-1`` (``forward``) or ``S-1..0``; returns the largest in-place change.
    """
    model = (indptr, indices, data, r, nonterminal, gamma, deterministic)
    return _gs_sweep(_csr_max, model, r.shape[0], v, forward)


@njit(cache=True, fastmath=False)
def optimality_q_gs_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    v: Any,
    q: Any,
    forward: bool,
) -> float:  # pragma: no cover - compiled
    """In-place Gauss-Seidel sweep of ``q(s, a) <- r + gamma P max_a' q``; ``v = max_a q``
    is kept current (``v(s)`` refreshed right after row ``s``). Terminal successors count 0.
    Returns the largest in-place change of ``q``.
    """
    S, A = r.shape
    m = 0.0
    for i in range(S):
        s = i if forward else S - 1 - i
        best = -np.inf
        for a in range(A):
            x = _backup_live(indptr, indices, data, r, nonterminal, gamma, v, s, a)
            d = abs(x - q[s, a])
            if d > m:
                m = d
            q[s, a] = x
            if x > best:
                best = x
        v[s] = best
    return m


@njit(cache=True, fastmath=False)
def policy_gs_sweep(
    indptr: Any,
    indices: Any,
    data: Any,
    r: Any,
    nonterminal: Any,
    gamma: float,
    actions: Any,
    v: Any,
    forward: bool,
) -> float:  # pragma: no cover - compiled
    """In-place Gauss-Seidel sweep of ``v(s) <- r(s, pi(s)) + gamma P(. | s, pi(s)) v``."""
    model = (indptr, indices, data, r, nonterminal, gamma, actions)
    return _gs_sweep(_csr_policy, model, r.shape[0], v, forward)
