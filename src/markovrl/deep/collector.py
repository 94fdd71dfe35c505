"""Stepping environments and recording their episodes (text section 3.1: the agent-environment loop).

An agent acts, the environment answers with ``(r_{t+1}, s_{t+1}, terminated, truncated)``,
and an episode that ends starts again. :class:`EpisodeRecorder` remembers how each
env's current episode began and every action since, so a checkpoint can hold the
episodes under way and a resumed run can rebuild them exactly (DQN and the on-policy
agents both wrap their envs in it). :class:`StepCollector` steps a list of envs in
lockstep one step at a time, as DQN's loop does: it returns each step's transitions
``(s, a, r, s', terminated, truncated)`` with the true ``s'`` of an episode that ended,
resets those envs, and keeps the returns and lengths of the episodes that ended.
:class:`RolloutCollector` steps a Gymnasium vector env (same-step autoreset) for A2C's
and PPO's rollouts of ``n_steps``, recording, per step, the value of the observation each
action actually led to, so truncated episodes bootstrap correctly in GAE
(:func:`markovrl.deep.advantages.gae`); :class:`RunningMeanStd` standardises its
observations when asked.
"""

from __future__ import annotations

import copy
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import gymnasium
import numpy as np

from markovrl.errors import CheckpointError

__all__ = [
    "EpisodeRecorder",
    "Recorder",
    "Rollout",
    "RolloutCollector",
    "RunningMeanStd",
    "StepCollector",
    "Transitions",
    "make_vector_env",
]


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


@runtime_checkable
class Recorder(Protocol):
    """How a vector env's copy tells its episode under way (:class:`EpisodeRecorder`'s face)."""

    start: dict[str, Any] | None

    def action_array(self) -> np.ndarray: ...

    def replay(self, start: dict[str, Any], actions: np.ndarray) -> tuple[Any, float]: ...

    def reset(self) -> tuple[Any, Any]: ...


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
        ended: list[int] = []
        for i, env in enumerate(self.envs):
            o2, r, te, tr, _ = env.step(actions[i])
            next_obs[i], rewards[i], terms[i], truncs[i] = o2, r, te, tr
            self.episode_return[i] += r
            self.episode_length[i] += 1
            if te or tr:
                ended.append(i)
        self.obs = next_obs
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


# --------------------------------------------------------------------------- rollouts (A2C, PPO)
class RunningMeanStd:
    """Running mean and variance of observations (parallel algorithm of Chan et al.)."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = 1e-4

    def update(self, x: np.ndarray) -> None:
        bm, bv, bc = x.mean(0), x.var(0), x.shape[0]
        delta = bm - self.mean
        tot = self.count + bc
        self.mean = self.mean + delta * bc / tot
        m2 = self.var * self.count + bv * bc + delta**2 * self.count * bc / tot
        self.var = m2 / tot
        self.count = tot

    def normalize(self, x: np.ndarray, clip: float = 10.0) -> np.ndarray:
        out = (x - self.mean) / np.sqrt(self.var + 1e-8)
        return np.clip(out, -clip, clip).astype(np.float32)


def make_vector_env(env: Any, n_envs: int, fast: bool = False) -> Any:
    """``n_envs`` copies of ``env`` (an id, or an env: each copy made by
    :func:`~markovrl.envs.make.copy_env`, or deep-copied when it has no spec) in a SyncVectorEnv.

    Autoreset is same-step: when an episode ends, ``step`` returns the first observation
    of the next one and puts the last one in ``info["final_obs"]``. Each copy is wrapped
    in an :class:`EpisodeRecorder` (``venv.envs[i]``), so a checkpoint can hold the
    episodes under way and a resumed agent can rebuild them. With ``fast``, a plain
    CartPole's copies are one :class:`~markovrl.envs.cartpole_copies.CartPoleVector`
    instead, stepped in one compiled call and bit for bit the same vector env.
    """
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    from markovrl.envs.make import copy_env, make_env

    fns: list[Callable[[], Any]]
    if isinstance(env, str):
        fns = [lambda: EpisodeRecorder(make_env(env)) for _ in range(n_envs)]
    elif getattr(env, "spec", None) is not None:
        fns = [lambda: EpisodeRecorder(copy_env(env)) for _ in range(n_envs)]
    else:
        fns = [lambda: EpisodeRecorder(copy.deepcopy(env)) for _ in range(n_envs)]
    if fast and (isinstance(env, str) or getattr(env, "spec", None) is not None):
        from markovrl.envs.cartpole_copies import CartPoleVector

        probe = fns[0]().env
        twin = CartPoleVector.twin_of(probe, n_envs)
        if twin is not None:
            return twin
        probe.close()
    return SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)


@dataclass
class Rollout:
    """One rollout, arrays shaped ``(n_steps, n_envs, ...)`` (numpy)."""

    obs: np.ndarray
    actions: np.ndarray
    log_probs: np.ndarray
    values: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_values: np.ndarray
    episode_returns: list[float] = field(default_factory=list)
    episode_lengths: list[int] = field(default_factory=list)


class RolloutCollector:
    """Steps a vector env with a policy and records what GAE needs, truncations included."""

    def __init__(
        self,
        venv: Any,
        encode: Callable[[Any], np.ndarray],
        policy_step: Callable[[Any, Any], tuple[Any, Any]],
        value_fn: Callable[[Any], Any],
        to_env: Callable[[np.ndarray], np.ndarray] = lambda a: a,
        obs_rms: RunningMeanStd | None = None,
        continuous: bool = False,
    ) -> None:
        self.venv = venv
        self.n_envs = int(venv.num_envs)
        self.encode = encode
        self.policy_step = policy_step  # (obs, key) -> ([action..., log_prob, value], key)
        self.continuous = continuous
        self.value_fn = value_fn  # obs -> value
        self.to_env = to_env  # the policy's actions as the env takes them (offset, clipped)
        self.obs_rms = obs_rms
        self.obs: np.ndarray | None = None
        self._ep_ret = np.zeros(self.n_envs)
        self._ep_len = np.zeros(self.n_envs, np.int64)

    def reset(self, seed: int) -> None:
        obs, _ = self.venv.reset(seed=[seed + i for i in range(self.n_envs)])
        self.obs = self.encode(obs)
        self._ep_ret[:] = 0.0
        self._ep_len[:] = 0

    def _recorders(self) -> list[Recorder] | None:
        envs = getattr(self.venv, "envs", None)
        if envs is None or not all(isinstance(e, Recorder) for e in envs):
            return None
        return list(envs)

    def episode_state(self) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]] | None:
        """The episodes under way: each env's start (JSON) and arrays (actions, obs, sums).

        ``None`` when the vector env's copies are not :class:`EpisodeRecorder` s (a vector
        env not built by :func:`make_vector_env`) or the collector was never reset.
        """
        recs = self._recorders()
        if recs is None or self.obs is None or any(r.start is None for r in recs):
            return None
        starts = [dict(r.start or {}) for r in recs]
        arrays = {f"env/{i}/actions": r.action_array() for i, r in enumerate(recs)}
        arrays["env/obs"] = np.asarray(self.obs)
        arrays["env/episode_return"] = self._ep_ret.copy()
        arrays["env/episode_length"] = self._ep_len.copy()
        return starts, arrays

    def restore(self, starts: list[dict[str, Any]], arrays: dict[str, np.ndarray]) -> None:
        """Rebuild the episodes :meth:`episode_state` saved by replaying their actions.

        Each env is checked against the saved observation; one that does not replay to it
        (its randomness is not all in ``np_random``, or the env differs) warns and starts a
        new episode instead, as a fresh reset would.
        """
        import warnings

        recs = self._recorders()
        if recs is None or len(starts) != self.n_envs:
            raise CheckpointError(
                f"the checkpoint holds {len(starts)} episodes under way; this agent steps "
                f"{self.n_envs} environments"
            )
        saved = np.asarray(arrays["env/obs"])
        obs = np.empty_like(saved)
        self._ep_ret[:] = np.asarray(arrays["env/episode_return"], np.float64)
        self._ep_len[:] = np.asarray(arrays["env/episode_length"], np.int64)
        for i, rec in enumerate(recs):
            actions = np.asarray(arrays[f"env/{i}/actions"])
            o, _ = rec.replay(starts[i], actions)
            x = self.encode(np.asarray(o)[None])[0]
            if x.shape != saved[i].shape or not np.array_equal(x, saved[i]):
                warnings.warn(
                    f"environment {i} did not replay to its saved observation; "
                    "it starts a new episode (the resumed run is no longer an exact replay)",
                    RuntimeWarning,
                    stacklevel=3,
                )
                o, _ = rec.reset()
                x = self.encode(np.asarray(o)[None])[0]
                self._ep_ret[i], self._ep_len[i] = 0.0, 0
            obs[i] = x
        self.obs = obs

    def _prep(self, obs: np.ndarray, update: bool = False) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        if update:
            self.obs_rms.update(obs)
        return self.obs_rms.normalize(obs)

    def collect(self, n_steps: int, key: Any) -> tuple[Rollout, Any]:
        """``n_steps`` steps of every env; returns the rollout and the advanced key."""
        assert self.obs is not None, "call reset(seed) first"
        n = self.n_envs
        obs_buf: list[np.ndarray] = []
        act_buf, logp_buf, val_buf, rew_buf = [], [], [], []
        term_buf = np.zeros((n_steps, n), bool)
        trunc_buf = np.zeros((n_steps, n), bool)
        next_vals = np.zeros((n_steps, n), np.float32)
        final_fix: list[tuple[int, np.ndarray, np.ndarray]] = []
        ep_returns: list[float] = []
        ep_lengths: list[int] = []
        for t in range(n_steps):
            x = self._prep(self.obs, update=True)
            packed, key = self.policy_step(x, key)
            packed = np.asarray(packed)  # one transfer: [action..., log_prob, value]
            action = packed[:, :-2] if self.continuous else packed[:, 0].astype(np.int64)
            logp, value = packed[:, -2], packed[:, -1]
            obs, r, term, trunc, info = self.venv.step(self.to_env(action))
            obs_buf.append(x)
            act_buf.append(action)
            logp_buf.append(np.asarray(logp))
            val_buf.append(np.asarray(value))
            rew_buf.append(np.asarray(r, np.float32))
            term = np.asarray(term, bool)
            trunc = np.asarray(trunc, bool) & ~term
            term_buf[t], trunc_buf[t] = term, trunc
            self._ep_ret += r
            self._ep_len += 1
            done = term | np.asarray(trunc, bool)
            if done.any():
                if trunc.any():  # s' of a truncated episode, for its V(s') (the env reset)
                    idx = np.flatnonzero(trunc)
                    finals = np.stack([np.asarray(info["final_obs"][i]) for i in idx])
                    final_fix.append((t, idx, self.encode(finals)))
                self._end_episodes(done, ep_returns, ep_lengths)
            self.obs = self.encode(obs)
        values = np.stack(val_buf).astype(np.float32)
        self._next_values(next_vals, values, final_fix)
        rollout = Rollout(
            obs=np.stack(obs_buf),
            actions=np.stack(act_buf),
            log_probs=np.stack(logp_buf).astype(np.float32),
            values=values,
            rewards=np.stack(rew_buf),
            terminated=term_buf,
            truncated=trunc_buf,
            next_values=next_vals,
            episode_returns=ep_returns,
            episode_lengths=ep_lengths,
        )
        return rollout, key

    def _end_episodes(self, done: np.ndarray, returns: list[float], lengths: list[int]) -> None:
        """Record the return and length of each episode that ended (``done``), and start anew."""
        for i in np.flatnonzero(done):
            returns.append(float(self._ep_ret[i]))
            lengths.append(int(self._ep_len[i]))
        self._ep_ret[done] = 0.0
        self._ep_len[done] = 0

    def _next_values(
        self,
        next_vals: np.ndarray,
        values: np.ndarray,
        final_fix: list[tuple[int, np.ndarray, np.ndarray]],
    ) -> None:
        """Fill ``V(s_{t+1})`` per step: the next step's value, or a truncated episode's own."""
        n = self.n_envs
        assert self.obs is not None
        next_vals[:-1] = values[1:]
        next_vals[-1] = np.asarray(self.value_fn(self._prep(self.obs)))
        for t, idx, finals in final_fix:
            # padded to n_envs rows, so the value function compiles for one shape only
            padded = np.zeros((n, *finals.shape[1:]), finals.dtype)
            padded[: len(idx)] = finals
            next_vals[t, idx] = np.asarray(self.value_fn(self._prep(padded)))[: len(idx)]
