"""Stepping environments and recording their episodes (text section 3.1: the agent-environment loop).

An agent acts, the environment answers with ``(r_{t+1}, s_{t+1}, terminated, truncated)``,
and an episode that ends starts again. :class:`EpisodeRecorder` remembers how each
env's current episode began and every action since, so a checkpoint can hold the
episodes under way and a resumed run can rebuild them exactly (DQN and the on-policy
agents both wrap their envs in it). :class:`StepCollector` steps a list of envs in
lockstep one step at a time, as DQN's loop does: it returns each step's transitions
``(s, a, r, s', terminated, truncated)`` with the true ``s'`` of an episode that ended,
resets those envs, and keeps the returns and lengths of the episodes that ended.
"""

from __future__ import annotations

import warnings
from collections import deque
from typing import Any, NamedTuple

import gymnasium
import numpy as np

from markovrl.errors import ConfigError

__all__ = ["EpisodeRecorder", "StepCollector", "Transitions", "copy_env"]


class EpisodeRecorder(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Remembers how the current episode began and every action since, to rebuild it.

    ``start`` is ``{"seed": s}`` after ``reset(seed=s)``, or ``{"rng": state}``, the bit
    generator state of ``env.unwrapped.np_random`` just before a ``reset()`` without a
    seed (the vector env's autoreset); ``actions`` are the actions the episode has taken.
    :meth:`replay` starts the same episode again in this env and steps the same actions,
    which rebuilds the env exactly when its randomness all comes from that generator
    (Gymnasium's convention; true of every markovrl and Gymnasium classic-control env).
    """

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.start: dict[str, Any] | None = None
        self.actions: list[Any] = []

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[Any, Any]:
        if seed is not None:
            self.start = {"seed": int(seed)}
        else:
            self.start = {"rng": self.env.unwrapped.np_random.bit_generator.state}
        if options is not None:
            self.start["options"] = options
        self.actions = []
        return self.env.reset(seed=seed, options=options)  # type: ignore[no-any-return]

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        # (a Box action is a row of the batch array: copied; a Discrete one is a scalar)
        self.actions.append(action.copy() if isinstance(action, np.ndarray) else action)
        return self.env.step(action)  # type: ignore[no-any-return]

    def action_array(self) -> np.ndarray:
        """The episode's actions stacked, shaped ``(steps, ...)``."""
        if not self.actions:
            shape = self.action_space.shape or ()
            return np.zeros((0, *shape), self.action_space.dtype)
        return np.stack(self.actions)

    def replay(self, start: dict[str, Any], actions: np.ndarray) -> tuple[Any, float]:
        """Begin the episode ``start`` again and take ``actions``: ``(last obs, summed reward)``."""
        options = start.get("options")
        if "seed" in start:
            obs, _ = self.reset(seed=int(start["seed"]), options=options)
        else:
            self.env.reset(seed=0)  # (an env must be reset once before its state is set)
            self.env.unwrapped.np_random.bit_generator.state = start["rng"]
            obs, _ = self.reset(options=options)
        ret = 0.0
        for a in actions:
            obs, r, _, _, _ = self.step(a)
            ret += float(r)
        return obs, ret


def copy_env(env: Any) -> Any:
    """A fresh env made from ``env``'s registered spec (another copy to step or evaluate in)."""
    spec = getattr(env, "spec", None)
    if spec is None:
        raise ConfigError(
            "n_envs > 1 and periodic evaluation need an env made from a registered id"
        )
    return gymnasium.make(spec)


class Transitions(NamedTuple):
    """One step of every env: ``(s, a, r, s', terminated, truncated)``, one row per env."""

    obs: np.ndarray
    actions: list[int]
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


class StepCollector:
    """Steps ``envs`` in lockstep, one step of each per call, resetting an env whose episode ended.

    ``obs`` is ``s_t`` of every env (``None`` until :meth:`start`); ``episodes``,
    ``recent_returns`` and ``recent_lengths`` count and keep (the last 100 of) the
    episodes that ended. :meth:`episode_state` and :meth:`restore` carry the episodes
    under way through a checkpoint, as ``env/{i}/actions`` and ``env/{i}/obs`` arrays.
    """

    def __init__(self, envs: list[Any], obs_shape: tuple[int, ...], obs_dtype: Any) -> None:
        self.envs = [EpisodeRecorder(e) for e in envs]
        self.obs_shape, self.obs_dtype = obs_shape, obs_dtype
        self.obs: np.ndarray | None = None
        self.episode_return = np.zeros(len(envs))
        self.episode_length = np.zeros(len(envs), dtype=np.int64)
        self.episodes = 0
        self.recent_returns: deque[float] = deque(maxlen=100)
        self.recent_lengths: deque[int] = deque(maxlen=100)
        self._saved: tuple[list[dict[str, Any]], list[np.ndarray], list[np.ndarray]] | None = None

    def _reset(self, i: int, seed: int | None) -> np.ndarray:
        obs, _ = self.envs[i].reset(seed=seed)
        self.episode_return[i] = 0.0
        self.episode_length[i] = 0
        return np.asarray(obs, dtype=self.obs_dtype)

    def start(self, seed: int | None) -> np.ndarray:
        """Reset every env (env ``i`` with ``seed * 1000 + i``; ``None``: unseeded), or
        rebuild the episodes :meth:`restore` was given; returns ``s_0`` of each."""
        obs = np.zeros((len(self.envs), *self.obs_shape), dtype=self.obs_dtype)
        saved, self._saved = self._saved, None
        for i in range(len(self.envs)):
            if saved is None:
                obs[i] = self._reset(i, None if seed is None else seed * 1000 + i)
            else:
                obs[i] = self._rebuild(i, saved[0][i], saved[1][i], saved[2][i])
        self.obs = obs
        return obs

    def _rebuild(
        self, i: int, start: dict[str, Any], actions: np.ndarray, saved: np.ndarray
    ) -> np.ndarray:
        o, ret = self.envs[i].replay(start, [int(a) for a in actions])  # type: ignore[arg-type]
        self.episode_return[i] = ret
        self.episode_length[i] = len(actions)
        o = np.asarray(o, dtype=self.obs_dtype)
        if not np.array_equal(o, saved):
            warnings.warn(
                f"environment {i} did not replay to its saved state; starting a new episode",
                RuntimeWarning,
                stacklevel=4,
            )
            return self._reset(i, None)
        return o

    def step(self, actions: list[int]) -> Transitions:
        """Take ``actions`` (one per env); return the transitions, with the true ``s'``."""
        obs = self.obs
        assert obs is not None, "call start() first"
        n = len(self.envs)
        next_obs = np.empty_like(obs)
        rewards = np.empty(n, dtype=np.float32)
        terms = np.empty(n, dtype=bool)
        truncs = np.empty(n, dtype=bool)
        for i, env in enumerate(self.envs):
            o2, r, te, tr, _ = env.step(actions[i])
            next_obs[i], rewards[i], terms[i], truncs[i] = o2, r, te, tr
            self.episode_return[i] += r
            self.episode_length[i] += 1
        self.obs = next_obs
        ended = np.flatnonzero(terms | truncs).tolist()
        if ended:  # s_0 of the next episode replaces s' in obs, never in the transitions
            self.obs = next_obs.copy()
            for i in ended:
                self.recent_returns.append(float(self.episode_return[i]))
                self.recent_lengths.append(int(self.episode_length[i]))
                self.episodes += 1
                self.obs[i] = self._reset(i, None)
        return Transitions(obs, actions, rewards, next_obs, terms, truncs)

    def episode_state(self) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
        """Each env's episode start (JSON) and its actions and current observation (arrays)."""
        if self.obs is None:
            return [], {}
        arrays: dict[str, np.ndarray] = {}
        for i, rec in enumerate(self.envs):
            arrays[f"env/{i}/actions"] = np.asarray(rec.actions, dtype=np.int64)
            arrays[f"env/{i}/obs"] = np.asarray(self.obs[i])
        return [dict(rec.start or {}) for rec in self.envs], arrays

    def restore(self, starts: list[dict[str, Any]], arrays: dict[str, np.ndarray]) -> None:
        """Rebuild the episodes :meth:`episode_state` saved at the next :meth:`start`."""
        n = len(starts)
        self._saved = (
            starts,
            [arrays[f"env/{i}/actions"] for i in range(n)],
            [arrays[f"env/{i}/obs"] for i in range(n)],
        )
