"""Speed work for the compiled tabular path: a Q-learning kernel written for speed alone.

:func:`markovrl.tabular.kernels.q_learning_episodes` (the one TD loop with Q-learning's
``v(s') = max_a' Q(s', a')``) is the definition. :func:`q_learning_episodes` here does the
same draws and the same arithmetic with the loop laid out by hand for Q-learning only
(the greedy action of the next state is known from the target's pass unless the update
changed that row, and no branch for the other methods is left to fold), and
:class:`markovrl.tabular.QLearning` runs it; ``benchmarks/tabular.py`` times the two side
by side (docs/benchmarks.md, section tabular). ``tests/test_tabular.py`` checks that both
kernels leave the same tables, counts, returns, lengths and generator states on fixed
inputs. It stays only while such a measurement shows it pays (at least 10%).
"""

from __future__ import annotations

from numba import njit

from markovrl.tabular.kernels import draw_entry, reset_state, row_best, tie_pick

__all__ = ["q_learning_episodes"]


@njit(cache=True)
def q_learning_episodes(tables, model, run):  # type: ignore[no-untyped-def]
    """:func:`markovrl.tabular.kernels.q_learning_episodes`, the same arguments and results.

    The pass over ``Q(s', .)`` that gives the target's ``max_a' Q(s', a')`` also gives the
    greedy action (and tie count) of ``s'`` for the next step, reused unless the update
    just changed that row (``s' == s``).
    """
    q, _qb, counts, _counts_b = tables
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
        known = False  # (m, g, n) describe row s
        m = 0.0
        g = 0
        n = 1
        while True:
            if rng.random() < eps:
                a = int(rng.random() * A)
            else:
                if not known:
                    m, g, n = row_best(q, s, A)
                a = g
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
            t += 1
            steps += 1
            ret += r
            m, g, n = row_best(q, s2, A)
            target = r + (0.0 if term else gamma) * m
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
