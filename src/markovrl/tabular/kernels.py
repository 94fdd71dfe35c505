"""Compiled (numba) episode loops for tabular control (text 4.1-4.3), whole episodes per call.

One TD loop, :func:`td_episodes`, runs every TD method; a method is its ``v(s')``, the
value of the next state its target ``y = r + gamma (1 - terminated) v(s')`` bootstraps
from (``q_learning_value``, ``sarsa_value``, ``expected_sarsa_value``, ``double_q_value``:
the compiled restatements of :mod:`markovrl.bellman`'s ``q_learning_target``,
``sarsa_target``, ``expected_sarsa_target`` and ``double_q_learning_target``), and its
kernel (``q_learning_episodes`` ...) is the loop compiled with that function. Monte Carlo
control (:func:`mc_episodes`) updates after each episode from the return
``G_t = R_{t+1} + gamma G_{t+1}``. The environment's sampling rule is that of
:mod:`markovrl.tabular.steppable`.

The kernels consume random numbers in exactly the order the generic Python loop of
:mod:`markovrl.tabular.learners` does, from the same two generators (the learner's for
exploration, the environment's ``np_random`` for transitions), so both paths produce the
same Q-table; ``tests/test_tabular.py`` checks this, and checks each ``v(s')`` against the
learners' and :mod:`markovrl.bellman`'s.

Exploration draws (both paths): one ``u = rng.random()``; if ``u < epsilon`` the action
is ``int(rng.random() * A)``; otherwise the greedy action, and with ``tie_random`` one
more ``int(rng.random() * k)`` picks among ``k > 1`` tied maxima. Random integers are
made from ``random()`` in both paths so no integer-sampling algorithm has to agree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "double_q_episodes",
    "draw_entry",
    "expected_sarsa_episodes",
    "mc_episodes",
    "q_learning_episodes",
    "reset_state",
    "row_best",
    "sarsa_episodes",
    "td_episodes",
    "tie_pick",
]


@njit(cache=True, inline="always")
def draw_entry(cum, lo, hi, rng, rule):  # type: ignore[no-untyped-def]
    """The entry ``k`` in ``lo..hi-1`` of a model row that the environment's rule draws."""
    if rule == 0:  # markovrl / TabularMDP.step
        if hi - lo == 1:
            return lo
        u = rng.random() * cum[hi - 1]
        for k in range(lo, hi):
            if cum[k] > u:
                return k
        return hi - 1
    u = rng.random()  # toy-text categorical_sample: argmax(cumsum > u)
    for k in range(lo, hi):
        if cum[k] > u:
            return k
    return lo


@njit(cache=True)
def reset_state(start, reset_draws, init_cum, env_rng):  # type: ignore[no-untyped-def]
    """The first state of an episode: ``start``, or drawn from the initial distribution."""
    if not reset_draws:
        return start
    u = env_rng.random()
    for k in range(init_cum.shape[0]):
        if init_cum[k] > u:
            return k
    return 0


@njit(cache=True, inline="always")
def row_best(q, s, A):  # type: ignore[no-untyped-def]
    """``(max, first argmax, number of maxima)`` of row ``s`` of ``q``, in one pass."""
    m = q[s, 0]
    a = 0
    n = 1
    for b in range(1, A):
        v = q[s, b]
        if v > m:
            m = v
            a = b
            n = 1
        elif v == m:
            n += 1
    return m, a, n


@njit(cache=True, inline="always")
def tie_pick(q, s, A, m, n, u):  # type: ignore[no-untyped-def]
    """The ``int(u * n)``-th (0-based) of the ``n > 1`` actions of row ``s`` of ``q`` whose
    value is the row's maximum ``m``: a greedy tie broken by the uniform ``u``."""
    j = int(u * n)
    if n == A:  # every action ties
        return j
    for b in range(A):
        if q[s, b] == m:
            if j == 0:
                return b
            j -= 1
    return 0


# ---------------------------------------------------------------- the targets' v(s')
# Each is (q, qb, s', a', m, g, eps, coin) -> (v(s'), which table to update), with (m, g)
# the maximum and first argmax of the acting row of s' (Q(s', .), or Q_A + Q_B for double
# Q), which the loop has at hand, and coin double Q's uniform draw (0 for the others);
# tests/test_tabular.py checks each against the learners'. (No helper here takes the
# generator: handing it to an inlined function slows the loop down markedly.)


@njit(cache=True, inline="always")
def q_learning_value(q, qb, s2, a2, m, g, eps, coin):  # type: ignore[no-untyped-def]
    return m, 0  # max_a' Q(s', a')


@njit(cache=True, inline="always")
def sarsa_value(q, qb, s2, a2, m, g, eps, coin):  # type: ignore[no-untyped-def]
    return q[s2, a2], 0  # Q(s', a'), a' the next action taken


@njit(cache=True, inline="always")
def expected_sarsa_value(q, qb, s2, a2, m, g, eps, coin):  # type: ignore[no-untyped-def]
    # sum_a pi(a|s') Q(s', a), pi epsilon-greedy with its greedy mass on the first maximum g,
    # summed left to right as numpy's add.reduce does for rows of fewer than 8 actions
    A = q.shape[1]
    base = eps / A
    top = (1.0 - eps) * 1.0 + base
    low = (1.0 - eps) * 0.0 + base
    acc = (top if g == 0 else low) * q[s2, 0]
    for b in range(1, A):
        acc += (top if g == b else low) * q[s2, b]
    return acc, 0


@njit(cache=True, inline="always")
def double_q_value(q, qb, s2, a2, m, g, eps, coin):  # type: ignore[no-untyped-def]
    A = q.shape[1]
    if coin < 0.5:  # update A: select with A, value with B
        return qb[s2, row_best(q, s2, A)[1]], 0
    return q[s2, row_best(qb, s2, A)[1]], 1


# ---------------------------------------------------------------- the TD loop


@njit(inline="always")
def td_episodes(v_next, next_action_first, two_tables, tables, model, run):  # type: ignore[no-untyped-def]
    """Up to ``len(eps_arr)`` episodes of the TD method whose ``v(s')`` is ``v_next``; stop
    early after ``max_steps`` steps. Returns ``(episodes started, steps taken, whether the
    last one was cut by max_steps)``.

    ``tables`` is ``(q, qb, counts, counts_b)`` (``qb`` and ``counts_b`` are
    ``q`` and ``counts`` but for double Q); ``model`` is
    :meth:`markovrl.tabular.steppable.SteppableModel.kernel_arrays`; ``run`` is ``(first_s0, gamma, eps_arr, alpha_arr, one_over_n, tie_random,
    max_steps, rng, env_rng, ep_returns, ep_lengths)``: the first state (-1: reset), the
    per-episode epsilon and alpha, and the arrays the episodes' returns and lengths fill.

    Text 4.2's flow: act epsilon-greedily on ``acting`` (``q``, or double Q's kept
    ``Q_A + Q_B``), step the model, ``y = r + gamma (1 - terminated) v(s')``,
    ``Q(s, a) <- Q(s, a) + alpha (y - Q(s, a))`` on the table ``v_next`` names (``q`` or
    ``qb``, which may be the same array). With ``next_action_first`` (SARSA) the next
    action is drawn before the update, and is the ``a'`` of ``v(s')``. The pass over the
    acting row of ``s'`` that ``v(s')`` reads serves the next greedy choice too, unless the
    update just changed that row (``s' == s``). With ``deterministic`` (every row one entry,
    the :data:`RULE_MDP` rule draws nothing) entry ``s * A + a`` is the transition itself.
    Each method's kernel below is this loop with its ``v(s')``.
    """
    q, qb, counts, counts_b = tables
    acting = q + qb if two_tables else q  # double Q acts on Q_A + Q_B, kept entry by entry
    indptr, next_state, cum, reward, done, rule, deterministic, reset_draws, init_cum = model[:9]
    start, time_limit = model[9:]
    first_s0, gamma, eps_arr, alpha_arr, one_over_n, tie_random, max_steps = run[:7]
    rng, env_rng, ep_returns, ep_lengths = run[7:]
    A = q.shape[1]
    steps = 0
    n_ep = eps_arr.shape[0]
    limit = time_limit if time_limit > 0 else max_steps + 1
    for e in range(n_ep):
        eps = eps_arr[e]
        alpha = alpha_arr[e]
        if e == 0 and first_s0 >= 0:
            s = first_s0
        else:
            s = reset_state(start, reset_draws, init_cum, env_rng)
        ret = 0.0
        t = 0
        known = False  # whether (m, g, n) is the row best of the acting row of s
        chosen = False  # whether a2 is already the action in s (SARSA's a')
        m = 0.0
        g = 0
        n = 1
        a2 = 0
        while True:
            if chosen:
                a = a2
            elif rng.random() < eps:  # epsilon-greedy, on the row best at hand
                a = int(rng.random() * A)
            else:
                if not known:
                    m, g, n = row_best(acting, s, A)
                a = g
                if tie_random and n > 1:
                    a = tie_pick(acting, s, A, m, n, rng.random())
            row = s * A + a
            if deterministic:
                k = row
            else:
                k = draw_entry(cum, indptr[row], indptr[row + 1], env_rng, rule)
            s2 = next_state[k]
            r = reward[k]
            term = done[k]
            t += 1
            steps += 1
            ret += r
            m, g, n = row_best(acting, s2, A)
            a2 = 0
            if next_action_first and not term:  # SARSA's a', drawn before the update
                if rng.random() < eps:
                    a2 = int(rng.random() * A)
                else:
                    a2 = g
                    if tie_random and n > 1:
                        a2 = tie_pick(acting, s2, A, m, n, rng.random())
            coin = rng.random() if two_tables else 0.0  # double Q's: which table to update
            v, which = v_next(q, qb, s2, a2, m, g, eps, coin)
            target = r + (0.0 if term else gamma) * v
            # the update, written out once per table: every way of folding the two into one
            # (a helper, a table chosen by `which`) ran this loop markedly slower
            if which == 0:
                if one_over_n:
                    counts[s, a] += 1
                    alpha = 1.0 / counts[s, a]
                old = q[s, a]
                q[s, a] = old + alpha * (target - old)
            else:
                if one_over_n:
                    counts_b[s, a] += 1
                    alpha = 1.0 / counts_b[s, a]
                old = qb[s, a]
                qb[s, a] = old + alpha * (target - old)
            if two_tables:
                acting[s, a] = q[s, a] + qb[s, a]
            if term or t >= limit:
                ep_returns[e] = ret
                ep_lengths[e] = t
                break
            if steps >= max_steps:
                ep_returns[e] = ret
                ep_lengths[e] = t
                return e + 1, steps, True
            known = s2 != s  # the update changed the row best only if s' == s
            chosen = next_action_first
            s = s2
        if steps >= max_steps:
            return e + 1, steps, False
    return n_ep, steps, False


# Each method's kernel: the loop above with its v(s'), compiled and cached one by one.


@njit(cache=True)
def q_learning_episodes(tables, model, run):  # type: ignore[no-untyped-def]
    return td_episodes(q_learning_value, False, False, tables, model, run)


@njit(cache=True)
def sarsa_episodes(tables, model, run):  # type: ignore[no-untyped-def]
    return td_episodes(sarsa_value, True, False, tables, model, run)


@njit(cache=True)
def expected_sarsa_episodes(tables, model, run):  # type: ignore[no-untyped-def]
    return td_episodes(expected_sarsa_value, False, False, tables, model, run)


@njit(cache=True)
def double_q_episodes(tables, model, run):  # type: ignore[no-untyped-def]
    return td_episodes(double_q_value, False, True, tables, model, run)


@njit(cache=True)
def mc_episodes(tables, model, run, first_visit, buffers):  # type: ignore[no-untyped-def]
    """Monte Carlo control episodes (epsilon-soft, first- or every-visit); see :func:`td_episodes`.

    ``tables`` is ``(q, counts, first_t)``; ``first_t`` (``S * A`` entries, all -1) is
    scratch space returned to -1. ``buffers`` (states, actions, rewards) grow when an
    episode outlasts them; the (possibly new) buffers are returned too.
    """
    q, counts, first_t = tables
    buf_s, buf_a, buf_r = buffers
    indptr, next_state, cum, reward, done, rule, deterministic, reset_draws, init_cum = model[:9]
    start, time_limit = model[9:]
    first_s0, gamma, eps_arr, alpha_arr, one_over_n, tie_random, max_steps = run[:7]
    rng, env_rng, ep_returns, ep_lengths = run[7:]
    A = q.shape[1]
    steps = 0
    n_ep = eps_arr.shape[0]
    cut = False
    for e in range(n_ep):
        eps = eps_arr[e]
        alpha0 = alpha_arr[e]
        if e == 0 and first_s0 >= 0:
            s = first_s0
        else:
            s = reset_state(start, reset_draws, init_cum, env_rng)
        T = 0
        ret = 0.0
        while True:
            if rng.random() < eps:  # epsilon-greedy, written out as in td_episodes
                a = int(rng.random() * A)
            else:
                m, a, n = row_best(q, s, A)
                if tie_random and n > 1:
                    a = tie_pick(q, s, A, m, n, rng.random())
            row = s * A + a
            if deterministic:
                k = row
            else:
                k = draw_entry(cum, indptr[row], indptr[row + 1], env_rng, rule)
            s2 = next_state[k]
            r = reward[k]
            term = done[k]
            if T == buf_s.shape[0]:
                n2 = 2 * T
                bs = np.empty(n2, np.int64)
                ba = np.empty(n2, np.int64)
                br = np.empty(n2, np.float64)
                bs[:T] = buf_s[:T]
                ba[:T] = buf_a[:T]
                br[:T] = buf_r[:T]
                buf_s, buf_a, buf_r = bs, ba, br
            buf_s[T] = s
            buf_a[T] = a
            buf_r[T] = r
            T += 1
            steps += 1
            ret += r
            trunc = (not term) and time_limit > 0 and T >= time_limit
            if term or trunc:
                break
            if steps >= max_steps:
                cut = True
                break
            s = s2
        ep_returns[e] = ret
        ep_lengths[e] = T
        if first_visit:
            for t in range(T):
                sa = buf_s[t] * A + buf_a[t]
                if first_t[sa] < 0:
                    first_t[sa] = t
        G = 0.0
        for t in range(T - 1, -1, -1):
            G = buf_r[t] + gamma * G
            st = buf_s[t]
            at = buf_a[t]
            if first_visit and first_t[st * A + at] != t:
                continue
            if one_over_n:
                counts[st, at] += 1
                alpha = 1.0 / counts[st, at]
            else:
                alpha = alpha0
            q[st, at] = q[st, at] + alpha * (G - q[st, at])
        if first_visit:
            for t in range(T):
                first_t[buf_s[t] * A + buf_a[t]] = -1
        if steps >= max_steps:
            return e + 1, steps, cut, (buf_s, buf_a, buf_r)
    return n_ep, steps, False, (buf_s, buf_a, buf_r)
