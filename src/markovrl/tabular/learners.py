"""Model-free tabular control (text 3.4 and 4): Q-learning, SARSA, expected SARSA, double Q, Monte Carlo.

Every TD update here is the text's ``Q(s, a) <- Q(s, a) + alpha [y - Q(s, a)]`` with the
target ``y = r + discount * v(s')`` from :func:`markovrl.bellman.bellman_target` (each
method chooses ``v(s')`` exactly as its named target in :mod:`markovrl.bellman` does, which
the tests check) and the Bellman error from :func:`markovrl.bellman.bellman_error`:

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


class _TDLearner(TabularLearner):
    """The TD loop of text 4.2, shared by the four TD methods.

    During generic episodes the table is read and written as Python lists of rows (one
    list per state), which costs far less per step than indexing an ndarray; it is
    copied back into :attr:`q` after every run of episodes. Each target is
    :func:`markovrl.bellman.bellman_target` with the method's ``v(s')``, the same number
    the named targets of :mod:`markovrl.bellman` give (tests check it).
    """

    Config: ClassVar[type] = TabularConfig
    on_policy_next: ClassVar[bool] = False  # SARSA chooses a' before its update
    _rows: list[Any] | None = None

    def _tables_list(self) -> list[np.ndarray]:
        return [self.q]

    def _begin_generic(self) -> None:
        self._rows = [t.tolist() for t in self._tables_list()]

    def _end_generic(self) -> None:
        rows = self._rows
        self._rows = None
        if rows is not None:
            for t, r in zip(self._tables_list(), rows, strict=True):
                t[...] = r

    def _row_for_acting(self, s: int) -> list[float]:
        if self._rows is not None:
            return self._rows[0][s]  # read only
        return list(self.q[s].tolist())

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

    def _generic_episode(
        self, s: int, epsilon: float, alpha: float, max_steps: int
    ) -> tuple[float, int]:
        step = self.env.step
        limit = self.time_limit
        select = self.select_action
        update = self.update
        ret = 0.0
        t = 0
        sarsa = self.on_policy_next
        a = select(s, epsilon) if sarsa else 0
        while True:
            if not sarsa:
                a = select(s, epsilon)
            obs, r, term, trunc, _ = step(a)
            s2 = int(obs)
            t += 1
            ret += r
            a2 = select(s2, epsilon) if (sarsa and not term) else 0
            update(s, a, r, s2, term, alpha=alpha, a2=a2, epsilon=epsilon)
            if term or trunc or (limit and t >= limit) or t >= max_steps:
                return float(ret), t
            s = s2
            a = a2

    def _tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.q, self.q, self.counts, self.counts

    def _compiled_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        assert m is not None
        s0 = self._first_state()
        eps, alpha = self._schedules(n)
        rets = np.zeros(n)
        lens = np.zeros(n, dtype=np.int64)
        qa, qb, ca, cb = self._tables()
        ne, steps, _cut = K.td_episodes(
            self.method, qa, qb, ca, cb,
            m.indptr, m.next_state, m.cum, m.reward, m.done, m.rule, m.reset_draws,
            m.init_cum, m.start, self.time_limit,
            s0, float(self.config.gamma), eps, alpha, self.config.alpha_schedule == "1/N",
            self._tie_random, int(max_steps), self.rng, self.env.unwrapped.np_random, rets, lens,
        )  # fmt: skip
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

    def _generic_episode(
        self, s: int, epsilon: float, alpha: float, max_steps: int
    ) -> tuple[float, int]:
        # :meth:`update` and :meth:`select_action` written into one loop, so that the
        # learner adds as little as possible to the environment's own step (the same
        # arithmetic and the same draws: the parity tests compare it with the kernel).
        if self.config.alpha_schedule == "1/N":
            return super()._generic_episode(s, epsilon, alpha, max_steps)
        assert self._rows is not None
        rows = self._rows[0]
        step = self.env.step
        rand = self.rng.random
        n_actions = self.n_actions
        tie_random = self._tie_random
        gamma = self.config.gamma
        limit = self.time_limit
        ret = 0.0
        t = 0
        while True:
            row = rows[s]
            if rand() < epsilon:
                a = int(rand() * n_actions)
            else:
                m = max(row)
                if tie_random and row.count(m) > 1:
                    ties = [i for i, v in enumerate(row) if v == m]
                    a = ties[int(rand() * len(ties))]
                else:
                    a = row.index(m)
            obs, r, term, trunc, _ = step(a)
            s2 = int(obs)
            t += 1
            ret += r
            y = bellman_target(float(r), gamma * (1.0 - float(term)), max(rows[s2]))
            row[a] = row[a] + alpha * bellman_error(y, row[a])
            if term or trunc or (limit and t >= limit) or t >= max_steps:
                return float(ret), t
            s = s2


class SARSA(_TDLearner):
    """SARSA: on-policy TD control toward ``r + gamma Q(s', a')``, ``a'`` the action taken next
    (:func:`markovrl.bellman.sarsa_target`)."""

    name = "sarsa"
    method = K.SARSA
    on_policy_next = True

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        return tabs[0][s2][a2], 0


class ExpectedSARSA(_TDLearner):
    """Expected SARSA: TD control toward the expectation of ``Q(s', .)`` under epsilon-greedy
    (:func:`markovrl.bellman.expected_sarsa_target` with :func:`markovrl.policies.epsilon_greedy`)."""

    name = "expected-sarsa"
    method = K.EXPECTED_SARSA

    def _v_next(self, tabs: list[Any], s2: int, a2: int, epsilon: float) -> tuple[float, int]:
        return expected_value_epsilon_greedy(tabs[0][s2], epsilon), 0


class DoubleQLearning(_TDLearner):
    """Double Q-learning (van Hasselt 2010): two tables, each valued by the other
    (:func:`markovrl.bellman.double_q_learning_target`).

    ``q`` is their mean; acting is epsilon-greedy on ``Q_A + Q_B``. Each update draws a
    coin (``rng.random() < 0.5`` updates ``Q_A``) after the environment step.
    """

    name = "double-q-learning"
    method = K.DOUBLE_Q

    def __init__(self, env: Any, config: Any = None) -> None:
        self.q_a = np.zeros((1, 1))
        self.q_b = np.zeros((1, 1))
        super().__init__(env, config)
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

    def __init__(self, env: Any, config: Any = None) -> None:
        super().__init__(env, config)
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

    def _generic_episode(
        self, s: int, epsilon: float, alpha: float, max_steps: int
    ) -> tuple[float, int]:
        env = self.env
        limit = self.time_limit
        states: list[int] = []
        actions: list[int] = []
        rewards: list[float] = []
        t = 0
        while True:
            a = self.select_action(s, epsilon)
            obs, r, term, trunc, _ = env.step(a)
            states.append(s)
            actions.append(a)
            rewards.append(float(r))
            t += 1
            if term or trunc or (limit and t >= limit) or t >= max_steps:
                break
            s = int(obs)
        self.update_episode(states, actions, rewards, alpha)
        return float(sum(rewards)), t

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
            m.indptr, m.next_state, m.cum, m.reward, m.done, m.rule, m.reset_draws,
            m.init_cum, m.start, self.time_limit,
            s0, float(self.config.gamma), eps, alpha, self.config.alpha_schedule == "1/N",
            self._tie_random, self.config.visit == "first", int(max_steps),
            self.rng, self.env.unwrapped.np_random, rets, lens, bs, ba, br,
        )  # fmt: skip
        self._buf = (bs, ba, br)
        self.episodes_done += int(ne)
        self.steps_done += int(steps)
        return rets[:ne], lens[:ne]
