"""The exact model of a grid world (text sections 1.3 and 4.3) as flat arrays.

:func:`build_dynamics` turns a :class:`~markovrl.envs.layout.GridLayout` into the
transition model ``P(s' | s, a)`` and the reward of every transition ``(s, a, s')`` in
compressed sparse row form: row ``s * A + a`` of ``(indptr, indices, probs)`` is the
distribution of the next state, ``rewards`` is aligned with it, ``cumprobs`` is each
row's running sum. It is built with whole-array numpy operations (no Python loop over
states), so the 1000x1000 grid with 8 moves (8 million state-actions) takes about a
second. :class:`GridDynamics` carries these arrays; a compiled (numba) learner steps
them directly with :func:`step_dynamics`'s rule, and :meth:`GridDynamics.to_mdp` wraps
them, without copying, as the :class:`~markovrl.mdp.TabularMDP` that planning uses.

The rules, shared by the environment's ``step`` and the model:

- a move goes to the neighbouring cell in its direction; a move into the border or a wall
  keeps the state and earns ``bump_reward``;
- otherwise the reward is ``step_reward`` onto a free cell or the start,
  ``bomb_reward`` onto a bomb and ``goal_reward`` onto a goal; bombs and goals are
  terminal;
- with ``slippery = p`` the intended move happens with probability ``1 - p`` and each of
  the other ``A - 1`` moves with probability ``p / (A - 1)``; moves that land in the same
  cell (two bumps) are merged into one entry;
- terminal states and walls are absorbing: every action loops back with reward 0 (a wall
  is never entered, so its row is never used).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from markovrl.envs.layout import BOMB, FREE, GOAL, MOVES_4, MOVES_8, START, WALL, GridLayout

__all__ = ["GridDynamics", "build_dynamics", "move_targets", "step_dynamics"]


@dataclass(frozen=True, eq=False)
class GridDynamics:
    """A grid's exact dynamics as CSR arrays a compiled learner can step.

    Row ``row = s * n_actions + a`` holds entries ``indptr[row] <= k < indptr[row + 1]``:
    next state ``indices[k]`` with probability ``probs[k]`` and reward ``rewards[k]``;
    ``cumprobs[k]`` is the running sum of ``probs`` within the row (its last entry is the
    row's total). ``terminal[s]`` marks bombs and goals, ``start_state`` is where every
    episode begins. When ``deterministic`` every row has exactly one entry
    (``indptr == arange``), so ``indices`` and ``rewards`` are the next state and
    reward of each state-action.
    """

    indptr: np.ndarray
    indices: np.ndarray
    probs: np.ndarray
    cumprobs: np.ndarray
    rewards: np.ndarray
    terminal: np.ndarray
    start_state: int
    n_states: int
    n_actions: int
    deterministic: bool

    @property
    def initial(self) -> np.ndarray:
        """The initial distribution: all mass on ``start_state``."""
        d = np.zeros(self.n_states)
        d[self.start_state] = 1.0
        return d

    @property
    def P(self) -> sp.csr_matrix:
        """The transition matrix ``(S*A, S)`` sharing this object's arrays."""
        return sp.csr_matrix(
            (self.probs, self.indices, self.indptr),
            shape=(self.n_states * self.n_actions, self.n_states),
        )

    def to_mdp(self, gamma: float = 0.99) -> Any:
        """The :class:`~markovrl.mdp.TabularMDP` of these dynamics (arrays shared, not copied)."""
        from markovrl.mdp import TabularMDP

        R = sp.csr_matrix(
            (self.rewards, self.indices, self.indptr),
            shape=(self.n_states * self.n_actions, self.n_states),
        )
        return TabularMDP(self.P, R, gamma, terminal=self.terminal, initial=self.start_state)


def step_dynamics(
    dyn: GridDynamics, s: int, a: int, rng: np.random.Generator
) -> tuple[int, float, bool]:
    """One transition ``(s', reward, terminated)`` from state ``s`` under action ``a``.

    The same rule as :meth:`markovrl.mdp.TabularMDP.step`: a row with one entry draws no
    random number; otherwise one ``rng.random()`` scaled by the row total is inverted
    through ``cumprobs`` (the first entry whose running sum exceeds it).
    """
    row = s * dyn.n_actions + a
    lo = int(dyn.indptr[row])
    hi = int(dyn.indptr[row + 1])
    k = lo
    if hi - lo > 1:
        cum = dyn.cumprobs[lo:hi]
        u = rng.random() * cum[-1]
        k = lo + min(int(np.searchsorted(cum, u, side="right")), hi - lo - 1)
    s2 = int(dyn.indices[k])
    return s2, float(dyn.rewards[k]), bool(dyn.terminal[s2])


def _index_dtype(n: int) -> type[np.signedinteger[Any]]:
    return np.int32 if n < 2**31 - 1 else np.int64


def move_targets(layout: GridLayout, moves: int) -> np.ndarray:
    """``T[s, m]``: the cell move ``m`` leads to from ``s`` (``s`` itself on a bump).

    Terminal states and walls map every move to themselves.
    """
    deltas = MOVES_4 if moves == 4 else MOVES_8
    H, W = layout.shape
    S = H * W
    dt = _index_dtype(S)
    cells = layout.cells
    open_ = cells != WALL
    here = np.arange(S, dtype=dt).reshape(H, W)
    T = np.empty((H, W, len(deltas)), dtype=dt)
    for m, (dr, dc) in enumerate(deltas):
        t = here.copy()
        # destination slice of the source cells that stay on the board
        src_r = slice(max(0, -dr), H - max(0, dr))
        src_c = slice(max(0, -dc), W - max(0, dc))
        dst_r = slice(max(0, dr), H - max(0, -dr))
        dst_c = slice(max(0, dc), W - max(0, -dc))
        ok = open_[dst_r, dst_c]
        t[src_r, src_c] = np.where(ok, here[dst_r, dst_c], here[src_r, src_c])
        T[:, :, m] = t
    T = T.reshape(S, len(deltas))
    absorbing = layout.terminal | (cells.ravel() == WALL)
    T[absorbing] = np.arange(S, dtype=dt)[absorbing, None]
    return T


def _cell_rewards(step_reward: float, bomb_reward: float, goal_reward: float) -> np.ndarray:
    """The reward for stepping onto each cell code (walls are never entered)."""
    cell_reward = np.zeros(5)
    cell_reward[FREE] = cell_reward[START] = step_reward
    cell_reward[BOMB] = bomb_reward
    cell_reward[GOAL] = goal_reward
    return cell_reward


def _entry_rewards(
    layout: GridLayout,
    indices: np.ndarray,
    row_state: np.ndarray,
    absorbing: np.ndarray,
    step_reward: float,
    bomb_reward: float,
    goal_reward: float,
    bump_reward: float,
) -> np.ndarray:
    cell_reward = _cell_rewards(step_reward, bomb_reward, goal_reward)
    rew: np.ndarray = cell_reward[layout.cells.ravel()[indices]]
    rew[indices == row_state] = bump_reward
    rew[absorbing[row_state]] = 0.0
    return rew


def build_dynamics(
    layout: GridLayout,
    moves: int = 4,
    slippery: float = 0.0,
    step_reward: float = 1.0,
    bomb_reward: float = -100.0,
    goal_reward: float = 1000.0,
    bump_reward: float = -1.0,
) -> GridDynamics:
    """The exact model of ``layout`` (see the module docstring for the rules).

    Arguments are assumed validated (:class:`~markovrl.envs.grid.GridEnv` does that).
    """
    S = layout.n_states
    A = int(moves)
    T = move_targets(layout, A)
    absorbing = layout.terminal | (layout.cells.ravel() == WALL)
    n_rows = S * A
    p = float(slippery)
    if p == 0.0:
        dt = _index_dtype(n_rows + 1)
        indptr = np.arange(n_rows + 1, dtype=dt)
        indices = T.reshape(-1)
        probs = np.ones(n_rows)
        cumprobs = probs
        row_state = np.repeat(np.arange(S, dtype=indices.dtype), A)
        rewards = _entry_rewards(
            layout,
            indices,
            row_state,
            absorbing,
            step_reward,
            bomb_reward,
            goal_reward,
            bump_reward,
        )
        del row_state
        return GridDynamics(
            indptr, indices, probs, cumprobs, rewards, layout.terminal, layout.start, S, A, True
        )

    # Slippery: the candidate next states of (s, a) are the same for every a (the cells
    # the A moves reach), only their probabilities differ. Sort each state's targets,
    # merge equal ones, then fill the A rows of each state one action at a time. The
    # reward of an entry depends only on (s, s'), so it is computed once per state.
    Ts = np.sort(T, axis=1)
    first = np.ones(Ts.shape, dtype=bool)
    first[:, 1:] = Ts[:, 1:] != Ts[:, :-1]
    n_u = first.sum(axis=1)  # distinct next states of each state
    nnz = A * int(n_u.sum())
    dt = _index_dtype(max(nnz, S) + 1)
    indptr = np.zeros(n_rows + 1, dtype=dt)
    np.cumsum(np.repeat(n_u, A), out=indptr[1:])
    indices = np.empty(nnz, dtype=T.dtype)
    probs = np.empty(nnz)
    cumprobs = np.empty(nnz)
    rewards = np.empty(nnz)
    other = p / (A - 1)
    cell_reward = _cell_rewards(step_reward, bomb_reward, goal_reward)
    flat_cells = layout.cells.ravel()
    slots = np.arange(A)
    # Consecutive states fill a contiguous range of the arrays: build each chunk padded
    # to A slots per row, (state, action, slot), then keep the slots that hold a target.
    chunk = 1 << 15
    for s0 in range(0, S, chunk):
        s1 = min(S, s0 + chunk)
        g = s1 - s0
        f = first[s0:s1]
        slot = np.cumsum(f, axis=1) - 1  # (g, A): slot of each sorted target
        rows = np.arange(g)[:, None]
        U = np.full((g, A), -1, dtype=np.int64)
        U[rows, slot] = Ts[s0:s1]
        # how many of the A moves land on each slot's target
        count = (slot[:, :, None] == slots[None, None, :]).sum(axis=1)
        base_q = count * other  # (g, slot)
        Tc = T[s0:s1]  # (g, action)
        # Q[k, state, action]: the intended move adds (1 - p) - other to its target
        hit = U.T[:, :, None] == Tc[None, :, :]
        Q = np.where(hit, (base_q + ((1.0 - p) - other)).T[:, :, None], base_q.T[:, :, None])
        C = Q.copy()
        for k in range(1, A):  # each row's running sum, left to right as np.cumsum does
            C[k] += C[k - 1]
        keep = np.broadcast_to((slots[None, :] < n_u[s0:s1, None])[:, None, :], (g, A, A))
        rew = cell_reward[flat_cells[np.maximum(U, 0)]]
        rew[U == np.arange(s0, s1)[:, None]] = bump_reward
        rew[absorbing[s0:s1]] = 0.0
        lo, hi = int(indptr[s0 * A]), int(indptr[s1 * A])
        indices[lo:hi] = np.broadcast_to(U[:, None, :], (g, A, A))[keep]
        rewards[lo:hi] = np.broadcast_to(rew[:, None, :], (g, A, A))[keep]
        probs[lo:hi] = Q.transpose(1, 2, 0)[keep]
        cumprobs[lo:hi] = C.transpose(1, 2, 0)[keep]
    del Ts, first
    if p == 1.0:  # the intended move never happens: drop its zero-probability entries
        keep = probs > 0.0
        kept = np.add.reduceat(keep.astype(np.int64), indptr[:-1].astype(np.int64))
        indices, probs, cumprobs, rewards = (
            indices[keep],
            probs[keep],
            cumprobs[keep],
            rewards[keep],
        )
        indptr = np.zeros(n_rows + 1, dtype=dt)
        np.cumsum(kept, out=indptr[1:])
    return GridDynamics(
        indptr, indices, probs, cumprobs, rewards, layout.terminal, layout.start, S, A, False
    )
