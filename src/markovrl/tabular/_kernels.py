"""Compiled (numba) episode loops for tabular control (text 4.1-4.3), whole episodes per call.

Each kernel restates, inside its loop, a target that :mod:`markovrl.bellman` defines
(``q_learning_target``, ``sarsa_target``, ``expected_sarsa_target``,
``double_q_learning_target``, and the Monte Carlo return ``G_t = R_{t+1} + gamma G_{t+1}``)
and the environment's sampling rule from :mod:`markovrl.tabular._model`. They consume
random numbers in exactly the order the generic Python loop does, from the same two
generators (the learner's for exploration, the environment's ``np_random`` for
transitions), so both paths produce the same Q-table; ``tests/test_tabular.py``
checks this, and checks each target against the pure function.

Exploration draws (both paths): one ``u = rng.random()``; if ``u < epsilon`` the action
is ``int(rng.random() * A)``; otherwise the greedy action, and with ``tie_random`` one
more ``int(rng.random() * k)`` picks among ``k > 1`` tied maxima. Random integers are
made from ``random()`` in both paths so no integer-sampling algorithm has to agree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

Q_LEARNING = 0
SARSA = 1
EXPECTED_SARSA = 2
DOUBLE_Q = 3


@njit(cache=True, inline="always")
def _draw_entry(cum, lo, hi, rng, rule):  # type: ignore[no-untyped-def]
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
def _reset(start, reset_draws, init_cum, env_rng):  # type: ignore[no-untyped-def]
    if not reset_draws:
        return start
    u = env_rng.random()
    for k in range(init_cum.shape[0]):
        if init_cum[k] > u:
            return k
    return 0


@njit(cache=True, inline="always")
def _select(q, qb, use_b, s, A, eps, rng, tie_random):  # type: ignore[no-untyped-def]
    if rng.random() < eps:
        return int(rng.random() * A)
    best = q[s, 0] + qb[s, 0] if use_b else q[s, 0]
    a = 0
    n = 1
    for b in range(1, A):
        v = q[s, b] + qb[s, b] if use_b else q[s, b]
        if v > best:
            best = v
            a = b
            n = 1
        elif v == best:
            n += 1
    if tie_random and n > 1:
        k = int(rng.random() * n)
        for b in range(A):
            v = q[s, b] + qb[s, b] if use_b else q[s, b]
            if v == best:
                if k == 0:
                    return b
                k -= 1
    return a


@njit(cache=True, inline="always")
def _row_max(q, s, A):  # type: ignore[no-untyped-def]
    m = q[s, 0]
    for b in range(1, A):
        if q[s, b] > m:
            m = q[s, b]
    return m


@njit(cache=True, inline="always")
def _row_argmax(q, s, A):  # type: ignore[no-untyped-def]
    m = q[s, 0]
    a = 0
    for b in range(1, A):
        if q[s, b] > m:
            m = q[s, b]
            a = b
    return a


@njit(cache=True, inline="always")
def _row_best(q, s, A):  # type: ignore[no-untyped-def]
    # (max, first argmax, number of maxima) of row s in one pass: the max is _row_max's,
    # the argmax _row_argmax's, the count the tie count _select finds.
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
def _kth_max(q, s, A, m, k):  # type: ignore[no-untyped-def]
    # the k-th (0-based) action whose value equals the row's maximum m
    for b in range(A):
        if q[s, b] == m:
            if k == 0:
                return b
            k -= 1
    return 0


@njit(cache=True, inline="always")
def _expected_value(q, s, A, eps):  # type: ignore[no-untyped-def]
    # sum_a pi(a|s) Q(s, a) with pi epsilon-greedy (greedy mass on the first maximum), summed
    # left to right as numpy's add.reduce does for rows of fewer than 8 actions.
    g = _row_argmax(q, s, A)
    base = eps / A
    top = (1.0 - eps) * 1.0 + base
    low = (1.0 - eps) * 0.0 + base
    acc = (top if g == 0 else low) * q[s, 0]
    for b in range(1, A):
        acc += (top if g == b else low) * q[s, b]
    return acc


@njit(cache=True)
def q_learning_episodes(  # type: ignore[no-untyped-def]
    q,
    counts,
    indptr,
    next_state,
    cum,
    reward,
    done,
    rule,
    deterministic,
    reset_draws,
    init_cum,
    start,
    time_limit,
    first_s0,
    gamma,
    eps_arr,
    alpha_arr,
    one_over_n,
    tie_random,
    max_steps,
    rng,
    env_rng,
    ep_returns,
    ep_lengths,
):
    """Q-learning episodes: :func:`td_episodes` with ``method=Q_LEARNING``, the same draws
    and arithmetic, written for speed.

    The pass over ``Q(s', .)`` that gives the target's ``max_a' Q(s', a')`` also gives the
    greedy action (and tie count) of ``s'`` for the next step, reused unless the update
    just changed that row (``s' == s``). With ``deterministic`` (every row one entry, the
    :data:`RULE_MDP` rule draws nothing) entry ``s * A + a`` is the transition itself.
    """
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
            s = _reset(start, reset_draws, init_cum, env_rng)
        ret = 0.0
        t = 0
        known = False  # (g_m, g_a, g_n) describe row s
        g_m = 0.0
        g_a = 0
        g_n = 1
        while True:
            if rng.random() < eps:
                a = int(rng.random() * A)
            else:
                if not known:
                    g_m, g_a, g_n = _row_best(q, s, A)
                a = g_a
                if tie_random and g_n > 1:
                    j = int(rng.random() * g_n)
                    a = j if g_n == A else _kth_max(q, s, A, g_m, j)
            row = s * A + a
            if deterministic:
                k = row
            else:
                k = _draw_entry(cum, indptr[row], indptr[row + 1], env_rng, rule)
            s2 = next_state[k]
            r = reward[k]
            term = done[k]
            t += 1
            steps += 1
            ret += r
            g_m, g_a, g_n = _row_best(q, s2, A)
            target = r + (0.0 if term else gamma) * g_m
            if one_over_n:
                counts[s, a] += 1
                alpha = 1.0 / counts[s, a]
            old = q[s, a]
            q[s, a] = old + alpha * (target - old)
            if term or t >= limit:
                ep_returns[e] = ret
                ep_lengths[e] = t
                break
            if steps >= max_steps:
                ep_returns[e] = ret
                ep_lengths[e] = t
                return e + 1, steps, True
            known = s2 != s
            s = s2
        if steps >= max_steps:
            return e + 1, steps, False
    return n_ep, steps, False


@njit(cache=True)
def td_episodes(  # type: ignore[no-untyped-def]
    method,
    q,
    qb,
    counts,
    counts_b,
    indptr,
    next_state,
    cum,
    reward,
    done,
    rule,
    deterministic,
    reset_draws,
    init_cum,
    start,
    time_limit,
    first_s0,
    gamma,
    eps_arr,
    alpha_arr,
    one_over_n,
    tie_random,
    max_steps,
    rng,
    env_rng,
    ep_returns,
    ep_lengths,
):
    """Run up to ``len(eps_arr)`` episodes of a TD method; stop early after ``max_steps`` steps.

    Returns ``(episodes started, steps taken, whether the last one was cut by max_steps)``.
    """
    A = q.shape[1]
    steps = 0
    use_b = method == DOUBLE_Q
    n_ep = eps_arr.shape[0]
    for e in range(n_ep):
        eps = eps_arr[e]
        alpha0 = alpha_arr[e]
        if e == 0 and first_s0 >= 0:
            s = first_s0
        else:
            s = _reset(start, reset_draws, init_cum, env_rng)
        ret = 0.0
        t = 0
        a = 0
        if method == SARSA:
            a = _select(q, qb, False, s, A, eps, rng, tie_random)
        while True:
            if method != SARSA:
                a = _select(q, qb, use_b, s, A, eps, rng, tie_random)
            row = s * A + a
            if deterministic:
                k = row
            else:
                k = _draw_entry(cum, indptr[row], indptr[row + 1], env_rng, rule)
            s2 = next_state[k]
            r = reward[k]
            term = done[k]
            t += 1
            steps += 1
            ret += r
            trunc = (not term) and time_limit > 0 and t >= time_limit
            disc = 0.0 if term else gamma
            a2 = 0
            which = 0
            if method == Q_LEARNING:
                target = r + disc * _row_max(q, s2, A)
            elif method == SARSA:
                if not term:
                    a2 = _select(q, qb, False, s2, A, eps, rng, tie_random)
                target = r + disc * q[s2, a2]
            elif method == EXPECTED_SARSA:
                target = r + disc * _expected_value(q, s2, A, eps)
            elif rng.random() < 0.5:  # double Q, update A: select with A, value with B
                target = r + disc * qb[s2, _row_argmax(q, s2, A)]
            else:
                target = r + disc * q[s2, _row_argmax(qb, s2, A)]
                which = 1
            if which == 0:
                if one_over_n:
                    counts[s, a] += 1
                    alpha = 1.0 / counts[s, a]
                else:
                    alpha = alpha0
                q[s, a] = q[s, a] + alpha * (target - q[s, a])
            else:
                if one_over_n:
                    counts_b[s, a] += 1
                    alpha = 1.0 / counts_b[s, a]
                else:
                    alpha = alpha0
                qb[s, a] = qb[s, a] + alpha * (target - qb[s, a])
            if term or trunc:
                ep_returns[e] = ret
                ep_lengths[e] = t
                break
            if steps >= max_steps:
                ep_returns[e] = ret
                ep_lengths[e] = t
                return e + 1, steps, True
            s = s2
            a = a2
        if steps >= max_steps:
            return e + 1, steps, False
    return n_ep, steps, False


@njit(cache=True)
def mc_episodes(  # type: ignore[no-untyped-def]
    q,
    counts,
    first_t,
    indptr,
    next_state,
    cum,
    reward,
    done,
    rule,
    deterministic,
    reset_draws,
    init_cum,
    start,
    time_limit,
    first_s0,
    gamma,
    eps_arr,
    alpha_arr,
    one_over_n,
    tie_random,
    first_visit,
    max_steps,
    rng,
    env_rng,
    ep_returns,
    ep_lengths,
    buf_s,
    buf_a,
    buf_r,
):
    """Monte Carlo control episodes (epsilon-soft, first- or every-visit); see :func:`td_episodes`.

    ``first_t`` (``S * A`` entries, all -1) is scratch space returned to -1. The buffers
    grow when an episode outlasts them; the (possibly new) buffers are returned too.
    """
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
            s = _reset(start, reset_draws, init_cum, env_rng)
        T = 0
        ret = 0.0
        while True:
            a = _select(q, q, False, s, A, eps, rng, tie_random)
            row = s * A + a
            if deterministic:
                k = row
            else:
                k = _draw_entry(cum, indptr[row], indptr[row + 1], env_rng, rule)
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
            return e + 1, steps, cut, buf_s, buf_a, buf_r
    return n_ep, steps, False, buf_s, buf_a, buf_r
