"""Make any environment by id, markovrl's own, Gymnasium's or ALE's, with clear errors.

``make_env("markovrl/GridMaze-v0")``, ``make_env("FrozenLake-v1", is_slippery=True)`` and
``make_env("ALE/Breakout-v5")`` all work after ``import markovrl``: the ALE namespace is
registered from ale-py on first use, so "Namespace ALE not found" never reaches a user.
An unknown id or bad keyword becomes a :class:`~markovrl.errors.ConfigError` naming it.
"""

from __future__ import annotations

import difflib
import json
from typing import Any

from markovrl.errors import ConfigError

__all__ = ["make_env", "parse_env_kwargs", "register_ale"]


def register_ale() -> None:
    """Register ale-py's ``ALE/...`` environments with Gymnasium (needs the ``atari`` extra)."""
    try:
        import ale_py
    except ImportError:
        raise ConfigError(
            "Atari environments need the atari extra: pip install 'markovrl[atari]'"
        ) from None
    import gymnasium

    gymnasium.register_envs(ale_py)


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """Parse ``--env-kwargs '{"size": 10}'``; refuse anything but a JSON object."""
    if text is None or text == "":
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--env-kwargs is not valid JSON ({exc.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise ConfigError(
            f"--env-kwargs must be a JSON object such as '{{\"size\": 10}}'; got {text!r}"
        )
    return value


def make_env(env_id: str, render_mode: str | None = None, **kwargs: Any) -> Any:
    """``gymnasium.make(env_id, **kwargs)`` with markovrl's registration and errors."""
    import gymnasium
    from gymnasium import error as gym_error

    import markovrl  # noqa: F401  (registers markovrl/...)

    if env_id.startswith("ALE/"):
        register_ale()
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        return gymnasium.make(env_id, **kwargs)
    except (
        gym_error.NameNotFound,
        gym_error.NamespaceNotFound,
        gym_error.VersionNotFound,
        gym_error.DeprecatedEnv,
        gym_error.UnregisteredEnv,
        gym_error.Error,
    ) as exc:
        known = list(gymnasium.registry.keys())
        close = difflib.get_close_matches(env_id, known, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ConfigError(f"unknown environment {env_id!r} ({exc}){hint}") from None
    except TypeError as exc:
        raise ConfigError(f"bad keyword for {env_id}: {exc}") from None
