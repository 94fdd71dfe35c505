"""Many copies of Gymnasium's CartPole stepped in one compiled call (the env of text section 5's
deep agents, for their greedy evaluations).

A greedy evaluation (:func:`markovrl.agent.evaluate_policy_in_env`) plays its episodes one
after another, and on CartPole each step costs more in Gymnasium's wrappers and checks than
in the cart-pole's arithmetic. :class:`CartPoleCopies` holds ``n`` copies of
``CartPoleEnv``'s state and steps every copy still playing in one numba call, with the same
float64 operations in the same order as ``CartPoleEnv.step`` (its explicit Euler step), so a
copy's observations, rewards and terminations are bit for bit those of a ``CartPoleEnv``
reset with the same seed and given the same actions; each copy is reset from its own
generator, made as Gymnasium makes it from the seed. :meth:`CartPoleCopies.twin_of` builds
the copies of an env only when it is a plain ``CartPoleEnv`` under Gymnasium's
value-preserving wrappers (time limit, order enforcing, the passive checker), reading the
env's own constants and time limit; any other env gets ``None`` and plays the plain way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit

__all__ = ["CartPoleCopies", "CartPoleVector"]

#: Gymnasium's wrappers that pass CartPole's observations, rewards and ends through unchanged
_TRANSPARENT = ("TimeLimit", "OrderEnforcing", "PassiveEnvChecker")
_CONSTANTS = (
    "gravity",
    "masspole",
    "total_mass",
    "length",
    "polemass_length",
    "force_mag",
    "tau",
    "theta_threshold_radians",
    "x_threshold",
)


@njit(cache=True, boundscheck=False)
def _step(state, actions, playing, constants, obs, terminated):  # type: ignore[no-untyped-def]
    """One Euler step of every copy with ``playing[i]``, as ``CartPoleEnv.step`` takes it.

    Writes the float32 observation and the termination of each copy stepped; returns the
    index of the first action that is not 0 or 1 among them, or -1.
    """
    gravity, masspole, total_mass, length, polemass_length = constants[:5]
    force_mag, tau, theta_threshold, x_threshold = constants[5:]
    for i in range(state.shape[0]):
        if not playing[i]:
            continue
        if actions[i] != 0 and actions[i] != 1:
            return i
        x, x_dot, theta, theta_dot = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        force = force_mag if actions[i] == 1 else -force_mag
        costheta = np.cos(theta)
        sintheta = np.sin(theta)
        temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass
        thetaacc = (gravity * sintheta - costheta * temp) / (
            length * (4.0 / 3.0 - masspole * (costheta * costheta) / total_mass)
        )
        xacc = temp - polemass_length * thetaacc * costheta / total_mass
        x = x + tau * x_dot
        x_dot = x_dot + tau * xacc
        theta = theta + tau * theta_dot
        theta_dot = theta_dot + tau * thetaacc
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = x, x_dot, theta, theta_dot
        for k in range(4):
            obs[i, k] = state[i, k]
        terminated[i] = (
            x < -x_threshold
            or x > x_threshold
            or theta < -theta_threshold
            or theta > theta_threshold
        )
    return -1


class CartPoleCopies:
    """``n`` copies of a ``CartPoleEnv``: float64 states, one generator each.

    ``constants`` are the env's physical constants in :data:`_CONSTANTS`'s order;
    ``time_limit`` is its ``TimeLimit`` (0: none). Rewards are 1.0 on every step
    (Gymnasium's default reward, the Sutton & Barto variant excluded by :meth:`twin_of`).
    """

    def __init__(self, n: int, constants: Sequence[float], time_limit: int = 0) -> None:
        if n < 1:
            raise ValueError(f"CartPoleCopies needs n >= 1; got {n}")
        self.n = n
        self.constants = np.array(constants, dtype=np.float64)
        self.time_limit = int(time_limit)
        self.state = np.zeros((n, 4), np.float64)
        self.obs = np.zeros((n, 4), np.float32)
        self.terminated = np.zeros(n, np.bool_)

    @classmethod
    def twin_of(cls, env: Any, n: int) -> CartPoleCopies | None:
        """``n`` copies of ``env`` when it is a plain CartPole (see the module's note), else None."""
        from gymnasium.envs.classic_control.cartpole import CartPoleEnv

        time_limit = 0
        e = env
        while type(e) is not CartPoleEnv:
            if type(e).__name__ not in _TRANSPARENT or not type(e).__module__.startswith(
                "gymnasium.wrappers"
            ):
                return None
            if type(e).__name__ == "TimeLimit":
                time_limit = int(e._max_episode_steps)
            e = getattr(e, "env", None)
            if e is None:
                return None
        if (
            e.render_mode is not None
            or e._sutton_barto_reward
            or e.kinematics_integrator != "euler"
        ):
            return None
        return cls(n, [float(getattr(e, name)) for name in _CONSTANTS], time_limit)

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        """Reset copy ``i`` as ``CartPoleEnv.reset(seed=seeds[i])`` does; the float32 observations."""
        from gymnasium.utils import seeding

        if len(seeds) != self.n:
            raise ValueError(f"{len(seeds)} seeds for {self.n} copies")
        for i, s in enumerate(seeds):
            rng, _ = seeding.np_random(int(s))
            self.state[i] = rng.uniform(low=-0.05, high=0.05, size=(4,))
        self.obs[:] = self.state
        self.terminated[:] = False
        return self.obs

    def step(self, actions: np.ndarray, playing: np.ndarray) -> np.ndarray:
        """Step the copies with ``playing[i]`` by ``actions[i]``; the observations (all copies).

        :attr:`terminated` then holds each stepped copy's termination; the others keep
        their state, observation and termination.

        Raises:
            ValueError: an action of a playing copy is not 0 or 1.
        """
        acts = np.asarray(actions, dtype=np.int64)
        bad = _step(self.state, acts, playing, self.constants, self.obs, self.terminated)
        if bad >= 0:
            raise ValueError(f"CartPole's actions are 0 and 1; copy {bad} got {acts[bad]}")
        return self.obs


class CartPoleVector:
    """``n`` CartPole copies as a vector env with same-step autoreset, the env A2C and PPO
    roll out in: bit for bit what :func:`markovrl.deep.collector.make_vector_env` builds
    from Gymnasium's ``SyncVectorEnv`` over ``EpisodeRecorder(CartPoleEnv)`` copies.

    ``reset(seed=[...])`` seeds copy ``i`` from its own seed; an episode that ends restarts
    from the copy's own generator in the same step, its last observation in
    ``info["final_obs"]``. ``envs[i]`` records how copy ``i``'s episode began and its
    actions, as ``EpisodeRecorder`` does (``start``, ``action_array``, ``replay``,
    ``reset``), so a checkpoint of either holds the same episodes under way.
    """

    def __init__(self, env: Any, copies: CartPoleCopies) -> None:
        n = copies.n
        self.copies = copies
        self.num_envs = n
        self.single_observation_space = env.observation_space
        self.single_action_space = env.action_space
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._starts: list[dict[str, Any] | None] = [None] * n
        self._elapsed = np.zeros(n, np.int64)
        self._actions = np.zeros((max(copies.time_limit, 64), n), np.int64)
        self._columns = np.arange(n)
        self._every = np.ones(n, np.bool_)  # (every copy plays: autoreset)
        self.envs = [_CopyRecorder(self, i) for i in range(n)]

    @classmethod
    def twin_of(cls, env: Any, n: int) -> CartPoleVector | None:
        """``n`` copies of ``env`` as a vector env when it is a plain CartPole, else None."""
        copies = CartPoleCopies.twin_of(env, n)
        return None if copies is None else cls(env, copies)

    def reset(
        self, *, seed: Sequence[int] | None = None, options: Any = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options is not None:
            raise ValueError("CartPoleVector takes no reset options")
        for i in range(self.num_envs):
            self._reset_copy(i, None if seed is None else int(seed[i]))
        return self.copies.obs.copy(), {}

    def _reset_copy(self, i: int, seed: int | None) -> None:
        """``CartPoleEnv.reset(seed=seed)`` of copy ``i``, its start recorded."""
        from gymnasium.utils import seeding

        rng = self._rngs[i]
        if seed is not None:
            rng, _ = seeding.np_random(seed)
            self._starts[i] = {"seed": seed}
        else:
            if rng is None:
                rng, _ = seeding.np_random(None)
            self._starts[i] = {"rng": rng.bit_generator.state}
        self._rngs[i] = rng
        self.copies.state[i] = rng.uniform(low=-0.05, high=0.05, size=(4,))
        self.copies.obs[i] = self.copies.state[i]
        self.copies.terminated[i] = False
        self._elapsed[i] = 0

    def _record(self, actions: np.ndarray, playing: np.ndarray | None = None) -> None:
        """Step the copies with ``playing`` (None: all) by ``actions``, the actions recorded."""
        if not self.copies.time_limit and self._elapsed.max() >= self._actions.shape[0]:
            # no time limit: grow the history (a limit bounds it from the start)
            grown = np.zeros((2 * self._actions.shape[0], self.num_envs), np.int64)
            grown[: self._actions.shape[0]] = self._actions
            self._actions = grown
        if playing is None:
            self._actions[self._elapsed, self._columns] = actions
            self.copies.step(actions, self._every)
            self._elapsed += 1
            return
        cols = self._columns[playing]
        self._actions[self._elapsed[cols], cols] = actions[cols]
        self.copies.step(actions, playing)
        self._elapsed[cols] += 1

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        acts = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        self._record(acts)
        obs = self.copies.obs.copy()
        terminated = self.copies.terminated.copy()
        limit = self.copies.time_limit
        truncated = self._elapsed >= limit if limit else np.zeros(self.num_envs, np.bool_)
        info: dict[str, Any] = {}
        done = terminated | truncated
        if done.any():
            info = {"final_obs": obs.copy(), "_final_obs": done}
            for i in np.flatnonzero(done):
                self._reset_copy(int(i), None)
                obs[i] = self.copies.obs[i]
        return obs, np.ones(self.num_envs, np.float64), terminated, truncated, info

    def close(self) -> None:
        """Nothing to release (no window, no process)."""


class _CopyRecorder:
    """Copy ``i`` of a :class:`CartPoleVector` as an ``EpisodeRecorder`` is seen."""

    def __init__(self, vector: CartPoleVector, i: int) -> None:
        self._vector = vector
        self._i = i

    @property
    def start(self) -> dict[str, Any] | None:
        return self._vector._starts[self._i]

    def action_array(self) -> np.ndarray:
        """The episode's actions, shaped ``(steps,)``."""
        v, i = self._vector, self._i
        return v._actions[: v._elapsed[i], i].copy()

    def reset(self) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode from the copy's own generator."""
        self._vector._reset_copy(self._i, None)
        return self._vector.copies.obs[self._i].copy(), {}

    def replay(self, start: dict[str, Any], actions: np.ndarray) -> tuple[np.ndarray, float]:
        """Begin the episode ``start`` again and take ``actions``: ``(last obs, summed reward)``."""
        v, i = self._vector, self._i
        if "seed" in start:
            v._reset_copy(i, int(start["seed"]))
        else:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = start["rng"]
            v._rngs[i] = rng
            v._reset_copy(i, None)
        only = np.zeros(v.num_envs, np.bool_)
        only[i] = True
        acts = np.zeros(v.num_envs, np.int64)
        for a in np.asarray(actions, np.int64):
            acts[i] = a
            v._record(acts, only)
        return v.copies.obs[i].copy(), float(len(actions))
