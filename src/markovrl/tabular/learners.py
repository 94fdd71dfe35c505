"""Model-free tabular control (text 3.4 and 4): Q-learning, SARSA, expected SARSA, double Q, Monte Carlo.

Every TD update here is the text's ``Q(s, a) <- Q(s, a) + alpha [y - Q(s, a)]`` with the
target ``y = r + discount * v(s')`` from :func:`markovrl.bellman.bellman_target` (each
method chooses ``v(s')`` exactly as its named target in :mod:`markovrl.bellman` does, which
the tests check) and the Bellman error ``y - Q(s, a)`` (:func:`markovrl.bellman.bellman_error`
in :meth:`_TDLearner.update`; the generic loops subtract inline, the same number):

- :class:`QLearning` (off-policy): ``y = r + gamma max_a' Q(s', a')`` (4, 4.2).
- :class:`SARSA` (on-policy): ``y = r + gamma Q(s', a')`` with ``a'`` the next action taken.
- :class:`ExpectedSARSA` (on-policy): ``y = r + gamma sum_a' pi(a'|s') Q(s', a')`` under
  the epsilon-greedy ``pi``.
- :class:`DoubleQLearning` (off-policy, van Hasselt 2010): two tables; a coin picks which
  one to update, selecting ``a*`` with it and valuing ``a*`` with the other.
- :class:`MonteCarloControl` (on-policy, epsilon-soft): after each episode, move
  ``Q(s, a)`` toward the return ``G_t = R_{t+1} + gamma G_{t+1}`` of the first (or every)
  visit, by default as a sample average (``alpha = 1 / N(s, a)``).

Termination is folded into the discount (``gamma * (1 - terminated)``); a truncated
episode (time limit) still bootstraps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import numpy as np

from markovrl.bellman import bellman_error, bellman_target
from markovrl.mdp import discounted_return
from markovrl.tabular import _kernels as K
from markovrl.tabular.base import TabularLearner
from markovrl.tabular.config import MonteCarloConfig, TabularConfig

__all__ = [
    "SARSA",
    "DoubleQLearning",
    "ExpectedSARSA",
    "MonteCarloControl",
    "QLearning",
    "TDUpdate",
    "expected_value_epsilon_greedy",
]


class TDUpdate(NamedTuple):
    """One TD step: the target ``y``, the Bellman error ``y - Q(s, a)`` and the new ``Q(s, a)``."""

    target: float
    error: float
    value: float


def _first_argmax(row: Any) -> int:
    """``argmax`` with ties to the lowest index (as ``numpy.argmax``), on a list or an array row."""
    m = max(row)
    for i, v in enumerate(row):
        if v == m:
            return i
    return 0  # pragma: no cover - a row of NaNs


def expected_value_epsilon_greedy(row: Any, epsilon: float) -> float:
    """``sum_a pi(a|s') Q(s', a)`` under the epsilon-greedy ``pi`` (greedy mass on the first
    maximum), summed left to right: the value :func:`markovrl.bellman.expected_sarsa_target`
    bootstraps from with :func:`markovrl.policies.epsilon_greedy`, on one row."""
    A = len(row)
    g = _first_argmax(row)
    base = epsilon / A
    top = (1.0 - epsilon) * 1.0 + base
    low = (1.0 - epsilon) * 0.0 + base
    acc = (top if g == 0 else low) * row[0]
    for b in range(1, A):
        acc += (top if g == b else low) * row[b]
    return float(acc)


def _select(row: list[float], epsilon: float, draw: Callable[[], float], A: int, tie: bool) -> int:
    """Epsilon-greedy on one list row with draws from ``draw``: the rule of
    :meth:`TabularLearner.select_action` (the generic loops write it inline)."""
    if draw() < epsilon:
        return int(draw() * A)
    m = max(row)
    if tie and (nt := row.count(m)) > 1:
        j = int(draw() * nt)  # the j-th maximum
        if nt == A:  # every action ties
            a = j
        else:
            a = row.index(m)
            while j:
                a = row.index(m, a + 1)
                j -= 1
        return a
    return row.index(m)


class _TDLearner(TabularLearner):
    """The TD loop of text 4.2, shared by the four TD methods.

    Generic episodes run in one Python loop per method (:meth:`_generic_chunk`), with the
    table as Python lists of rows, exploration numbers drawn in blocks
    (:class:`markovrl.tabular.base.Uniforms`) and epsilon-greedy written inline: the same
    draws in the same order as the kernel. Each target is
    :func:`markovrl.bellman.bellman_target` with the method's ``v(s')``, the same number
    the named targets of :mod:`markovrl.bellman` give (tests check it).
    """

    Config: ClassVar[type] = TabularConfig

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        """``(v(s'), index of the table to update)``."""
        raise NotImplementedError  # pragma: no cover

    def update(
        self,
        s: int,
        a: int,
        r: float,
        s2: int,
        terminated: bool,
        *,
        alpha: float | None = None,
        a2: int = 0,
        epsilon: float | None = None,
    ) -> TDUpdate:
        """Apply one TD update from the transition ``(s, a, r, s')`` and return it.

        ``Q(s, a) <- Q(s, a) + alpha [y - Q(s, a)]`` with ``y = r + gamma (1 - terminated) v(s')``
        (text 4). ``alpha`` defaults to the current episode's scheduled rate (``1/N(s, a)``
        with that schedule); ``a2`` is SARSA's next action; ``epsilon`` is expected
        SARSA's target policy (default: the current episode's).
        """
        if alpha is None:
            alpha = self.alpha_at(self.episodes_done)
        if epsilon is None:
            epsilon = self.epsilon_at(self.episodes_done)
        tabs: list[Any] = self._rows if self._rows is not None else self._tables_list()
        discount = self.config.gamma * (1.0 - float(terminated))
        v, k = self._v_next(tabs, s2, a2, epsilon)
        y = bellman_target(float(r), discount, v)
        row = tabs[k][s]
        old = row[a]
        delta = bellman_error(y, old)
        new = old + self._alpha_for_table(k, s, a, alpha) * delta
        row[a] = new
        return TDUpdate(float(y), float(delta), float(new))

    def _alpha_for_table(self, k: int, s: int, a: int, alpha: float) -> float:
        return self._alpha_for(s, a, alpha)

    def _tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.q, self.q, self.counts, self.counts

    def _loop_setup(self, n: int) -> tuple[Any, ...]:
        eps, alpha = self._schedules(n)
        assert self._rows is not None and self._crows is not None
        return (
            eps.tolist(), alpha.tolist(), self._rows, self._crows,
            self.config.alpha_schedule == "1/N", self._uniforms.next, self.env.step,
            self._episode_start, self.n_actions, self._tie_random, float(self.config.gamma),
        )  # fmt: skip

    def _compiled_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        assert m is not None
        s0 = self._first_state()
        eps, alpha = self._schedules(n)
        rets = np.zeros(n)
        lens = np.zeros(n, dtype=np.int64)
        qa, qb, ca, cb = self._tables()
        model = (
            m.indptr, m.next_state, m.cum, m.reward, m.done, m.rule, m.deterministic,
            m.reset_draws, m.init_cum, m.start, self.time_limit, s0, float(self.config.gamma),
            eps, alpha, self.config.alpha_schedule == "1/N", self._tie_random, int(max_steps),
            self.rng, self.env.unwrapped.np_random, rets, lens,
        )  # fmt: skip
        if self.method == K.Q_LEARNING:
            ne, steps, _cut = K.q_learning_episodes(qa, ca, *model)
        else:
            ne, steps, _cut = K.td_episodes(self.method, qa, qb, ca, cb, *model)
        self.episodes_done += int(ne)
        self.steps_done += int(steps)
        return rets[:ne], lens[:ne]


class QLearning(_TDLearner):
    """Q-learning (text 4): off-policy TD control toward ``r + gamma max_a' Q(s', a')``.

    The target is :func:`markovrl.bellman.q_learning_target`'s (``bellman_target`` with
    ``v(s') = max_a' Q(s', a')``).

    Example:
        >>> from markovrl.envs.make import make_env
        >>> agent = QLearning(make_env("markovrl/GridMaze-v0"), TabularConfig(alpha=0.5, gamma=0.9))
        >>> agent.update(0, 3, 1.0, 1, False).value  # the text's first step: Q(0, right) = 0.5
        0.5
    """

    name = "q-learning"
    method = K.Q_LEARNING

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        return max(tabs[0][s2]), 0

    def _generic_chunk(self, n: int, max_steps: int) -> tuple[list[float], list[int]]:
        # select_action and update in one loop. max Q(s', .) serves the target and, unless
        # the update just changed that row (s' == s), the next step's greedy choice.
        eps_l, alpha_l, tabs, ctabs, one_over_n, draw, step, start, A, tie, gamma = (
            self._loop_setup(n)
        )
        rows, crows = tabs[0], ctabs[0]
        target = bellman_target
        rets: list[float] = []
        lens: list[int] = []
        left = max_steps
        for e in range(n):
            if left <= 0:
                break
            epsilon = eps_l[e]
            alpha = alpha_l[e]
            stop = self._stop_after(left)
            s = start()
            row = rows[s]
            m = max(row)
            ret = 0.0
            t = 0
            while True:
                if draw() < epsilon:
                    a = int(draw() * A)
                elif tie and (nt := row.count(m)) > 1:
                    j = int(draw() * nt)  # the j-th maximum
                    if nt == A:  # every action ties
                        a = j
                    else:
                        a = row.index(m)
                        while j:
                            a = row.index(m, a + 1)
                            j -= 1
                else:
                    a = row.index(m)
                obs, r, term, trunc, _ = step(a)
                s2 = int(obs)
                t += 1
                ret += r
                row2 = rows[s2]
                m2 = max(row2)
                y = target(float(r), 0.0 if term else gamma, m2)
                if one_over_n:
                    c = crows[s][a] + 1
                    crows[s][a] = c
                    alpha = 1.0 / c
                old = row[a]
                row[a] = old + alpha * (y - old)
                if term or trunc or t >= stop:
                    break
                if s2 == s:
                    m2 = max(row2)
                s = s2
                row = row2
                m = m2
            rets.append(float(ret))
            lens.append(t)
            left -= t
        return rets, lens


class SARSA(_TDLearner):
    """SARSA: on-policy TD control toward ``r + gamma Q(s', a')``, ``a'`` the action taken next
    (:func:`markovrl.bellman.sarsa_target`)."""

    name = "sarsa"
    method = K.SARSA

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        return tabs[0][s2][a2], 0

    def _generic_chunk(self, n: int, max_steps: int) -> tuple[list[float], list[int]]:
        # a' is chosen (from the row before the update) ahead of the update, as the kernel does
        eps_l, alpha_l, tabs, ctabs, one_over_n, draw, step, start, A, tie, gamma = (
            self._loop_setup(n)
        )
        rows, crows = tabs[0], ctabs[0]
        target = bellman_target
        rets: list[float] = []
        lens: list[int] = []
        left = max_steps
        for e in range(n):
            if left <= 0:
                break
            epsilon = eps_l[e]
            alpha = alpha_l[e]
            stop = self._stop_after(left)
            s = start()
            row = rows[s]
            a = _select(row, epsilon, draw, A, tie)
            ret = 0.0
            t = 0
            while True:
                obs, r, term, trunc, _ = step(a)
                s2 = int(obs)
                t += 1
                ret += r
                row2 = rows[s2]
                if term:
                    a2 = 0
                elif draw() < epsilon:
                    a2 = int(draw() * A)
                else:
                    m = max(row2)
                    if tie and (nt := row2.count(m)) > 1:
                        j = int(draw() * nt)  # the j-th maximum
                        if nt == A:  # every action ties
                            a2 = j
                        else:
                            a2 = row2.index(m)
                            while j:
                                a2 = row2.index(m, a2 + 1)
                                j -= 1
                    else:
                        a2 = row2.index(m)
                y = target(float(r), 0.0 if term else gamma, row2[a2])
                if one_over_n:
                    c = crows[s][a] + 1
                    crows[s][a] = c
                    alpha = 1.0 / c
                old = row[a]
                row[a] = old + alpha * (y - old)
                if term or trunc or t >= stop:
                    break
                s = s2
                row = row2
                a = a2
            rets.append(float(ret))
            lens.append(t)
            left -= t
        return rets, lens


class ExpectedSARSA(_TDLearner):
    """Expected SARSA: TD control toward the expectation of ``Q(s', .)`` under epsilon-greedy
    (:func:`markovrl.bellman.expected_sarsa_target` with :func:`markovrl.policies.epsilon_greedy`)."""

    name = "expected-sarsa"
    method = K.EXPECTED_SARSA

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        return expected_value_epsilon_greedy(tabs[0][s2], epsilon), 0

    def _generic_chunk(self, n: int, max_steps: int) -> tuple[list[float], list[int]]:
        # expected_value_epsilon_greedy inline, its weights fixed per episode; max Q(s', .)
        # also serves the next greedy choice as in Q-learning's loop
        eps_l, alpha_l, tabs, ctabs, one_over_n, draw, step, start, A, tie, gamma = (
            self._loop_setup(n)
        )
        rows, crows = tabs[0], ctabs[0]
        target = bellman_target
        rets: list[float] = []
        lens: list[int] = []
        left = max_steps
        rest = range(1, A)
        for e in range(n):
            if left <= 0:
                break
            epsilon = eps_l[e]
            alpha = alpha_l[e]
            base = epsilon / A
            top = (1.0 - epsilon) * 1.0 + base
            w = [(1.0 - epsilon) * 0.0 + base] * A  # pi(a|s') off the greedy action
            low = w[0]
            stop = self._stop_after(left)
            s = start()
            row = rows[s]
            m = max(row)
            ret = 0.0
            t = 0
            while True:
                if draw() < epsilon:
                    a = int(draw() * A)
                elif tie and (nt := row.count(m)) > 1:
                    j = int(draw() * nt)  # the j-th maximum
                    if nt == A:  # every action ties
                        a = j
                    else:
                        a = row.index(m)
                        while j:
                            a = row.index(m, a + 1)
                            j -= 1
                else:
                    a = row.index(m)
                obs, r, term, trunc, _ = step(a)
                s2 = int(obs)
                t += 1
                ret += r
                row2 = rows[s2]
                m2 = max(row2)
                g = row2.index(m2)
                w[g] = top
                v = w[0] * row2[0]
                for b in rest:
                    v += w[b] * row2[b]
                w[g] = low
                y = target(float(r), 0.0 if term else gamma, v)
                if one_over_n:
                    c = crows[s][a] + 1
                    crows[s][a] = c
                    alpha = 1.0 / c
                old = row[a]
                row[a] = old + alpha * (y - old)
                if term or trunc or t >= stop:
                    break
                if s2 == s:
                    m2 = max(row2)
                s = s2
                row = row2
                m = m2
            rets.append(float(ret))
            lens.append(t)
            left -= t
        return rets, lens


class DoubleQLearning(_TDLearner):
    """Double Q-learning (van Hasselt 2010): two tables, each valued by the other
    (:func:`markovrl.bellman.double_q_learning_target`).

    ``q`` is their mean; acting is epsilon-greedy on ``Q_A + Q_B``. Each update draws a
    coin (``rng.random() < 0.5`` updates ``Q_A``) after the environment step.
    """

    name = "double-q-learning"
    method = K.DOUBLE_Q

    def __init__(self, env: Any = None, config: Any = None, *, preset: str | None = None) -> None:
        self.q_a = np.zeros((1, 1))
        self.q_b = np.zeros((1, 1))
        super().__init__(env, config, preset=preset)
        self.counts_b = np.zeros_like(self.counts)

    @property  # type: ignore[override]
    def q(self) -> np.ndarray:
        return 0.5 * (self.q_a + self.q_b)

    @q.setter
    def q(self, value: np.ndarray) -> None:
        self.q_a = np.array(value, dtype=np.float64)
        self.q_b = np.array(value, dtype=np.float64)

    def _tables_list(self) -> list[np.ndarray]:
        return [self.q_a, self.q_b]

    def _counts_list(self) -> list[np.ndarray]:
        return [self.counts, self.counts_b]

    def _row_for_acting(self, s: int) -> list[float]:
        if self._rows is not None:
            return [x + y for x, y in zip(self._rows[0][s], self._rows[1][s], strict=True)]
        return list((self.q_a[s] + self.q_b[s]).tolist())

    def _table_for_acting(self) -> np.ndarray:
        return self.q_a + self.q_b

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        qa, qb = tabs
        if self.rng.random() < 0.5:  # update A: select with A, value with B
            return qb[s2][_first_argmax(qa[s2])], 0
        return qa[s2][_first_argmax(qb[s2])], 1

    def _alpha_for_table(self, k: int, s: int, a: int, alpha: float) -> float:
        if self.config.alpha_schedule != "1/N":
            return alpha
        counts = self.counts if k == 0 else self.counts_b
        counts[s, a] += 1
        return 1.0 / float(counts[s, a])

    def _generic_chunk(self, n: int, max_steps: int) -> tuple[list[float], list[int]]:
        # acting reads rows of Q_A + Q_B kept beside the tables (each entry re-added after
        # its update: the same sum the kernel forms when it acts)
        eps_l, alpha_l, tabs, ctabs, one_over_n, draw, step, start, A, tie, gamma = (
            self._loop_setup(n)
        )
        rows_a, rows_b = tabs
        sums = (self.q_a + self.q_b).tolist()  # the tables' rows hold the same numbers
        target = bellman_target
        rets: list[float] = []
        lens: list[int] = []
        left = max_steps
        for e in range(n):
            if left <= 0:
                break
            epsilon = eps_l[e]
            alpha = alpha_l[e]
            stop = self._stop_after(left)
            s = start()
            ret = 0.0
            t = 0
            while True:
                srow = sums[s]
                if draw() < epsilon:
                    a = int(draw() * A)
                else:
                    m = max(srow)
                    if tie and (nt := srow.count(m)) > 1:
                        j = int(draw() * nt)  # the j-th maximum
                        if nt == A:  # every action ties
                            a = j
                        else:
                            a = srow.index(m)
                            while j:
                                a = srow.index(m, a + 1)
                                j -= 1
                    else:
                        a = srow.index(m)
                obs, r, term, trunc, _ = step(a)
                s2 = int(obs)
                t += 1
                ret += r
                if draw() < 0.5:  # update A: select with A, value with B
                    sel, val, k = rows_a[s2], rows_b[s2], 0
                else:
                    sel, val, k = rows_b[s2], rows_a[s2], 1
                y = target(float(r), 0.0 if term else gamma, val[sel.index(max(sel))])
                if one_over_n:
                    crow = ctabs[k][s]
                    c = crow[a] + 1
                    crow[a] = c
                    alpha = 1.0 / c
                row = tabs[k][s]
                old = row[a]
                row[a] = old + alpha * (y - old)
                srow[a] = rows_a[s][a] + rows_b[s][a]
                if term or trunc or t >= stop:
                    break
                s = s2
            rets.append(float(ret))
            lens.append(t)
            left -= t
        return rets, lens

    def _tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.q_a, self.q_b, self.counts, self.counts_b

    def _arrays(self) -> dict[str, np.ndarray]:
        return {"q_a": self.q_a, "q_b": self.q_b, "counts": self.counts, "counts_b": self.counts_b}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.q_a = np.array(arrays["q_a"], dtype=np.float64)
        self.q_b = np.array(arrays["q_b"], dtype=np.float64)
        self.counts = np.array(arrays["counts"], dtype=np.int64)
        self.counts_b = np.array(arrays["counts_b"], dtype=np.int64)


class MonteCarloControl(TabularLearner):
    """On-policy Monte Carlo control with an epsilon-soft (epsilon-greedy) policy.

    After each episode ``s0, a0, r1, ..., s_T``, for each first (``visit="first"``) or
    every visit of ``(s_t, a_t)``: ``Q(s_t, a_t) <- Q + alpha [G_t - Q]`` with
    ``G_t = R_{t+1} + gamma G_{t+1}`` (:func:`markovrl.mdp.discounted_return`), the
    Bellman error taken with :func:`markovrl.bellman.bellman_error`. With the default
    ``alpha_schedule="1/N"`` each ``Q(s, a)`` is the average of its sampled returns.
    """

    Config: ClassVar[type] = MonteCarloConfig
    name = "monte-carlo"

    def __init__(self, env: Any = None, config: Any = None, *, preset: str | None = None) -> None:
        super().__init__(env, config, preset=preset)
        self._first_t = np.full(self.n_states * self.n_actions, -1, dtype=np.int64)
        cap = self.time_limit if self.time_limit > 0 else 1024
        self._buf = (np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap))

    def update_episode(
        self,
        states: list[int],
        actions: list[int],
        rewards: list[float],
        alpha: float | None = None,
    ) -> np.ndarray:
        """Apply the Monte Carlo update for one finished episode; return its returns ``G_t``."""
        if alpha is None:
            alpha = self.alpha_at(self.episodes_done)
        G = discounted_return(rewards, self.config.gamma)
        first = self.config.visit == "first"
        seen: dict[tuple[int, int], int] = {}
        if first:
            for t, sa in enumerate(zip(states, actions, strict=True)):
                seen.setdefault(sa, t)
        q = self.q
        for t in range(len(rewards) - 1, -1, -1):
            s, a = states[t], actions[t]
            if first and seen[(s, a)] != t:
                continue
            step = self._alpha_for(s, a, alpha)
            q[s, a] = q[s, a] + step * bellman_error(G[t], q[s, a])
        return G

    def _generic_chunk(self, n: int, max_steps: int) -> tuple[list[float], list[int]]:
        # update_episode on list rows: G_t = bellman_target(R_{t+1}, gamma, G_{t+1}), backwards
        eps, alpha_arr = self._schedules(n)
        assert self._rows is not None and self._crows is not None
        rows, crows = self._rows[0], self._crows[0]
        one_over_n = self.config.alpha_schedule == "1/N"
        first = self.config.visit == "first"
        draw = self._uniforms.next
        step = self.env.step
        A, tie, gamma = self.n_actions, self._tie_random, float(self.config.gamma)
        target = bellman_target
        rets: list[float] = []
        lens: list[int] = []
        left = max_steps
        for e, (epsilon, alpha) in enumerate(zip(eps.tolist(), alpha_arr.tolist(), strict=True)):
            if left <= 0 or e >= n:
                break
            stop = self._stop_after(left)
            s = self._episode_start()
            states: list[int] = []
            actions: list[int] = []
            rewards: list[float] = []
            ret = 0.0
            t = 0
            while True:
                row = rows[s]
                if draw() < epsilon:
                    a = int(draw() * A)
                else:
                    m = max(row)
                    if tie and (nt := row.count(m)) > 1:
                        j = int(draw() * nt)  # the j-th maximum
                        if nt == A:  # every action ties
                            a = j
                        else:
                            a = row.index(m)
                            while j:
                                a = row.index(m, a + 1)
                                j -= 1
                    else:
                        a = row.index(m)
                obs, r, term, trunc, _ = step(a)
                states.append(s)
                actions.append(a)
                rewards.append(float(r))
                ret += r
                t += 1
                if term or trunc or t >= stop:
                    break
                s = int(obs)
            if first:  # (s, a) -> its first time step
                sas = [x * A + y for x, y in zip(states, actions, strict=True)]
                first_t = dict(zip(reversed(sas), range(t - 1, -1, -1), strict=True))
            G = 0.0
            for k in range(t - 1, -1, -1):
                G = target(rewards[k], gamma, G)
                if first and first_t[sas[k]] != k:
                    continue
                st, at = states[k], actions[k]
                if one_over_n:
                    c = crows[st][at] + 1
                    crows[st][at] = c
                    alpha = 1.0 / c
                row = rows[st]
                old = row[at]
                row[at] = old + alpha * (G - old)
            rets.append(float(ret))
            lens.append(t)
            left -= t
        return rets, lens

    def _compiled_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        assert m is not None
        s0 = self._first_state()
        eps, alpha = self._schedules(n)
        rets = np.zeros(n)
        lens = np.zeros(n, dtype=np.int64)
        bs, ba, br = self._buf
        ne, steps, _cut, bs, ba, br = K.mc_episodes(
            self.q, self.counts, self._first_t,
            m.indptr, m.next_state, m.cum, m.reward, m.done, m.rule, m.deterministic, m.reset_draws,
            m.init_cum, m.start, self.time_limit,
            s0, float(self.config.gamma), eps, alpha, self.config.alpha_schedule == "1/N",
            self._tie_random, self.config.visit == "first", int(max_steps),
            self.rng, self.env.unwrapped.np_random, rets, lens, bs, ba, br,
        )  # fmt: skip
        self._buf = (bs, ba, br)
        self.episodes_done += int(ne)
        self.steps_done += int(steps)
        return rets[:ne], lens[:ne]
