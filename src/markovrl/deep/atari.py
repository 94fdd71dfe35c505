"""Atari from pixels for text section 5: the Nature DQN preprocessing of Mnih et al. (2015).

The text's hardest example learns Breakout from 210 x 160 x 3 frames. :func:`make_atari`
builds the environment the Nature paper's agent saw: up to 30 no-op starts, the action
repeated for 4 frames with the pixel-wise max over the last two (it removes the flicker
of sprites drawn every other frame), the screen converted to 84 x 84 grayscale, the last
4 frames stacked (channels last, ``(84, 84, 4)`` uint8, the layout
:class:`~markovrl.deep.networks.NatureCNN` expects), FIRE pressed after every reset in
games that need it, and, for training only, an episode ending at each life lost and
rewards clipped to [-1, 1]. Gymnasium's ``AtariPreprocessing`` (on an env made with
``frameskip=1``), ``ClipReward`` and ``FrameStackObservation`` do their parts; markovrl
adds :class:`EpisodicLife` (Gymnasium's ``terminal_on_life_loss`` restarts the whole game
at a life lost, so an agent would never play its second life), :class:`FireReset` and
:class:`ChannelsLast`.

Protocol, so that a score means something: sticky actions are ON. ``ALE/...-v5``
repeats the previous action with probability 0.25 (``repeat_action_probability``), the
setting Machado et al. (2018) recommend for evaluating agents; the Nature paper, and
CleanRL's and SB3's ``NoFrameskip-v4`` defaults, ran a deterministic emulator
(probability 0). Pass ``repeat_action_probability=0.0`` to reproduce those; scores under
the two protocols are not comparable. Evaluation (:func:`make_atari` with
``training=False``) plays whole games (all lives, unclipped rewards, at most 108,000
frames) with the same no-op starts; agents act epsilon-greedily with epsilon 0.05 there
(:data:`EVAL_EPSILON`), as in the Nature paper.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from markovrl.envs.make import make_env
from markovrl.errors import ConfigError

__all__ = [
    "EVAL_EPSILON",
    "AtariSetup",
    "ChannelsLast",
    "EpisodicLife",
    "FireReset",
    "atari_kwargs",
    "atari_setup",
    "is_atari",
    "make_atari",
    "record_episode",
    "render_env",
]

EVAL_EPSILON = 0.05
"""The Nature paper's evaluation epsilon (Mnih et al. 2015, Methods)."""

STACK = 4
SCREEN = 84


def is_atari(env_or_id: Any) -> bool:
    """Whether ``env_or_id`` is an ALE game (an id ``"ALE/..."`` or an env built on ale-py)."""
    if isinstance(env_or_id, str):
        return env_or_id.startswith("ALE/") or env_or_id.endswith("NoFrameskip-v4")
    spec = getattr(env_or_id, "spec", None)
    if spec is not None and isinstance(spec.id, str) and spec.id.startswith("ALE/"):
        return True
    return hasattr(getattr(env_or_id, "unwrapped", None), "ale")


def atari_kwargs(env: Any) -> tuple[str, dict[str, Any]]:
    """The id and make-keywords of an ALE env (to rebuild it with other wrappers)."""
    spec = getattr(env, "spec", None)
    if spec is None or not isinstance(spec.id, str):
        raise ConfigError("cannot rebuild this Atari environment: it has no registered spec")
    kwargs = {
        k: v
        for k, v in dict(spec.kwargs).items()
        if k not in ("game", "obs_type", "frameskip", "render_mode")
    }
    # keep only what the user can set; `game` and `obs_type` come from the id
    return spec.id, kwargs


class EpisodicLife(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """End the episode when a life is lost, restart the game only when it is over.

    Training only (Mnih et al. 2015). After a lost life, :meth:`reset` takes one no-op
    step instead of restarting, so the agent plays all its lives; ``info["game_over"]``
    says whether an end was the real end of the game.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)  # gymnasium.make(env.spec) rebuilds it
        gym.Wrapper.__init__(self, env)
        self._lives = 0
        self._game_over = True

    def _ale_lives(self) -> int:
        return int(self.env.unwrapped.ale.lives())  # type: ignore[attr-defined]

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._game_over = bool(terminated or truncated)
        lives = self._ale_lives()
        if 0 < lives < self._lives:
            terminated = True
        self._lives = lives
        info["game_over"] = self._game_over
        return obs, reward, terminated, truncated, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if self._game_over or seed is not None:
            obs, info = self.env.reset(seed=seed, options=options)
        else:
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset(options=options)
        self._game_over = False
        self._lives = self._ale_lives()
        return obs, info


class FireReset(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Press FIRE after each reset (Breakout and others wait for it to launch the ball)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        meanings = env.unwrapped.get_action_meanings()  # type: ignore[attr-defined]
        if len(meanings) < 2 or meanings[1] != "FIRE":
            raise ConfigError(f"FireReset needs action 1 to be FIRE; actions are {meanings}")

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self.env.reset(seed=seed, options=options)
        obs, _, terminated, truncated, info = self.env.step(1)
        if terminated or truncated:
            obs, info = self.env.reset(options=options)
        return obs, info


class ChannelsLast(gym.ObservationWrapper[Any, Any, Any], gym.utils.RecordConstructorArgs):
    """``(frames, H, W)`` stacks from ``FrameStackObservation`` as ``(H, W, frames)``."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        assert isinstance(space, gym.spaces.Box)
        shape = space.shape
        self.observation_space = gym.spaces.Box(
            low=0, high=255, shape=(*shape[1:], shape[0]), dtype=np.uint8
        )

    def observation(self, observation: Any) -> Any:
        return np.ascontiguousarray(np.moveaxis(np.asarray(observation), 0, -1))


def make_atari(
    env_id: str = "ALE/Breakout-v5",
    *,
    training: bool = True,
    noop_max: int = 30,
    frame_skip: int = 4,
    stack: int = STACK,
    screen_size: int = SCREEN,
    terminal_on_life_loss: bool | None = None,
    clip_rewards: bool | None = None,
    fire_reset: bool | None = None,
    render_mode: str | None = None,
    **kwargs: Any,
) -> gym.Env[Any, Any]:
    """An ALE game with the Nature preprocessing; observations ``(84, 84, 4)`` uint8.

    Args:
        env_id: an ``ALE/...-v5`` id (``NoFrameskip-v4`` ids work too).
        training: life loss ends an episode and rewards are clipped (the training
            protocol); ``False`` gives whole games with raw scores (the evaluation one).
        noop_max: up to this many no-op actions after a reset (a random number, 1 to it).
        frame_skip: agent steps repeat the action this many frames (max over the last two).
        stack: frames stacked in each observation; the first observation of an episode
            repeats its frame (Gymnasium's ``padding_type="reset"``).
        terminal_on_life_loss, clip_rewards: override what ``training`` implies.
        fire_reset: press FIRE after reset (default: when the game's action 1 is FIRE).
        render_mode: ``"rgb_array"`` to render frames (for GIFs).
        kwargs: passed to the ALE env, e.g. ``repeat_action_probability=0.0`` (sticky
            actions are on by default in v5; see the module docstring).
    """
    from gymnasium.wrappers import AtariPreprocessing, ClipReward, FrameStackObservation

    if frame_skip < 1 or stack < 1 or noop_max < 0:
        raise ConfigError(
            f"frame_skip and stack must be >= 1 and noop_max >= 0; "
            f"got {frame_skip}, {stack}, {noop_max}"
        )
    kwargs = {k: v for k, v in kwargs.items() if k != "frameskip"}
    env: gym.Env[Any, Any] = make_env(env_id, render_mode=render_mode, frameskip=1, **kwargs)
    env = AtariPreprocessing(env, noop_max=noop_max, frame_skip=frame_skip, screen_size=screen_size)
    if training if terminal_on_life_loss is None else terminal_on_life_loss:
        env = EpisodicLife(env)
    meanings = env.unwrapped.get_action_meanings()  # type: ignore[attr-defined]
    fire = (len(meanings) > 1 and meanings[1] == "FIRE") if fire_reset is None else fire_reset
    if fire:
        env = FireReset(env)
    if training if clip_rewards is None else clip_rewards:
        env = ClipReward(env, -1.0, 1.0)
    env = FrameStackObservation(env, stack, padding_type="reset")
    return ChannelsLast(env)


def record_episode(
    env: Any,
    act: Any,
    path: str,
    seed: int = 0,
    epsilon: float = 0.0,
    fps: int = 15,
    max_steps: int = 27_000,
) -> dict[str, Any]:
    """Play one episode of ``act`` in ``env`` (made with ``render_mode="rgb_array"``) into a GIF.

    Works for any environment that renders RGB frames: Atari games (one frame per agent
    step, 15 frames per second is real time at frame skip 4) and classic control alike.
    With ``epsilon > 0`` the action is random with that probability (the Nature protocol
    uses 0.05). Returns the episode's return, length and the file written.
    """
    import imageio.v2 as imageio

    if getattr(env, "render_mode", None) != "rgb_array":
        raise ConfigError("record_episode needs an env made with render_mode='rgb_array'")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    frames: list[Any] = [np.asarray(env.render())]
    total, n, done = 0.0, 0, False
    while not done and n < max_steps:
        if epsilon > 0.0 and rng.random() < epsilon:
            action = int(rng.integers(env.action_space.n))
        else:
            action = act(obs)
        obs, r, terminated, truncated, _ = env.step(action)
        frames.append(np.asarray(env.render()))
        total += float(r)
        n += 1
        done = bool(terminated or truncated)
    imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    return {"path": str(path), "return": total, "length": n, "frames": len(frames)}


def _is_raw_screen(env: Any) -> bool:
    shape = getattr(env.observation_space, "shape", None)
    return shape is not None and tuple(shape[:2]) == (210, 160)


@dataclass(frozen=True)
class AtariSetup:
    """The environments an agent trains and evaluates on when it is given an ALE game."""

    env_id: str
    kwargs: dict[str, Any]
    envs: list[Any]  # training envs (life-loss episodes, clipped rewards)

    def make_eval(self, render_mode: str | None = None) -> Any:
        """Whole games, raw scores, the same no-op starts (the evaluation protocol)."""
        return make_atari(self.env_id, training=False, render_mode=render_mode, **self.kwargs)


def atari_setup(env: Any, mode: str = "auto", n_envs: int = 1) -> AtariSetup | None:
    """Rebuild a raw ALE env (210x160 screens) with the Nature preprocessing, or ``None``.

    ``mode`` ``"auto"`` preprocesses raw ALE screens and leaves everything else as it is
    (an env already preprocessed, or not a game); ``"on"`` insists; ``"off"`` never does.
    """
    if mode == "off":
        return None
    if mode not in ("auto", "on"):
        raise ConfigError(f"atari must be auto, on or off; got {mode!r}")
    if not (is_atari(env) and _is_raw_screen(env)):
        if mode == "on" and not is_atari(env):
            raise ConfigError("atari='on' needs an ALE game such as ALE/Breakout-v5")
        return None
    env_id, kwargs = atari_kwargs(env)
    envs = [make_atari(env_id, training=True, **kwargs) for _ in range(n_envs)]
    return AtariSetup(env_id, kwargs, envs)


def render_env(env: Any) -> Any:
    """A fresh copy of a registered env that renders ``rgb_array`` frames."""
    import gymnasium

    spec = getattr(env, "spec", None)
    if spec is None:
        raise ConfigError("recording needs an env made from a registered id")
    return gymnasium.make(spec.id, render_mode="rgb_array", **dict(spec.kwargs))


def greedy_actor(q_greedy: Callable[[np.ndarray], np.ndarray], dtype: Any) -> Callable[[Any], int]:
    """``obs -> int(argmax_a Q(obs, a))`` from a batch greedy function."""

    def act(obs: Any) -> int:
        return int(q_greedy(np.asarray(obs, dtype=dtype)[None])[0])

    return act
