"""The replay buffer D of text section 5 for Atari: each 84 x 84 frame stored once, as uint8.

A stacked Atari observation ``s_t`` is the last 4 frames; ``s_{t+1}`` shares 3 of them.
Storing both stacks per transition costs 8 frames (56 KB); storing ``s_t`` alone 4 frames
(28 KB, 26 GB for a million transitions). :class:`FrameReplayBuffer` keeps one frame per
step in a ring and rebuilds both stacks at sample time, so a transition costs one frame
plus 12 bytes (7,068 bytes; a million need 7.1 GB). The rebuilt stacks are the ones the
environment produced: frames never cross an episode start (the stack there is padded the
way Gymnasium's ``FrameStackObservation`` pads, by repeating the first frame, or with
zeros), a next observation never comes from the following episode, and the final frame of
a *truncated* episode is kept (one extra slot), so a time-limit cut bootstraps from the
true ``s_{t+1}``. A *terminated* transition's ``next_obs`` never enters the target
(its discount ``gamma * (1 - terminated)`` is 0), so by default its final frame is not
stored and ``next_obs`` repeats ``obs``; ``keep_terminal_frames=True`` stores it too. The
buffer states its memory before it allocates and refuses a capacity the machine cannot
hold. Its samples are :class:`~markovrl.deep.replay.ReplaySample`, like
:class:`~markovrl.deep.replay.ReplayBuffer`'s, with n-step returns if asked.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from markovrl.deep.memory import available_memory, check_fits, gigabytes
from markovrl.deep.replay import ReplaySample, n_step_return, restore_rows, ring_rows
from markovrl.errors import ConfigError, ValidationError

__all__ = ["FrameReplayBuffer", "frame_replay_bytes"]

Padding = Literal["reset", "zero"]

# per slot besides the frame: action int32, reward float32, terminated, truncated,
# first-of-episode and is-a-transition flags (one byte each)
_META_BYTES = 4 + 4 + 4


def frame_replay_bytes(capacity: int, frame_shape: tuple[int, ...] = (84, 84)) -> int:
    """Bytes a :class:`FrameReplayBuffer` of ``capacity`` slots allocates."""
    return int(capacity) * (int(np.prod(frame_shape)) + _META_BYTES)


class FrameReplayBuffer:
    """A ring of single frames from which stacked transitions are rebuilt at sample time.

    Args:
        capacity: slots kept per buffer (one per transition, plus one for the final frame
            of each truncated episode); the oldest are overwritten first. Rounded up to a
            multiple of ``n_envs``; each environment has its own ring of
            ``capacity / n_envs`` slots.
        frame_shape: one frame, ``(84, 84)``; observations are ``frame_shape + (stack,)``
            (channels last, as :func:`markovrl.deep.atari.make_atari` gives them).
        stack: frames per observation.
        gamma: the discount used to form ``discounts``.
        n_envs: environments that add one transition each per :meth:`add`.
        n_step: steps of reward summed before bootstrapping (cut at an episode's end and
            at the newest stored step).
        padding: how the environment fills a stack at an episode's start: ``"reset"``
            repeats the first frame (Gymnasium's ``FrameStackObservation`` default, what
            :func:`~markovrl.deep.atari.make_atari` uses), ``"zero"`` uses zeros. The
            first observation of each episode is checked against it.
        keep_terminal_frames: also store the final frame of terminated episodes, so that
            ``next_obs`` is the true final observation there too (one slot per episode).
        check_memory: refuse a capacity larger than the memory available now.
    """

    def __init__(
        self,
        capacity: int,
        frame_shape: tuple[int, ...] = (84, 84),
        stack: int = 4,
        gamma: float = 0.99,
        n_envs: int = 1,
        n_step: int = 1,
        padding: Padding = "reset",
        keep_terminal_frames: bool = False,
        check_memory: bool = True,
    ) -> None:
        rows = ring_rows(capacity, n_envs, n_step)
        if stack < 1:
            raise ConfigError(f"stack must be >= 1; got {stack}")
        if padding not in ("reset", "zero"):
            raise ConfigError(f"padding must be 'reset' or 'zero'; got {padding!r}")
        self.n_envs = int(n_envs)
        self.rows = rows
        if self.rows < stack + n_step:
            raise ConfigError(
                f"buffer_size {capacity} is too small for {stack}-frame stacks "
                f"and {n_step}-step returns"
            )
        self.capacity = self.rows * self.n_envs
        self.frame_shape = tuple(int(d) for d in frame_shape)
        self.stack = int(stack)
        self.obs_shape = (*self.frame_shape, self.stack)
        self.gamma = float(gamma)
        self.n_step = int(n_step)
        self.padding: Padding = padding
        self.keep_terminal_frames = bool(keep_terminal_frames)
        self.bytes_per_slot = int(np.prod(self.frame_shape)) + _META_BYTES
        self.nbytes = self.capacity * self.bytes_per_slot
        if check_memory:
            check_fits(self.capacity, self.bytes_per_slot, "a frame replay buffer")
        shape = (self.rows, self.n_envs)
        # np.zeros maps pages lazily: memory is used as the ring fills, not up front
        self.frames = np.zeros(shape + self.frame_shape, dtype=np.uint8)
        self.actions = np.zeros(shape, dtype=np.int32)
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.terminated = np.zeros(shape, dtype=bool)
        self.truncated = np.zeros(shape, dtype=bool)
        self.first = np.zeros(shape, dtype=bool)  # the first frame of an episode
        self.is_transition = np.zeros(shape, dtype=bool)  # False: a final-frame slot
        self.pos = np.zeros(self.n_envs, dtype=np.int64)  # next slot to write, per env
        self.written = np.zeros(self.n_envs, dtype=np.int64)  # slots ever written, per env
        self.starting = np.ones(self.n_envs, dtype=bool)  # the next add starts an episode
        self.finals = 0  # final-frame slots now stored
        self.prioritized = False  # uniform sampling only (ReplayBuffer's interface)
        self.added = 0  # transitions ever added

    # ------------------------------------------------------------------ memory
    def memory(self) -> dict[str, Any]:
        """What the buffer allocates: per transition, in total, and what the machine has."""
        return {
            "capacity": self.capacity,
            "bytes_per_transition": self.bytes_per_slot,
            "total_bytes": self.nbytes,
            "available_bytes": available_memory(),
            "frame_shape": list(self.frame_shape),
            "stack": self.stack,
        }

    def describe(self) -> str:
        """One line for a log: capacity, bytes per transition, total."""
        return (
            f"frame replay: {self.capacity:,} transitions x {self.bytes_per_slot:,} bytes "
            f"= {gigabytes(self.nbytes)} (one {'x'.join(map(str, self.frame_shape))} uint8 "
            f"frame per step, {self.stack}-frame stacks rebuilt at sample time)"
        )

    # ------------------------------------------------------------------ size
    def _count(self) -> np.ndarray:
        return np.minimum(self.written, self.rows)

    def _window(self) -> tuple[np.ndarray, np.ndarray]:
        """Per env: first sampleable offset from the oldest slot, and how many offsets."""
        count = self._count()
        skip = np.where(self.written > self.rows, self.stack - 1, 0)
        pending = ~self.starting  # the newest transition still waits for its next frame
        n = np.maximum(count - skip - pending, 0)
        return skip, n

    def __len__(self) -> int:
        _, n = self._window()
        return max(int(n.sum()) - self.finals, 0)

    # ------------------------------------------------------------------ add
    def _write(
        self,
        e: int,
        frame: np.ndarray,
        action: Any,
        reward: Any,
        term: bool,
        trunc: bool,
        first: bool,
        is_transition: bool,
    ) -> int:
        p = int(self.pos[e])
        if self.written[e] >= self.rows and not self.is_transition[p, e]:
            self.finals -= 1
        self.frames[p, e] = frame
        self.actions[p, e] = action
        self.rewards[p, e] = reward
        self.terminated[p, e] = term
        self.truncated[p, e] = trunc
        self.first[p, e] = first
        self.is_transition[p, e] = is_transition
        if not is_transition:
            self.finals += 1
        self.pos[e] = (p + 1) % self.rows
        self.written[e] += 1
        return p

    def _check_start(self, e: int, obs: np.ndarray) -> None:
        last = obs[..., -1]
        if self.padding == "reset":
            ok = all(np.array_equal(obs[..., k], last) for k in range(self.stack - 1))
        else:
            ok = not obs[..., :-1].any()
        if not ok:
            raise ValidationError(
                f"the first observation of an episode (env {e}) is not padded with "
                f"padding={self.padding!r}: build the env with FrameStackObservation("
                f"padding_type={self.padding!r}) or pass the padding it uses"
            )

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> np.ndarray:
        """Store one transition per environment (each argument has a leading ``n_envs`` axis).

        ``obs[e]`` must continue environment ``e``'s previous ``next_obs`` (or start an
        episode after one ended); ``next_obs`` is the observation the step produced, also
        when the episode ended there (before any reset). Returns the flat positions
        (``slot * n_envs + env``) where the transitions were stored.
        """
        obs = np.asarray(obs)
        next_obs = np.asarray(next_obs)
        want = (self.n_envs, *self.obs_shape)
        if obs.shape != want or next_obs.shape != want:
            raise ValidationError(
                f"frame replay expects observations of shape {want}; got {obs.shape} "
                f"and {next_obs.shape}"
            )
        actions = np.asarray(actions).reshape(self.n_envs)
        rewards = np.asarray(rewards).reshape(self.n_envs)
        terminated = np.asarray(terminated, dtype=bool).reshape(self.n_envs)
        truncated = np.asarray(truncated, dtype=bool).reshape(self.n_envs)
        flat = np.empty(self.n_envs, dtype=np.int64)
        for e in range(self.n_envs):
            start = bool(self.starting[e])
            if start:
                self._check_start(e, obs[e])
            elif self.stack > 1:
                prev = (int(self.pos[e]) - 1) % self.rows
                if not np.array_equal(obs[e][..., -2], self.frames[prev, e]):
                    raise ValidationError(
                        f"the observation of env {e} does not continue its previous one: "
                        "add each environment's transitions in order, and the first of "
                        "an episode only after the previous episode ended"
                    )
            term, trunc = bool(terminated[e]), bool(truncated[e])
            p = self._write(e, obs[e][..., -1], actions[e], rewards[e], term, trunc, start, True)
            flat[e] = p * self.n_envs + e
            ended = term or trunc
            if ended and (not term or self.keep_terminal_frames):
                self._write(e, next_obs[e][..., -1], 0, 0.0, False, False, False, False)
            self.starting[e] = ended
        self.added += self.n_envs
        return flat

    def sync_episodes(self, obs: np.ndarray) -> None:
        """Environments were reset (or rebuilt) outside an episode's end: drop what dangles.

        For each env whose stored episode ``obs[e]`` does not continue, the newest
        transition (still waiting for its next frame) is dropped and the next add starts a
        new episode.
        """
        obs = np.asarray(obs)
        for e in range(self.n_envs):
            if self.starting[e]:
                continue
            prev = (int(self.pos[e]) - 1) % self.rows
            continues = self.stack > 1 and np.array_equal(obs[e][..., -2], self.frames[prev, e])
            if not continues:
                self.is_transition[prev, e] = False
                self.finals += 1
                self.starting[e] = True

    # ------------------------------------------------------------------ sample
    def sample_indices(
        self, rng: np.random.Generator, batch_size: int, n_batches: int | None = None
    ) -> np.ndarray:
        """Flat positions of stored transitions, uniformly at random."""
        if len(self) == 0:
            raise ConfigError("cannot sample from an empty replay buffer")
        shape = (batch_size,) if n_batches is None else (n_batches, batch_size)
        skip, n = self._window()
        oldest = (self.pos - self._count()) % self.rows
        cum = np.cumsum(n)
        total = int(cum[-1])
        flat = np.empty(int(np.prod(shape)), dtype=np.int64)
        todo = np.arange(flat.size)
        while todo.size:
            u = rng.integers(0, total, size=todo.size)
            e = np.searchsorted(cum, u, side="right")
            off = u - (cum[e] - n[e])
            slot = (oldest[e] + skip[e] + off) % self.rows
            flat[todo] = slot * self.n_envs + e
            todo = todo[~self.is_transition[slot, e]]  # final-frame slots: draw again
        return flat.reshape(shape)

    def sample(
        self,
        rng: np.random.Generator,
        batch_size: int,
        n_batches: int | None = None,
        beta: float | None = None,
    ) -> ReplaySample:
        """Draw ``batch_size`` transitions (``n_batches`` minibatches of them if given) ~ U(D)."""
        return self.gather(self.sample_indices(rng, batch_size, n_batches))

    def stacks(self, slot: np.ndarray, env: np.ndarray) -> np.ndarray:
        """The observations ending at ``slot`` of ``env``: ``slot.shape + obs_shape``."""
        s = self.stack
        # d = frames back to the episode's first frame, capped at stack - 1
        d = np.full(slot.shape, s - 1, dtype=np.int64)
        for j in range(s - 2, -1, -1):
            d = np.where(self.first[(slot - j) % self.rows, env], j, d)
        back = np.arange(s - 1, -1, -1)  # position k of the stack is `back[k]` frames old
        b = back[None, :]
        if self.padding == "reset":
            idx = (slot[..., None] - np.minimum(b, d[..., None])) % self.rows
            out = self.frames[idx, env[..., None]]
        else:
            idx = (slot[..., None] - b) % self.rows
            out = self.frames[idx, env[..., None]]
            out[b > d[..., None]] = 0
        return np.moveaxis(out, -len(self.frame_shape) - 1, -1)

    def gather(self, flat: np.ndarray, beta: float | None = None) -> ReplaySample:
        """The transitions (with n-step returns and discounts) at flat positions ``flat``."""
        flat = np.asarray(flat, dtype=np.int64)
        shape = flat.shape
        f = flat.ravel()
        slot, env = f // self.n_envs, f % self.n_envs
        rewards, discounts, last = self._returns(slot, env)
        # the next observation: the stack at the following slot, except after a
        # termination whose final frame was not stored (then a placeholder: obs itself)
        no_next = self.terminated[last, env] & ~self.keep_terminal_frames
        nxt = np.where(no_next, last, (last + 1) % self.rows)
        obs = self.stacks(slot, env)
        next_obs = self.stacks(nxt, env)
        return ReplaySample(
            obs.reshape(shape + self.obs_shape),
            self.actions[slot, env].reshape(shape),
            rewards.reshape(shape),
            discounts.reshape(shape),
            next_obs.reshape(shape + self.obs_shape),
            np.ones(shape, dtype=np.float32),
            flat,
        )

    def _returns(
        self, slot: np.ndarray, env: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``sum_k gamma^k r_{t+k}`` over up to ``n_step`` transitions of the same episode."""
        if self.n_step == 1:
            disc = (self.gamma * ~self.terminated[slot, env]).astype(np.float32)
            return self.rewards[slot, env].copy(), disc, slot
        newest = (self.pos[env] - 1) % self.rows
        # transitions whose next frame is stored: all but a pending newest one
        complete_until = np.where(self.starting[env], newest, (newest - 1) % self.rows)
        newer = (complete_until - slot) % self.rows  # complete transitions after this one
        return n_step_return(
            self.rewards, self.terminated, self.truncated, slot, env, newer, self.n_step, self.gamma
        )

    def update_priorities(self, flat: np.ndarray, td_errors: np.ndarray) -> None:
        """Uniform replay: nothing to update (kept for the ReplayBuffer interface)."""

    # ------------------------------------------------------------------ checkpoints
    def state_arrays(self, prefix: str = "replay") -> dict[str, np.ndarray]:
        """The filled rows as named arrays for a checkpoint."""
        k = int(self._count().max())
        names = ("frames", "actions", "rewards", "terminated", "truncated", "first")
        out = {f"{prefix}/{n}": getattr(self, n)[:k] for n in names}
        out[f"{prefix}/is_transition"] = self.is_transition[:k]
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": "frames",
            "rows": self.rows,
            "n_envs": self.n_envs,
            "pos": self.pos.tolist(),
            "written": self.written.tolist(),
            "starting": self.starting.tolist(),
            "finals": self.finals,
            "added": self.added,
        }

    def load_state(
        self, arrays: dict[str, np.ndarray], state: dict[str, Any], prefix: str = "replay"
    ) -> None:
        """Restore what :meth:`state_arrays` and :meth:`state_dict` saved."""
        names = ("frames", "actions", "rewards", "terminated", "truncated", "first")
        restore_rows(self, arrays, state, prefix, (*names, "is_transition"))
        self.pos = np.asarray(state["pos"], dtype=np.int64)
        self.written = np.asarray(state["written"], dtype=np.int64)
        self.starting = np.asarray(state["starting"], dtype=bool)
        self.finals = int(state["finals"])
        self.added = int(state["added"])
