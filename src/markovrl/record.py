"""Record one greedy episode of any agent as a GIF or an MP4 (``markovrl eval RUN --record FILE``).

The agent plays its greedy policy, ``pi(s) = argmax_a Q(s, a)`` of text section 4 (or an
actor-critic's mode): the recorder calls only ``agent.act(obs, explore=False)``, so every
learner that follows :class:`markovrl.agent.Agent` can be watched. The episode is played
in a fresh copy of the run's environment made with ``render_mode="rgb_array"`` (for an
Atari game, the evaluation protocol's whole-game wrappers of :mod:`markovrl.deep.atari`);
one frame is kept per step plus the starting one, so a file holds ``length + 1`` frames.
:func:`prepare_recording` does every check that can fail (the file's suffix, whether the
environment renders and its renderer is installed) before any evaluation work is done.
GIFs are written with Pillow, MP4s through imageio's ffmpeg plugin (the ``record`` extra).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.errors import ConfigError

__all__ = ["SUFFIXES", "Recording", "prepare_recording", "record_episode"]

SUFFIXES = (".gif", ".mp4")
"""The file types :func:`record_episode` writes."""

_EXTRA = "pip install 'markovrl[record]'"


@dataclass(frozen=True)
class Recording:
    """What :func:`record_episode` wrote: the file, the episode's return and length."""

    path: Path
    episode_return: float
    length: int
    frames: int  # length + 1: the start state's frame and one after each step
    # (a GIF shows identical consecutive frames as one, for as long as they last)
    fps: int


def _check_suffix(path: str | os.PathLike[str]) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ConfigError(
            f"cannot record to {os.fspath(path)!r}: the file must end in "
            f"{' or '.join(SUFFIXES)} (got {suffix or 'no suffix'!r})"
        )
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ConfigError(f"recording an .mp4 needs imageio-ffmpeg: {_EXTRA}") from None
    try:
        import imageio  # noqa: F401
    except ImportError:
        raise ConfigError(f"recording needs imageio: {_EXTRA}") from None
    return suffix


def _render_env(env_id: str, env_kwargs: Mapping[str, Any]) -> Any:
    """A fresh copy of the environment that renders RGB frames (one frame rendered to check)."""
    from gymnasium.error import DependencyNotInstalled

    from markovrl.envs.make import make_env

    kwargs = dict(env_kwargs)
    # pygame (classic control) draws off screen: no display, no greeting on stdout
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        from markovrl.deep.atari import is_atari
    except ImportError:  # no deep extra: no Atari agents either
        atari = False
    else:
        atari = is_atari(env_id)
    try:
        if atari:
            from markovrl.deep.atari import make_atari

            env = make_atari(env_id, training=False, render_mode="rgb_array", **kwargs)
        else:
            env = make_env(env_id, render_mode="rgb_array", **kwargs)
    except DependencyNotInstalled as exc:
        raise ConfigError(f"{env_id} cannot render here ({_first_line(exc)}): {_EXTRA}") from None
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"{env_id} cannot render RGB frames: {_first_line(exc)}") from None
    modes = env.metadata.get("render_modes", [])
    if "rgb_array" not in modes:
        env.close()
        raise ConfigError(
            f"{env_id} cannot render RGB frames (its render modes: {', '.join(modes) or 'none'})"
        )
    try:
        env.reset(seed=0)
        frame = env.render()
    except DependencyNotInstalled as exc:
        env.close()
        raise ConfigError(f"{env_id} cannot render here ({_first_line(exc)}): {_EXTRA}") from None
    if not (isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] in (3, 4)):
        env.close()
        raise ConfigError(f"{env_id} did not render an RGB frame (got {type(frame).__name__})")
    return env


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def prepare_recording(
    path: str | os.PathLike[str], env_id: str, env_kwargs: Mapping[str, Any] | None = None
) -> Any:
    """Check that ``path`` can be written and ``env_id`` renders; return the render env.

    Raises :class:`~markovrl.errors.ConfigError` naming the file or the environment: an
    unsupported suffix, an environment without ``rgb_array`` rendering, or a renderer whose
    dependency (pygame for Gymnasium's classic control, imageio-ffmpeg for MP4) is missing.
    """
    _check_suffix(path)
    from markovrl.checkpoint import check_outside_checkpoints

    check_outside_checkpoints(Path(path).parent, f"the recording {path}")
    return _render_env(env_id, env_kwargs or {})


def _even(frame: np.ndarray, block: int) -> np.ndarray:
    """Pad a frame with its edge to multiples of ``block`` pixels (what H.264 encoders need)."""
    h, w = frame.shape[:2]
    ph, pw = (-h) % block, (-w) % block
    if ph == 0 and pw == 0:
        return frame
    return np.pad(frame, ((0, ph), (0, pw), (0, 0)), mode="edge")


def record_episode(
    agent: Any,
    env: Any,
    path: str | os.PathLike[str],
    seed: int = 0,
    fps: int | None = None,
    max_steps: int = 27_000,
) -> Recording:
    """Play one greedy episode of ``agent`` in ``env`` (from :func:`prepare_recording`) into ``path``.

    The episode starts from ``env.reset(seed=seed)``; each action is
    ``agent.act(obs, explore=False)``. ``fps`` defaults to the environment's
    ``render_fps`` (30 when it names none). The episode stops at termination, truncation or
    ``max_steps``.
    """
    from imageio import v2

    imageio: Any = v2  # (its stubs type the writers too narrowly)
    suffix = _check_suffix(path)
    fps = int(fps or env.metadata.get("render_fps") or 30)
    obs, _ = env.reset(seed=seed)
    frames: list[np.ndarray] = [np.asarray(env.render())[..., :3]]
    total, n, done = 0.0, 0, False
    while not done and n < max_steps:
        obs, r, terminated, truncated, _ = env.step(agent.act(obs, explore=False))
        frames.append(np.asarray(env.render())[..., :3])
        total += float(r)
        n += 1
        done = bool(terminated or truncated)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        imageio.mimsave(out, frames, duration=1000 / fps, loop=0)
    else:
        with warnings.catch_warnings():
            # imageio-ffmpeg starts ffmpeg with fork+exec, which is safe under JAX's threads
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
            with imageio.get_writer(out, fps=fps, codec="libx264", macro_block_size=1) as writer:
                for frame in frames:
                    writer.append_data(_even(np.ascontiguousarray(frame, dtype=np.uint8), 2))
    return Recording(out, total, n, len(frames), fps)
