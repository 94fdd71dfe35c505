"""The experience replay buffer D of text section 5, from which minibatches are drawn ~ U(D).

Deep Q-Learning stores transitions ``(s_t, a_t, r_{t+1}, s_{t+1})`` and learns from
minibatches sampled uniformly from the store, which breaks the correlation of
consecutive steps (Mnih et al. 2015). :class:`ReplayBuffer` preallocates numpy arrays
(adding and sampling are O(1) per transition), keeps ``terminated`` and ``truncated``
apart so a time-limit cut still bootstraps, and hands out the discount
``gamma * (1 - terminated)`` that :mod:`markovrl.bellman` expects. Two options: n-step
returns (``n_step``; the return is cut at an episode's end and at the newest stored
step), and proportional prioritized replay (Schaul et al. 2016; ``prioritized=True``,
sampling O(log N) through a sum tree, with importance-sampling weights). Transitions of
``n_envs`` parallel environments are stored row by row, one column per environment, so
an n-step return never mixes two environments. Every sampler returns a
:class:`ReplaySample`; a buffer that stores Atari frames once can return the same tuple.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from markovrl.deep.memory import check_fits
from markovrl.errors import CheckpointError, ConfigError

__all__ = ["ReplayBuffer", "ReplaySample", "SumTree", "n_step_return", "restore_rows", "ring_rows"]


def ring_rows(capacity: int, n_envs: int, n_step: int) -> int:
    """The rows of a ring of ``capacity`` transitions from ``n_envs`` envs, one column each.

    Raises :class:`~markovrl.errors.ConfigError` for a capacity, ``n_envs`` or ``n_step``
    below 1.
    """
    if capacity < 1:
        raise ConfigError(f"buffer_size must be >= 1; got {capacity}")
    if n_envs < 1:
        raise ConfigError(f"n_envs must be >= 1; got {n_envs}")
    if n_step < 1:
        raise ConfigError(f"n_step must be >= 1; got {n_step}")
    return -(-int(capacity) // int(n_envs))


def restore_rows(
    buffer: Any,
    arrays: dict[str, np.ndarray],
    state: dict[str, Any],
    prefix: str,
    names: tuple[str, ...],
) -> None:
    """Copy a checkpoint's stored rows of ``names`` back into ``buffer``'s arrays of those names.

    Raises :class:`~markovrl.errors.CheckpointError` when the checkpoint's ring is not
    ``buffer``'s shape (rows x envs), lacks one of the arrays, or holds them with
    different numbers of rows.
    """
    if int(state["rows"]) != buffer.rows or int(state["n_envs"]) != buffer.n_envs:
        raise CheckpointError(
            f"replay buffer shape differs: checkpoint has {state['rows']} rows x "
            f"{state['n_envs']} envs, this buffer {buffer.rows} x {buffer.n_envs}"
        )
    try:
        stored = {name: arrays[f"{prefix}/{name}"] for name in names}
    except KeyError as exc:
        raise CheckpointError(f"checkpoint has no replay array {exc}") from None
    k = stored[names[0]].shape[0]
    for name, a in stored.items():
        if a.shape[0] != k or k > buffer.rows:
            raise CheckpointError(
                f"checkpoint replay array {prefix}/{name} holds {a.shape[0]} rows; "
                f"{prefix}/{names[0]} holds {k} of the buffer's {buffer.rows}"
            )
    for name, a in stored.items():
        getattr(buffer, name)[:k] = a


def n_step_return(
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    row: np.ndarray,
    env: np.ndarray,
    newer: np.ndarray,
    n_step: int,
    gamma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sum_k gamma^k r_{t+k}, gamma^m (1 - terminated), last row)`` over ring-buffer rows.

    From ``row`` (of env ``env``) up to ``n_step`` rewards are summed, cut where an
    episode ends and after the ``newer`` rows stored since; ``m`` is the number summed,
    and the discount is 0 when the last of them terminated (a truncation bootstraps).
    """
    rows = rewards.shape[0]
    ret = rewards[row, env].astype(np.float64)
    last = row.copy()
    m = np.ones(row.shape, dtype=np.int64)
    alive = ~(terminated[row, env] | truncated[row, env])
    for k in range(1, n_step):
        rk = (row + k) % rows
        ok = alive & (k <= newer)
        ret += np.where(ok, gamma**k * rewards[rk, env], 0.0)
        last = np.where(ok, rk, last)
        m = np.where(ok, k + 1, m)
        alive = ok & ~(terminated[rk, env] | truncated[rk, env])
    disc = gamma**m * ~terminated[last, env]
    return ret.astype(np.float32), disc.astype(np.float32), last


class ReplaySample(NamedTuple):
    """A minibatch: leading axes ``(batch,)`` or ``(n_batches, batch)``.

    ``discounts`` is ``gamma^m * (1 - terminated)`` for an ``m``-step return (``m = 1``
    without n-step returns); ``weights`` are the importance-sampling weights of
    prioritized replay (ones otherwise) and ``indices`` the flat positions sampled (for
    :meth:`ReplayBuffer.update_priorities`).
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    discounts: np.ndarray
    next_obs: np.ndarray
    weights: np.ndarray
    indices: np.ndarray


class SumTree:
    """A binary tree whose leaves hold priorities and whose nodes hold sums of their leaves.

    ``find(u)`` returns the leaf ``i`` with ``sum(p[:i]) <= u < sum(p[:i+1])``, vectorised
    over a batch of ``u``; ``set`` updates leaves and their ancestors. Both are O(log N).
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.size = 1
        while self.size < self.capacity:
            self.size *= 2
        self.depth = self.size.bit_length() - 1
        self.tree = np.zeros(2 * self.size, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, leaves: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(leaves) + self.size]

    def set(self, leaves: np.ndarray, values: np.ndarray) -> None:
        idx = np.asarray(leaves, dtype=np.int64).ravel() + self.size
        self.tree[idx] = np.asarray(values, dtype=np.float64).ravel()
        for _ in range(self.depth):
            idx = np.unique(idx // 2)
            self.tree[idx] = self.tree[2 * idx] + self.tree[2 * idx + 1]

    def find(self, u: np.ndarray) -> np.ndarray:
        u = np.array(u, dtype=np.float64)
        idx = np.ones(u.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = self.tree[2 * idx]
            right = u >= left
            u = np.where(right, u - left, u)
            idx = 2 * idx + right
        leaves = idx - self.size
        # float round-off can land on an empty leaf past the end: step back to a filled one
        bad = self.tree[idx] <= 0.0
        if bad.any():
            filled = np.flatnonzero(self.tree[self.size : self.size + self.capacity] > 0)
            pos = np.clip(np.searchsorted(filled, leaves[bad]) - 1, 0, len(filled) - 1)
            leaves[bad] = filled[pos]
        return leaves


class ReplayBuffer:
    """A circular store of transitions for ``n_envs`` environments.

    Args:
        capacity: transitions kept (rounded up to a multiple of ``n_envs``); the oldest
            are overwritten first.
        obs_shape, obs_dtype: one observation's shape and dtype (``()`` and an integer
            dtype for a Discrete observation index).
        gamma: the discount used to form ``discounts``.
        n_envs: environments that add one transition each per :meth:`add`.
        n_step: steps of reward summed before bootstrapping (1 = the one-step target).
        prioritized: sample in proportion to ``priority^alpha`` (Schaul et al. 2016).
        alpha, beta, priority_eps: prioritized replay's exponent, importance-sampling
            exponent (pass ``beta`` to :meth:`sample` to anneal it) and the floor added to
            ``|delta|``.
        check_memory: refuse a capacity larger than the memory available now.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...],
        obs_dtype: Any = np.float32,
        gamma: float = 0.99,
        n_envs: int = 1,
        n_step: int = 1,
        prioritized: bool = False,
        alpha: float = 0.6,
        beta: float = 0.4,
        priority_eps: float = 1e-6,
        check_memory: bool = True,
    ) -> None:
        self.rows = ring_rows(capacity, n_envs, n_step)
        self.n_envs = int(n_envs)
        self.capacity = self.rows * self.n_envs
        self.obs_shape = tuple(obs_shape)
        self.gamma = float(gamma)
        self.n_step = int(n_step)
        self.prioritized = bool(prioritized)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.priority_eps = float(priority_eps)
        obs_bytes = int(np.prod(self.obs_shape, dtype=np.int64)) * np.dtype(obs_dtype).itemsize
        # s and s' stored apart, the action (int32), reward (float32) and two flags; the
        # sum tree of prioritized replay holds two float64 nodes per transition
        self.bytes_per_transition = 2 * obs_bytes + 10 + (16 if self.prioritized else 0)
        if check_memory:
            check_fits(self.capacity, self.bytes_per_transition, "a replay buffer")
        shape = (self.rows, self.n_envs)
        self.obs = np.zeros(shape + self.obs_shape, dtype=obs_dtype)
        self.next_obs = np.zeros(shape + self.obs_shape, dtype=obs_dtype)
        self.actions = np.zeros(shape, dtype=np.int32)
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.terminated = np.zeros(shape, dtype=bool)
        self.truncated = np.zeros(shape, dtype=bool)
        self.pos = 0  # next row to write
        self.full = False
        self.added = 0  # transitions ever added
        self.tree = SumTree(self.capacity) if self.prioritized else None
        self.max_priority = 1.0

    # ------------------------------------------------------------------ size
    @property
    def filled_rows(self) -> int:
        return self.rows if self.full else self.pos

    def __len__(self) -> int:
        return self.filled_rows * self.n_envs

    # ------------------------------------------------------------------ add
    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """Store one transition per environment (each argument has a leading ``n_envs`` axis).

        ``next_obs`` is the observation the step produced, also when the episode ended
        there (the final observation, before any reset).
        """
        p = self.pos
        self.obs[p] = obs
        self.next_obs[p] = next_obs
        self.actions[p] = actions
        self.rewards[p] = rewards
        self.terminated[p] = terminated
        self.truncated[p] = truncated
        if self.tree is not None:
            leaves = p * self.n_envs + np.arange(self.n_envs)
            self.tree.set(leaves, np.full(self.n_envs, self.max_priority**self.alpha))
        self.pos = p + 1
        if self.pos == self.rows:
            self.pos = 0
            self.full = True
        self.added += self.n_envs

    # ------------------------------------------------------------------ sample
    def sample_indices(
        self, rng: np.random.Generator, batch_size: int, n_batches: int | None = None
    ) -> np.ndarray:
        """Flat positions (``row * n_envs + env``): uniform, or by priority when prioritized."""
        n = len(self)
        if n == 0:
            raise ConfigError("cannot sample from an empty replay buffer")
        shape = (batch_size,) if n_batches is None else (n_batches, batch_size)
        if self.tree is None:
            return rng.integers(0, n, size=shape)
        # stratified: one draw from each of batch_size equal slices of the total priority
        total = self.tree.total
        seg = total / batch_size
        u = (np.arange(batch_size) + rng.random(shape)) * seg
        return self.tree.find(np.minimum(u, np.nextafter(total, 0.0))).reshape(shape)

    def sample(
        self,
        rng: np.random.Generator,
        batch_size: int,
        n_batches: int | None = None,
        beta: float | None = None,
    ) -> ReplaySample:
        """Draw ``batch_size`` transitions (``n_batches`` minibatches of them if given) ~ U(D)."""
        return self.gather(self.sample_indices(rng, batch_size, n_batches), beta=beta)

    def gather(self, flat: np.ndarray, beta: float | None = None) -> ReplaySample:
        """The transitions (with n-step returns and discounts) at flat positions ``flat``."""
        row = env = None
        if self.n_step == 1:
            # ``flat`` is the C-order position in the (rows, n_envs) storage, so each
            # array is read as one flat take: a third of the cost of (row, env) indexing
            rewards = self._take(self.rewards, flat)
            discounts = np.where(
                self._take(self.terminated, flat), np.float32(0.0), np.float32(self.gamma)
            )
            next_obs = self._take(self.next_obs, flat)
        else:
            row, env = flat // self.n_envs, flat % self.n_envs
            rewards, discounts, last = self._n_step(row, env)
            next_obs = self.next_obs[last, env]
        if self.tree is None:
            weights = np.ones(flat.shape, dtype=np.float32)
        else:
            b = self.beta if beta is None else float(beta)
            prob = self.tree.get(flat) / self.tree.total
            w = (len(self) * prob) ** (-b)
            weights = (w / w.max(axis=-1, keepdims=True)).astype(np.float32)
        return ReplaySample(
            self._take(self.obs, flat) if row is None else self.obs[row, env],
            self._take(self.actions, flat) if row is None else self.actions[row, env],
            rewards,
            discounts,
            next_obs,
            weights,
            flat,
        )

    @staticmethod
    def _take(a: np.ndarray, flat: np.ndarray) -> np.ndarray:
        """``a[flat // n_envs, flat % n_envs]`` for ``a`` of shape ``(rows, n_envs, ...)``."""
        item = a.shape[2:]
        return a.reshape((-1, *item)).take(flat.ravel(), axis=0).reshape(flat.shape + item)

    def _n_step(
        self, row: np.ndarray, env: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``sum_k gamma^k r_{t+k}`` for up to ``n_step`` steps, cut at episode ends and the newest row."""
        newer = (self.pos - 1 - row) % self.rows  # rows stored after this one
        return n_step_return(
            self.rewards, self.terminated, self.truncated, row, env, newer, self.n_step, self.gamma
        )

    def update_priorities(self, flat: np.ndarray, td_errors: np.ndarray) -> None:
        """Set the priorities of the sampled positions to ``|delta| + eps`` (later wins)."""
        if self.tree is None:
            return
        pr = np.abs(np.asarray(td_errors, dtype=np.float64)).ravel() + self.priority_eps
        self.max_priority = max(self.max_priority, float(pr.max()))
        self.tree.set(np.asarray(flat).ravel(), pr**self.alpha)

    # ------------------------------------------------------------------ checkpoints
    def state_arrays(self, prefix: str = "replay") -> dict[str, np.ndarray]:
        """The stored rows (only those filled) as named arrays for a checkpoint."""
        k = self.filled_rows
        out = {
            f"{prefix}/obs": self.obs[:k],
            f"{prefix}/next_obs": self.next_obs[:k],
            f"{prefix}/actions": self.actions[:k],
            f"{prefix}/rewards": self.rewards[:k],
            f"{prefix}/terminated": self.terminated[:k],
            f"{prefix}/truncated": self.truncated[:k],
        }
        if self.tree is not None:
            out[f"{prefix}/priorities"] = self.tree.get(np.arange(k * self.n_envs))
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "n_envs": self.n_envs,
            "pos": self.pos,
            "full": self.full,
            "added": self.added,
            "max_priority": self.max_priority,
        }

    def load_state(
        self, arrays: dict[str, np.ndarray], state: dict[str, Any], prefix: str = "replay"
    ) -> None:
        """Restore what :meth:`state_arrays` and :meth:`state_dict` saved."""
        names = ("obs", "next_obs", "actions", "rewards", "terminated", "truncated")
        restore_rows(self, arrays, state, prefix, names)
        self.pos = int(state["pos"])
        self.full = bool(state["full"])
        self.added = int(state["added"])
        self.max_priority = float(state["max_priority"])
        if self.tree is not None:
            pr = arrays.get(f"{prefix}/priorities")
            if pr is None:
                raise CheckpointError("checkpoint has no replay priorities")
            self.tree = SumTree(self.capacity)
            if len(pr):
                self.tree.set(np.arange(len(pr)), pr)
