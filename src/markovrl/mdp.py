"""The Markov decision process (S, A, P, R, gamma) of text section 1.3, as arrays.

:class:`TabularMDP` holds a finite MDP in one form that scales from the text's 5x5 maze
to a million-state grid: the transition probabilities ``P(s' | s, a)`` as a sparse
``(S*A, S)`` matrix whose row ``s*A + a`` is the distribution of the next state, the reward
of each stored transition ``(s, a, s')`` aligned with it, the expected immediate reward
``r(s, a)`` (section 2.2), the discount ``gamma`` and the terminal states. A terminal
state ends the episode: planning gives it value 0, which is the same as folding
termination into the discount, ``discount = gamma * (1 - terminal[s'])``. Dense
``(S, A, S)`` arrays are accepted and converted. An action that is not available in a state
(an infeasible pair) has reward ``-inf`` there, QuantEcon's convention: no maximum picks it
and no policy may give it probability. :meth:`TabularMDP.from_state_action_pairs` reads
QuantEcon's other input format, a list of feasible pairs ``(s_indices, a_indices)`` with their
rewards and next-state rows.

The module also carries the text's trajectory ``tau = (s0, a0, s1, a1, ...)`` sampled under
a policy, and the return ``G_t = R_{t+1} + gamma G_{t+1}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from markovrl.errors import InvalidMDP, InvalidPolicy, NoModelError
from markovrl.markov import check_row_stochastic

if TYPE_CHECKING:
    from markovrl.markov import MarkovChain

__all__ = ["TabularMDP", "Trajectory", "discounted_return"]


def _check_gamma(gamma: float) -> float:
    g = float(gamma)
    if not np.isfinite(g) or g < 0.0 or g > 1.0:
        raise InvalidMDP(f"gamma={gamma} is outside [0, 1]")
    return g


@dataclass(frozen=True)
class Trajectory:
    """A sampled episode ``s0, a0, r1, s1, a1, r2, ...``.

    ``states`` has one more entry than ``actions`` and ``rewards``: ``rewards[t]`` is
    ``R_{t+1}``, received on the move from ``states[t]`` to ``states[t + 1]``.
    ``terminated`` says whether the last state is terminal (else the walk was truncated).
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool

    def returns(self, gamma: float) -> np.ndarray:
        """``G_t`` for every ``t`` of this trajectory (see :func:`discounted_return`)."""
        return discounted_return(self.rewards, gamma)


def discounted_return(rewards: np.ndarray | list[float], gamma: float) -> np.ndarray:
    """Return ``G_t = sum_k gamma^k R_{t+k+1}`` for every ``t``, via ``G_t = R_{t+1} + gamma G_{t+1}``.

    ``rewards[t]`` is ``R_{t+1}``. The result has the same length; ``G`` after the last
    reward is 0 (the episode ended, or the caller bootstraps separately).

    >>> discounted_return([1.0, -100.0], 0.9).tolist()
    [-89.0, -100.0]
    """
    g = _check_gamma(gamma)
    r = np.asarray(rewards, dtype=np.float64)
    out = np.empty_like(r)
    acc = 0.0
    for t in range(r.shape[0] - 1, -1, -1):
        acc = r[t] + g * acc
        out[t] = acc
    return out


class TabularMDP:
    """A finite MDP ``(S, A, P, R, gamma)`` with terminal states.

    Args:
        P: transition probabilities, dense ``(S, A, S)`` with ``P[s, a, s'] = P(s' | s, a)``,
            or a scipy sparse matrix of shape ``(S*A, S)`` whose row ``s*A + a`` is
            ``P(. | s, a)``.
        R: rewards, ``(S, A)`` (the expected reward ``r(s, a)``), dense ``(S, A, S)``, or
            sparse ``(S*A, S)`` with the same pattern as ``P`` (reward of ``(s, a, s')``).
            ``-inf`` marks an infeasible pair ``(s, a)`` (every reward of its row ``-inf``);
            each non-terminal state needs at least one feasible action.
        gamma: discount factor in ``[0, 1]``.
        terminal: boolean mask of terminal states, or a list of their indices. A terminal
            state's value is 0; its own rows of ``P`` are kept (a self-loop is usual) but
            never bootstrapped from.
        initial: distribution of the start state ``S_0`` (default: uniform over the
            non-terminal states).
        atol: tolerance on each row sum (default: suited to the dtype and size).

    Example:
        >>> import numpy as np
        >>> P = np.array([[[0.5, 0.5], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
        >>> R = np.array([[1.0, 0.0], [0.0, 0.0]])
        >>> mdp = TabularMDP(P, R, gamma=0.9, terminal=[1])
        >>> mdp.n_states, mdp.n_actions
        (2, 2)
        >>> mdp.r.tolist()
        [[1.0, 0.0], [0.0, 0.0]]
    """

    def __init__(
        self,
        P: Any,
        R: Any,
        gamma: float,
        terminal: Any = None,
        initial: Any = None,
        atol: float | None = None,
    ) -> None:
        self.gamma = _check_gamma(gamma)
        if sp.issparse(P):
            Pm = sp.csr_matrix(P, dtype=np.float64)
            if Pm.shape[1] == 0 or Pm.shape[0] % Pm.shape[1] != 0:
                raise InvalidMDP(
                    f"sparse P must have shape (S*A, S); got {Pm.shape}, whose rows are not a "
                    "multiple of its columns"
                )
            S = Pm.shape[1]
            A = Pm.shape[0] // S
            dtype: Any = P.dtype
        else:
            Pd = np.asarray(P)
            if Pd.ndim != 3 or Pd.shape[0] != Pd.shape[2]:
                raise InvalidMDP(f"dense P must have shape (S, A, S); got {Pd.shape}")
            S, A = Pd.shape[0], Pd.shape[1]
            dtype = Pd.dtype if np.issubdtype(Pd.dtype, np.floating) else np.float64
            Pm = sp.csr_matrix(Pd.reshape(S * A, S).astype(np.float64))
        if S == 0 or A == 0:
            raise InvalidMDP(f"an MDP needs at least one state and one action; got S={S}, A={A}")
        Pm.sum_duplicates()
        Pm.eliminate_zeros()
        Pm.sort_indices()
        if not np.all(np.isfinite(Pm.data)):
            raise InvalidMDP("P contains NaN or infinite entries")
        if np.any(Pm.data < 0):
            k = int(np.flatnonzero(Pm.data < 0)[0])
            row = int(np.searchsorted(Pm.indptr, k, side="right") - 1)
            raise InvalidMDP(
                f"P[s={row // A}, a={row % A}] has a negative probability {Pm.data[k]:.6g} "
                f"for s'={Pm.indices[k]}"
            )
        sums = np.asarray(Pm.sum(axis=1)).ravel()
        check_row_stochastic(
            sums,
            lambda i: f"P[s={i // A}, a={i % A}]",
            "P(s' | s, a) must sum to 1 over s'",
            dtype=dtype,
            n=S,
            atol=atol,
            error=InvalidMDP,
        )
        self.n_states = S
        self.n_actions = A
        self.P = Pm
        self.transition_rewards = self._rewards_on_pattern(R, Pm, S, A)
        # r(s, a) = sum_s' P(s'|s,a) R(s,a,s')
        rows = np.repeat(np.arange(S * A), np.diff(Pm.indptr))
        self.r = np.bincount(rows, weights=Pm.data * self.transition_rewards, minlength=S * A)
        self.r = self.r.reshape(S, A)
        #: ``feasible[s, a]``: the action ``a`` is available in ``s`` (its reward is not -inf)
        self.feasible = np.isfinite(self.r)
        self.terminal = self._terminal_mask(terminal, S)
        stuck = ~self.feasible.any(axis=1) & ~self.terminal
        if stuck.any():
            raise InvalidMDP(
                f"state {int(np.flatnonzero(stuck)[0])} has no feasible action (every reward "
                "is -inf); give it one, or make it terminal"
            )
        self.initial = self._initial(initial, S, self.terminal)

    # ----------------------------------------------------------------- validation
    @staticmethod
    def _rewards_on_pattern(R: Any, Pm: sp.csr_matrix, S: int, A: int) -> np.ndarray:
        rows = np.repeat(np.arange(S * A), np.diff(Pm.indptr))
        if sp.issparse(R):
            Rm = sp.csr_matrix(R, dtype=np.float64)
            if Rm.shape != (S * A, S):
                raise InvalidMDP(
                    f"sparse R must have shape (S*A, S) = {(S * A, S)}; got {Rm.shape}"
                )
            Rm.sort_indices()
            same = np.array_equal(Rm.indptr, Pm.indptr) and np.array_equal(Rm.indices, Pm.indices)
            vals = Rm.data if same else np.asarray(Rm[rows, Pm.indices]).ravel()
        else:
            Rd = np.asarray(R, dtype=np.float64)
            if Rd.shape == (S, A):
                vals = Rd.reshape(-1)[rows]
            elif Rd.shape == (S, A, S):
                vals = Rd.reshape(S * A, S)[rows, Pm.indices]
            else:
                raise InvalidMDP(
                    f"R must have shape (S, A) = {(S, A)} or (S, A, S) = {(S, A, S)}; got {Rd.shape}"
                )
        if np.isnan(vals).any() or (vals == np.inf).any():
            raise InvalidMDP("R contains NaN or +inf rewards (only -inf, infeasible, is allowed)")
        minus = vals == -np.inf
        if minus.any():  # -inf marks a whole infeasible pair, never one outcome of it
            bad = np.bincount(rows, weights=minus, minlength=S * A)
            size = np.diff(Pm.indptr)
            part = np.flatnonzero((bad > 0) & (bad < size))
            if part.size:
                row = int(part[0])
                raise InvalidMDP(
                    f"R[s={row // A}, a={row % A}] is -inf for some next states only; -inf "
                    "marks an infeasible action, all of whose rewards are -inf"
                )
        return np.ascontiguousarray(vals, dtype=np.float64)

    @staticmethod
    def _terminal_mask(terminal: Any, S: int) -> np.ndarray:
        if terminal is None:
            return np.zeros(S, dtype=bool)
        t = np.asarray(terminal)
        if t.dtype == bool:
            if t.shape != (S,):
                raise InvalidMDP(f"terminal mask must have shape ({S},); got {t.shape}")
            return t.copy()
        idx = t.astype(np.int64).ravel()
        if idx.size and (idx.min() < 0 or idx.max() >= S):
            raise InvalidMDP(f"terminal states must be in 0..{S - 1}; got {idx.tolist()}")
        mask = np.zeros(S, dtype=bool)
        mask[idx] = True
        return mask

    @staticmethod
    def _initial(initial: Any, S: int, terminal: np.ndarray) -> np.ndarray:
        if initial is None:
            free = ~terminal
            if not free.any():
                free = np.ones(S, dtype=bool)
            return free / free.sum()
        d = np.asarray(initial, dtype=np.float64)
        if d.shape == () or d.ndim == 0:
            s0 = int(d)
            if not 0 <= s0 < S:
                raise InvalidMDP(f"initial state {s0} is not in 0..{S - 1}")
            d = np.zeros(S)
            d[s0] = 1.0
        if d.shape != (S,) or np.any(d < 0) or abs(d.sum() - 1.0) > 1e-8:
            raise InvalidMDP(f"initial must be a state or a distribution over {S} states")
        return d

    # ----------------------------------------------------------------- views
    @property
    def n_state_actions(self) -> int:
        return self.n_states * self.n_actions

    def dense_P(self, max_entries: int = 50_000_000) -> np.ndarray:
        """``P`` as a dense ``(S, A, S)`` array (refused when it would be huge)."""
        S, A = self.n_states, self.n_actions
        if S * A * S > max_entries:
            raise InvalidMDP(f"a dense P would hold {S * A * S:,} entries; use the sparse .P")
        return np.asarray(self.P.toarray()).reshape(S, A, S)

    def check_policy(self, pi: Any) -> np.ndarray:
        """Validate a policy array ``pi[s, a] = pi(a | s)`` against this MDP and return it.

        A deterministic policy may be given as its actions, one integer per state
        (``pi[s] = a``, as a :class:`~markovrl.planning.PlanningResult`'s ``actions``): it
        is returned as the ``(S, A)`` array with a 1 at each ``(s, pi[s])``."""
        raw = np.asarray(pi)
        if raw.shape == (self.n_states,) and raw.dtype.kind in "iu":
            bad = np.flatnonzero((raw < 0) | (raw >= self.n_actions))
            if bad.size:
                s = int(bad[0])
                raise InvalidPolicy(
                    f"the policy's action in state {s} is {raw[s]}, not one of 0..{self.n_actions - 1}"
                )
            onehot = np.zeros((self.n_states, self.n_actions))
            onehot[np.arange(self.n_states), raw] = 1.0
            raw = onehot
        arr = np.asarray(raw, dtype=np.float64)
        if arr.shape != (self.n_states, self.n_actions):
            raise InvalidPolicy(
                f"policy must have shape (S, A) = {(self.n_states, self.n_actions)}; got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise InvalidPolicy("policy has negative or non-finite probabilities")
        off = (arr > 0) & ~self.feasible & ~self.terminal[:, None]
        if off.any():
            s, a = (int(x) for x in np.argwhere(off)[0])
            raise InvalidPolicy(
                f"the policy gives probability {arr[s, a]:g} to action {a} in state {s}, which is infeasible there (reward -inf)"
            )
        A = self.n_actions
        check_row_stochastic(
            arr.sum(axis=1),
            lambda s: f"pi(. | s={s})",
            "each policy row pi(. | s) must sum to 1",
            n=A,
            error=InvalidPolicy,
        )
        return arr

    def P_pi(self, pi: Any) -> sp.csr_matrix:
        """The state-to-state matrix ``P^pi[s, s'] = sum_a pi(a|s) P(s'|s,a)`` (sparse)."""
        arr = self.check_policy(pi)
        S, A = self.n_states, self.n_actions
        W = sp.csr_matrix(
            (arr.ravel(), (np.repeat(np.arange(S), A), np.arange(S * A))), shape=(S, S * A)
        )
        return sp.csr_matrix(W @ self.P)

    def r_pi(self, pi: Any) -> np.ndarray:
        """The expected reward under the policy, ``r^pi(s) = sum_a pi(a|s) r(s, a)``."""
        arr = self.check_policy(pi)
        return np.asarray((arr * np.where(self.feasible, self.r, 0.0)).sum(axis=1))

    def induced_chain(self, pi: Any) -> MarkovChain:
        """The Markov chain of this MDP under a fixed policy: the text's bridge from 1.2 to 1.3.

        Terminal states become absorbing (a terminal state's next state is itself).
        """
        from markovrl.markov import MarkovChain

        Ppi = self.P_pi(pi).tolil()
        for s in np.flatnonzero(self.terminal):
            Ppi.rows[s] = [int(s)]
            Ppi.data[s] = [1.0]
        return MarkovChain(sp.csr_matrix(Ppi))

    def next_state_distribution(self, s: int, a: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(next states, probabilities, rewards)`` of the transition ``(s, a)``."""
        row = s * self.n_actions + a
        lo, hi = self.P.indptr[row], self.P.indptr[row + 1]
        return self.P.indices[lo:hi], self.P.data[lo:hi], self.transition_rewards[lo:hi]

    # ----------------------------------------------------------------- sampling
    def step(self, s: int, a: int, rng: np.random.Generator) -> tuple[int, float, bool]:
        """Sample ``s' ~ P(. | s, a)``; return ``(s', reward, s' is terminal)``.

        The draw is one ``rng.random()`` inverted through the cumulative row, taken only
        when the row has more than one next state; markovrl's environments and compiled
        learners use the same rule, so a model and its environment stay in step.
        """
        nxt, probs, rews = self.next_state_distribution(int(s), int(a))
        k = 0
        if len(nxt) > 1:
            cum = np.cumsum(probs)  # the row total is cum[-1], summed left to right
            u = rng.random() * cum[-1]
            k = min(int(np.searchsorted(cum, u, side="right")), len(nxt) - 1)
        s2 = int(nxt[k])
        return s2, float(rews[k]), bool(self.terminal[s2])

    def sample_trajectory(
        self,
        pi: Any,
        rng: np.random.Generator,
        start: int | None = None,
        max_steps: int = 1000,
    ) -> Trajectory:
        """Sample ``tau = (s0, a0, r1, s1, ...)`` under ``pi`` until a terminal state or ``max_steps``."""
        arr = self.check_policy(pi)
        s = int(rng.choice(self.n_states, p=self.initial)) if start is None else int(start)
        states: list[int] = [s]
        actions: list[int] = []
        rewards: list[float] = []
        terminated = bool(self.terminal[s])
        while not terminated and len(actions) < max_steps:
            a = int(rng.choice(self.n_actions, p=arr[s]))
            s, r, terminated = self.step(s, a, rng)
            actions.append(a)
            rewards.append(r)
            states.append(s)
        return Trajectory(
            np.asarray(states, dtype=np.int64),
            np.asarray(actions, dtype=np.int64),
            np.asarray(rewards, dtype=np.float64),
            terminated,
        )

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_gymnasium(cls, env: Any, gamma: float = 0.99) -> TabularMDP:
        """Build the MDP of a Gymnasium env that exposes the toy-text model ``env.unwrapped.P``.

        ``P[s][a]`` is a list of ``(prob, s', reward, terminated)`` (FrozenLake,
        CliffWalking, Taxi). Duplicate next states in one list are merged, their
        probabilities summed and their rewards probability-weighted. A state is terminal
        when some transition into it reports ``terminated``. markovrl's own environments
        return their model directly as ``env.unwrapped.mdp``. ``env`` may be an env id.
        """
        if isinstance(env, str):
            from markovrl.envs.make import make_env

            env = make_env(env)
        u = getattr(env, "unwrapped", env)
        own = getattr(u, "mdp", None)
        if isinstance(own, TabularMDP):
            return own.with_gamma(gamma)
        model = getattr(u, "P", None)
        if not isinstance(model, dict):
            name = getattr(getattr(u, "spec", None), "id", type(u).__name__)
            raise NoModelError(
                f"{name} has no exact model (no env.unwrapped.P dict of "
                "[(prob, next_state, reward, terminated)])"
            )
        S = int(u.observation_space.n)
        A = int(u.action_space.n)
        rows: list[int] = []
        cols: list[int] = []
        probs: list[float] = []
        rews: list[float] = []
        terminal = np.zeros(S, dtype=bool)
        for s in range(S):
            for a in range(A):
                for p, s2, r, done in model[s][a]:
                    rows.append(s * A + a)
                    cols.append(int(s2))
                    probs.append(float(p))
                    rews.append(float(p) * float(r))
                    if done:
                        terminal[int(s2)] = True
        Pm = sp.csr_matrix((probs, (rows, cols)), shape=(S * A, S))  # sums duplicates
        Rw = sp.csr_matrix((rews, (rows, cols)), shape=(S * A, S))
        Pm.sort_indices()
        Rw.sort_indices()
        # reward of each merged (s, a, s') = sum(p r) / sum(p)
        with np.errstate(invalid="ignore", divide="ignore"):
            R = Pm.copy()
            R.data = np.where(Pm.data > 0, Rw.data / np.where(Pm.data > 0, Pm.data, 1.0), 0.0)
        init = getattr(u, "initial_state_distrib", None)
        return cls(Pm, R, gamma, terminal=terminal, initial=init)

    @classmethod
    def from_state_action_pairs(
        cls,
        R: Any,
        Q: Any,
        gamma: float,
        s_indices: Any,
        a_indices: Any,
        terminal: Any = None,
        initial: Any = None,
    ) -> TabularMDP:
        """An MDP in QuantEcon's state-action-pair format (``DiscreteDP(R, Q, beta, s_indices,
        a_indices)``).

        Row ``k`` describes the feasible pair ``(s_indices[k], a_indices[k])``: its reward
        ``R[k]`` and its next-state distribution ``Q[k]`` (dense ``(L, S)`` or sparse). The
        number of states is ``Q``'s width, the number of actions ``max(a_indices) + 1``; a
        pair that is not listed is infeasible (reward ``-inf``, a self-loop that no policy
        may take).

        Example:
            >>> mdp = TabularMDP.from_state_action_pairs(
            ...     [1.0, 0.0, 2.0], [[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]], 0.9, [0, 0, 1], [0, 1, 0]
            ... )
            >>> mdp.feasible.tolist()
            [[True, True], [True, False]]
        """
        Rv = np.asarray(R, dtype=np.float64).ravel()
        Qm = sp.csr_matrix(Q, dtype=np.float64) if sp.issparse(Q) else None
        if Qm is None:
            Qd = np.asarray(Q, dtype=np.float64)
            if Qd.ndim != 2:
                raise InvalidMDP(f"Q must have shape (L, S) (one row per pair); got {Qd.shape}")
            Qm = sp.csr_matrix(Qd)
        si = np.asarray(s_indices).astype(np.int64, copy=False).ravel()
        ai = np.asarray(a_indices).astype(np.int64, copy=False).ravel()
        L, S = Qm.shape
        if not (Rv.shape[0] == si.shape[0] == ai.shape[0] == L):
            raise InvalidMDP(
                f"R, s_indices and a_indices need one entry per row of Q ({L}); got "
                f"{Rv.shape[0]}, {si.shape[0]}, {ai.shape[0]}"
            )
        if L == 0 or si.min() < 0 or si.max() >= S or ai.min() < 0:
            raise InvalidMDP(f"s_indices must lie in 0..{S - 1} and a_indices be >= 0")
        A = int(ai.max()) + 1
        rows = si * A + ai
        if np.unique(rows).size != L:
            k = int(np.flatnonzero(np.bincount(rows) > 1)[0])
            raise InvalidMDP(f"the pair (s={k // A}, a={k % A}) is listed more than once")
        listed = np.zeros(S * A, dtype=bool)
        listed[rows] = True
        missing = np.flatnonzero(~listed)
        # listed rows take Q's rows; missing (infeasible) rows a self-loop with reward -inf
        coo = Qm.tocoo()
        pr = np.concatenate([rows[coo.row], missing])
        pc = np.concatenate([coo.col, missing // A])
        pv = np.concatenate([coo.data, np.ones(missing.size)])
        Pm = sp.csr_matrix((pv, (pr, pc)), shape=(S * A, S))
        r = np.full(S * A, -np.inf)
        r[rows] = Rv
        return cls(Pm, r.reshape(S, A), gamma, terminal=terminal, initial=initial)

    def with_gamma(self, gamma: float) -> TabularMDP:
        """The same dynamics and rewards with another discount."""
        R = self.P.copy()
        R.data = self.transition_rewards.copy()
        return TabularMDP(self.P, R, gamma, terminal=self.terminal, initial=self.initial)

    def __repr__(self) -> str:
        return (
            f"TabularMDP(S={self.n_states}, A={self.n_actions}, gamma={self.gamma}, "
            f"terminal={int(self.terminal.sum())} states, nnz={self.P.nnz})"
        )
