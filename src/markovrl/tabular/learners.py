"""Model-free tabular control (text 3.4 and 4): Q-learning, SARSA, expected SARSA, double Q, Monte Carlo.

Every TD update here is the text's ``Q(s, a) <- Q(s, a) + alpha [y - Q(s, a)]`` with the
target ``y = r + gamma (1 - terminated) v(s')`` (:func:`markovrl.bellman.bellman_target`)
and the Bellman error ``y - Q(s, a)`` (:func:`markovrl.bellman.bellman_error`). The TD
methods differ only in ``v(s')``, the value of the next state they bootstrap from, so each
is one function below, beside its class (adding a TD method is writing its ``v(s')``,
here and restated in :mod:`markovrl.tabular.kernels` with its two-line kernel):

- :class:`QLearning` (off-policy): ``v(s') = max_a' Q(s', a')`` (4, 4.2).
- :class:`SARSA` (on-policy): ``v(s') = Q(s', a')`` with ``a'`` the next action taken.
- :class:`ExpectedSARSA` (on-policy): ``v(s') = sum_a' pi(a'|s') Q(s', a')`` under the
  epsilon-greedy ``pi``.
- :class:`DoubleQLearning` (off-policy, van Hasselt 2010): two tables; a coin picks which
  one to update, selecting ``a* = argmax`` with it and valuing ``a*`` with the other:
  ``v(s') = Q_B(s', argmax_a Q_A(s', a))`` (or the same with A and B swapped).
- :class:`MonteCarloControl` (on-policy, epsilon-soft): after each episode, move
  ``Q(s, a)`` toward the return ``G_t = R_{t+1} + gamma G_{t+1}`` of the first (or every)
  visit, by default as a sample average (``alpha = 1 / N(s, a)``).

Each ``v(s')`` gives the number its named target in :mod:`markovrl.bellman` bootstraps
from, and its compiled restatement in :mod:`markovrl.tabular.kernels` the same number
(the tests check both). Termination is folded into the discount; a truncated episode
(time limit) still bootstraps.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from functools import reduce
from operator import add, mul
from typing import Any, ClassVar, NamedTuple

import numpy as np

from markovrl.bellman import bellman_error, bellman_target
from markovrl.errors import ValidationError
from markovrl.mdp import discounted_return
from markovrl.tabular import kernels
from markovrl.tabular.base import TabularLearner, epsilon_greedy_action
from markovrl.tabular.config import MonteCarloConfig, TabularConfig

__all__ = [
    "SARSA",
    "DoubleQLearning",
    "ExpectedSARSA",
    "MonteCarloControl",
    "QLearning",
    "TDUpdate",
    "double_q_value",
    "expected_sarsa_value",
    "q_learning_value",
    "sarsa_value",
]

Rows = list[list[float]]
"""A Q-table as Python lists of rows (one list per state): what the generic loop reads."""


class TDUpdate(NamedTuple):
    """One TD step: the target ``y``, the Bellman error ``y - Q(s, a)`` and the new ``Q(s, a)``."""

    target: float
    error: float
    value: float


# ---------------------------------------------------------------- the update rules: v(s')
# Each is (tables, s', a', epsilon, draw) -> (v(s'), which table to update): tables are
# the learner's Q-table(s) as rows, a' the next action (SARSA's), epsilon the behaviour
# policy's, draw the learner's uniform stream (double Q's coin).


def q_learning_value(
    tables: list[Rows], s2: int, a2: int, epsilon: float, draw: Callable[[], float]
) -> tuple[float, int]:
    """Q-learning: ``max_a' Q(s', a')``."""
    return max(tables[0][s2]), 0


def sarsa_value(
    tables: list[Rows], s2: int, a2: int, epsilon: float, draw: Callable[[], float]
) -> tuple[float, int]:
    """SARSA: ``Q(s', a')``, ``a'`` the action taken next."""
    return tables[0][s2][a2], 0


def expected_sarsa_value(
    tables: list[Rows], s2: int, a2: int, epsilon: float, draw: Callable[[], float]
) -> tuple[float, int]:
    """Expected SARSA: ``sum_a pi(a|s') Q(s', a)`` under epsilon-greedy (the greedy mass on
    the first maximum, summed left to right as :func:`markovrl.policies.epsilon_greedy`
    and :func:`markovrl.bellman.v_from_q` give it)."""
    row = tables[0][s2]
    A = len(row)
    base = epsilon / A
    pi = [(1.0 - epsilon) * 0.0 + base] * A
    pi[row.index(max(row))] = (1.0 - epsilon) * 1.0 + base
    return reduce(add, map(mul, pi, row)), 0  # ((pi_0 Q_0 + pi_1 Q_1) + pi_2 Q_2) + ...


def double_q_value(
    tables: list[Rows], s2: int, a2: int, epsilon: float, draw: Callable[[], float]
) -> tuple[float, int]:
    """Double Q: a coin (``draw() < 0.5``: update ``Q_A``) picks the table that selects
    ``a* = argmax`` in ``s'``; the other one values it."""
    qa, qb = tables[0][s2], tables[1][s2]
    if draw() < 0.5:
        return qb[qa.index(max(qa))], 0
    return qa[qb.index(max(qb))], 1


# ---------------------------------------------------------------- the TD learners


def _reward(r: Any) -> float:
    """A reward handed to ``update``: a finite number (a NaN would spread through Q)."""
    if isinstance(r, bool) or not isinstance(r, numbers.Real) or not math.isfinite(float(r)):
        raise ValidationError(f"a reward is a finite number; got {r!r}")
    return float(r)


class _ArrayRows:
    """Rows of an ndarray read as lists, for :meth:`_TDLearner.update` outside a run."""

    def __init__(self, table: np.ndarray) -> None:
        self.table = table

    def __getitem__(self, s: int) -> list[float]:
        return self.table[s].tolist()  # type: ignore[no-any-return]


class _TDLearner(TabularLearner):
    """The TD loop of text 4.2, shared by the TD methods, each given by its ``v(s')``.

    ``value`` is the method's ``v(s')``, ``kernel`` its compiled loop
    (:mod:`markovrl.tabular.kernels`), ``next_action_first`` whether the next action is
    drawn before the update (SARSA's ``a'``).
    """

    Config: ClassVar[type] = TabularConfig
    value: ClassVar[Callable[..., tuple[float, int]]]
    kernel: ClassVar[Callable[..., tuple[int, int, bool]]]
    next_action_first: ClassVar[bool] = False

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
        s, s2 = self._state_index(s), self._state_index(s2)
        a, a2 = self._action_index(a), self._action_index(a2)
        r = _reward(r)
        if alpha is None:
            alpha = self.alpha_at(self.episodes_done)
        if epsilon is None:
            epsilon = self.epsilon_at(self.episodes_done)
        tables: list[Any] = (
            self._rows if self._rows is not None else [_ArrayRows(t) for t in self._tables_list()]
        )
        discount = self.config.gamma * (1.0 - float(terminated))
        v, k = type(self).value(tables, s2, a2, epsilon, self.rng.random)
        y = bellman_target(float(r), discount, v)
        table = self._tables_list()[k] if self._rows is None else self._rows[k]
        old = float(table[s][a])
        delta = bellman_error(y, old)
        new = old + self._step_size(k, s, a, alpha) * delta
        table[s][a] = new
        if self._rows is not None and len(self._rows) == 2 and self._acting is not None:
            self._acting[s][a] = self._rows[0][s][a] + self._rows[1][s][a]  # double Q's
        return TDUpdate(float(y), float(delta), float(new))

    def _step_size(self, k: int, s: int, a: int, alpha: float) -> float:
        """``alpha``, or ``1 / N(s, a)`` (counted in table ``k``'s counts) under that schedule."""
        if self.config.alpha_schedule != "1/N":
            return alpha
        counts = self._counts_list()[k]
        counts[s, a] += 1
        return 1.0 / float(counts[s, a])

    def _generic_episode(self, epsilon: float, alpha: float, stop: int) -> tuple[float, int]:
        # text 4.2 on list rows: act, step, y = r + gamma v(s'), Q(s, a) += alpha (y - Q(s, a))
        tables, counts, acting = self._rows, self._crows, self._acting
        assert tables is not None and counts is not None and acting is not None
        value, first = type(self).value, self.next_action_first
        one_over_n = self.config.alpha_schedule == "1/N"
        draw, step, tie, gamma = self._uniforms.next, self.env.step, self._tie_random, self._gamma
        two = len(tables) == 2  # double Q: acting reads Q_A + Q_B, kept entry by entry
        act = epsilon_greedy_action
        s = self._episode_start()
        a = act(acting[s], epsilon, draw, tie)
        ret = 0.0
        t = 0
        while True:
            obs, r, term, trunc, _ = step(a)
            s2 = int(obs)
            t += 1
            ret += r
            a2 = act(acting[s2], epsilon, draw, tie) if first and not term else 0
            v, k = value(tables, s2, a2, epsilon, draw)
            y = r + (0.0 if term else gamma) * v  # bellman_target, inline
            if one_over_n:
                crow = counts[k][s]
                c = crow[a] + 1
                crow[a] = c
                alpha = 1.0 / c
            row = tables[k][s]
            old = row[a]
            row[a] = old + alpha * (y - old)  # bellman_error(y, old), inline
            if two:
                acting[s][a] = tables[0][s][a] + tables[1][s][a]
            if term or trunc or t >= stop:
                return ret, t
            if not first:
                a2 = act(acting[s2], epsilon, draw, tie)
            s, a = s2, a2

    def _compiled_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        tables, counts = self._tables_list(), self._counts_list()
        model, run = self._kernel_args(n, max_steps)
        tabs = (tables[0], tables[-1], counts[0], counts[-1])
        ne, steps, _cut = type(self).kernel(tabs, model, run)
        return self._kernel_done(run, ne, steps)


class QLearning(_TDLearner):
    """Q-learning (text 4): off-policy TD control toward ``r + gamma max_a' Q(s', a')``
    (:func:`markovrl.bellman.q_learning_target`).

    Example:
        >>> from markovrl.envs.make import make_env
        >>> agent = QLearning(make_env("markovrl/GridMaze-v0"), TabularConfig(alpha=0.5, gamma=0.9))
        >>> agent.update(0, 3, 1.0, 1, False).value  # the text's first step: Q(0, right) = 0.5
        0.5
    """

    name = "q-learning"
    value = staticmethod(q_learning_value)
    kernel = staticmethod(kernels.q_learning_episodes)


class SARSA(_TDLearner):
    """SARSA (text 3.4, 4.2): on-policy TD control toward ``r + gamma Q(s', a')``
    (:func:`markovrl.bellman.sarsa_target`), ``a'`` drawn epsilon-greedily before the update."""

    name = "sarsa"
    value = staticmethod(sarsa_value)
    kernel = staticmethod(kernels.sarsa_episodes)
    next_action_first = True


class ExpectedSARSA(_TDLearner):
    """Expected SARSA: TD control toward the expectation of ``Q(s', .)`` under epsilon-greedy
    (:func:`markovrl.bellman.expected_sarsa_target` with :func:`markovrl.policies.epsilon_greedy`)."""

    name = "expected-sarsa"
    value = staticmethod(expected_sarsa_value)
    kernel = staticmethod(kernels.expected_sarsa_episodes)


class DoubleQLearning(_TDLearner):
    """Double Q-learning (van Hasselt 2010): two tables, each valued by the other
    (:func:`markovrl.bellman.double_q_learning_target`).

    ``q`` is their mean; acting is epsilon-greedy on ``Q_A + Q_B``. Each update draws a
    coin (``rng.random() < 0.5`` updates ``Q_A``) after the environment step.
    """

    name = "double-q-learning"
    value = staticmethod(double_q_value)
    kernel = staticmethod(kernels.double_q_episodes)

    def __init__(
        self, env: Any = None, config: Any = None, *, preset: str | None = None, **settings: Any
    ) -> None:
        self.q_a = np.zeros((1, 1))
        self.q_b = np.zeros((1, 1))
        super().__init__(env, config, preset=preset, **settings)
        self.counts_b = np.zeros_like(self.counts)

    @property
    def q(self) -> np.ndarray:
        """``(Q_A + Q_B) / 2``; setting it sets both tables."""
        return 0.5 * (self.q_a + self.q_b)

    @q.setter
    def q(self, value: Any) -> None:
        self.q_a = self._checked_table(value)
        self.q_b = self.q_a.copy()

    def _tables_list(self) -> list[np.ndarray]:
        return [self.q_a, self.q_b]

    def _counts_list(self) -> list[np.ndarray]:
        return [self.counts, self.counts_b]

    def _acting_rows(self) -> Rows:
        assert self._rows is not None
        return [
            [x + y for x, y in zip(ra, rb, strict=True)]
            for ra, rb in zip(self._rows[0], self._rows[1], strict=True)
        ]

    def _table_for_acting(self) -> np.ndarray:
        return self.q_a + self.q_b

    def _arrays(self) -> dict[str, np.ndarray]:
        return {"q_a": self.q_a, "q_b": self.q_b, "counts": self.counts, "counts_b": self.counts_b}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.q_a = np.array(arrays["q_a"], dtype=np.float64)
        self.q_b = np.array(arrays["q_b"], dtype=np.float64)
        self.counts = np.array(arrays["counts"], dtype=np.int64)
        self.counts_b = np.array(arrays["counts_b"], dtype=np.int64)


# ---------------------------------------------------------------- Monte Carlo


def monte_carlo_update(
    rows: Any,
    counts: Any,
    states: list[int],
    actions: list[int],
    rewards: list[float],
    alpha: float,
    *,
    gamma: float,
    first_visit: bool,
    one_over_n: bool,
) -> None:
    """The Monte Carlo update of one finished episode ``s0, a0, r1, ..., s_T``, in place.

    Backwards over ``t``: ``G_t = R_{t+1} + gamma G_{t+1}``
    (:func:`markovrl.bellman.bellman_target` with ``v = G_{t+1}``), and for the first
    (``first_visit``) or every visit of ``(s_t, a_t)``:
    ``Q(s_t, a_t) <- Q + alpha [G_t - Q]``, ``alpha = 1 / N(s_t, a_t)`` with ``one_over_n``.
    ``rows`` and ``counts`` are indexed ``[s][a]`` (list rows or arrays).
    """
    T = len(rewards)
    if first_visit:  # (s, a) -> its first time step
        A = len(rows[0])
        sas = [x * A + y for x, y in zip(states, actions, strict=True)]
        first_t = dict(zip(reversed(sas), range(T - 1, -1, -1), strict=True))
    G = 0.0
    for k in range(T - 1, -1, -1):
        G = rewards[k] + gamma * G  # bellman_target(R_{t+1}, gamma, G_{t+1}), inline
        if first_visit and first_t[sas[k]] != k:
            continue
        st, at = states[k], actions[k]
        if one_over_n:
            crow = counts[st]
            c = crow[at] + 1
            crow[at] = c
            alpha = 1.0 / c
        row = rows[st]
        old = row[at]
        row[at] = old + alpha * (G - old)  # bellman_error(G_t, Q), inline


class MonteCarloControl(TabularLearner):
    """On-policy Monte Carlo control with an epsilon-soft (epsilon-greedy) policy.

    After each episode ``s0, a0, r1, ..., s_T``, for each first (``visit="first"``) or
    every visit of ``(s_t, a_t)``: ``Q(s_t, a_t) <- Q + alpha [G_t - Q]`` with
    ``G_t = R_{t+1} + gamma G_{t+1}`` (:func:`monte_carlo_update`). With the default
    ``alpha_schedule="1/N"`` each ``Q(s, a)`` is the average of its sampled returns.
    """

    Config: ClassVar[type] = MonteCarloConfig
    name = "monte-carlo"

    def __init__(
        self, env: Any = None, config: Any = None, *, preset: str | None = None, **settings: Any
    ) -> None:
        super().__init__(env, config, preset=preset, **settings)
        self._first_t = np.full(self.n_states * self.n_actions, -1, dtype=np.int64)
        cap = self.time_limit if self.time_limit > 0 else 1024
        self._buf = (np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap))

    def _update(
        self,
        rows: Any,
        counts: Any,
        episode: tuple[list[int], list[int], list[float]],
        alpha: float,
    ) -> None:
        monte_carlo_update(
            rows, counts, *episode, alpha,
            gamma=self._gamma, first_visit=self.config.visit == "first",
            one_over_n=self.config.alpha_schedule == "1/N",
        )  # fmt: skip

    def update_episode(
        self,
        states: list[int],
        actions: list[int],
        rewards: list[float],
        alpha: float | None = None,
    ) -> np.ndarray:
        """Apply the Monte Carlo update for one finished episode; return its returns ``G_t``."""
        if not len(states) == len(actions) == len(rewards):
            raise ValidationError(
                f"an episode has as many states, actions and rewards (S_t, A_t, R_t+1); got "
                f"{len(states)}, {len(actions)} and {len(rewards)}"
            )
        states = [self._state_index(x) for x in states]
        actions = [self._action_index(x) for x in actions]
        rewards = [_reward(r) for r in rewards]
        if alpha is None:
            alpha = self.alpha_at(self.episodes_done)
        if self._rows is not None and self._crows is not None:
            self._update(self._rows[0], self._crows[0], (states, actions, rewards), alpha)
        else:
            self._update(self.q, self.counts, (states, actions, rewards), alpha)
        return discounted_return(rewards, self.config.gamma)

    def _generic_episode(self, epsilon: float, alpha: float, stop: int) -> tuple[float, int]:
        rows, crows = self._rows, self._crows
        assert rows is not None and crows is not None
        draw, step, tie = self._uniforms.next, self.env.step, self._tie_random
        act = epsilon_greedy_action
        q = rows[0]
        s = self._episode_start()
        states: list[int] = []
        actions: list[int] = []
        rewards: list[float] = []
        ret = 0.0
        while True:
            a = act(q[s], epsilon, draw, tie)
            obs, r, term, trunc, _ = step(a)
            states.append(s)
            actions.append(a)
            rewards.append(float(r))
            ret += r
            if term or trunc or len(rewards) >= stop:
                break
            s = int(obs)
        self._update(q, crows[0], (states, actions, rewards), alpha)
        return ret, len(rewards)

    def _compiled_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        model, run = self._kernel_args(n, max_steps)
        tables = (self.q, self.counts, self._first_t)
        first = self.config.visit == "first"
        ne, steps, _cut, self._buf = kernels.mc_episodes(tables, model, run, first, self._buf)
        return self._kernel_done(run, ne, steps)
