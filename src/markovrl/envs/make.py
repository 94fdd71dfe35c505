"""Make any environment by id, markovrl's own, Gymnasium's or ALE's, with clear errors.

``make_env("markovrl/GridMaze-v0")``, ``make_env("FrozenLake-v1", is_slippery=True)`` and
``make_env("ALE/Breakout-v5")`` all work after ``import markovrl``: the ALE namespace is
registered from ale-py on first use, so "Namespace ALE not found" never reaches a user.
An unknown id or bad keyword becomes a :class:`~markovrl.errors.ConfigError` naming it.

Env ids are registry names only. Gymnasium would also take ``module:Name`` and import
``module`` first; an id read from a file (a sweep, a config, a run folder's config.toml)
must never run code, so :func:`check_env_id` refuses every such id, wherever it comes
from. A user who wants a third-party package's environments imports it on purpose with
:func:`import_env_package` (the command line's ``--env-package PKG``), after which its
names are in the registry like any other.
"""

from __future__ import annotations

import copy
import difflib
import importlib
import json
import re
from collections.abc import Sequence
from typing import Any

from markovrl.errors import ConfigError

__all__ = [
    "check_env_id",
    "copy_env",
    "env_packages",
    "import_env_package",
    "make_env",
    "parse_env_kwargs",
    "register_ale",
    "use_env_packages",
]

_ENV_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_./-]{0,199}")
_PACKAGE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_IMPORTED: list[str] = []  # the packages named with --env-package, in order


def check_env_id(env_id: Any, where: str = "env id") -> str:
    """``env_id`` if it is a plain registry name; a ConfigError for ``module:Name`` or junk."""
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError(f"{where} must be a non-empty string; got {env_id!r:.80}")
    if ":" in env_id:
        module = env_id.split(":", 1)[0]
        raise ConfigError(
            f"{where} {env_id!r:.80} names a Python module to import; markovrl makes only "
            "registered environments (Gymnasium's, ale-py's, markovrl's). For a third-party "
            f"package's environments name the package on the command line: "
            f"--env-package {module or 'PKG'}"
        )
    if not _ENV_ID.fullmatch(env_id):
        raise ConfigError(f"{where} {env_id!r:.80} is not an environment id such as CartPole-v1")
    return env_id


def import_env_package(name: str) -> None:
    """Import ``name`` so that the environments it registers can be made (``--env-package``).

    Only the command line calls this, with a name the user typed: a file never chooses
    what is imported.
    """
    if not _PACKAGE.fullmatch(name):
        raise ConfigError(f"--env-package must be a Python package name; got {name!r:.80}")
    try:
        importlib.import_module(name)
    except ImportError as exc:
        raise ConfigError(f"--env-package {name}: cannot import it ({exc})") from None
    if name not in _IMPORTED:
        _IMPORTED.append(name)


def use_env_packages(names: Sequence[str]) -> None:
    """Import exactly the packages one command line named; a sweep's workers get these alone."""
    _IMPORTED.clear()
    for name in names:
        import_env_package(name)


def env_packages() -> list[str]:
    """The packages imported with :func:`import_env_package` (a sweep's workers import them too)."""
    return list(_IMPORTED)


def register_ale() -> None:
    """Register ale-py's ``ALE/...`` environments with Gymnasium (needs the ``atari`` extra)."""
    try:
        import ale_py
    except ImportError:
        raise ConfigError(
            "Atari environments need the atari extra: pip install 'markovrl[atari]'"
        ) from None
    import gymnasium

    # The emulator's banner would otherwise precede every message, errors included.
    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
    gymnasium.register_envs(ale_py)


def _as_json_hint(text: str) -> str:
    """For ``map_name=8x8,is_slippery=false``: the JSON object it means, to write instead."""
    pairs = [p.partition("=") for p in text.split(",")]
    if len(text) > 200 or not all(k.strip().isidentifier() and eq for k, eq, _ in pairs):
        return ""
    obj: dict[str, Any] = {}
    for key, _, value in pairs:
        try:
            obj[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            obj[key.strip()] = value.strip()
    return f"; write it as JSON: --env-kwargs '{json.dumps(obj)}'"


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """Parse ``--env-kwargs '{"size": 10}'``; refuse anything but a JSON object."""
    if text is None or text == "":
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"--env-kwargs is not valid JSON ({exc.msg}): {text!r:.80}{_as_json_hint(text)}"
        ) from None
    except RecursionError:
        raise ConfigError("--env-kwargs is nested too deeply") from None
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

    check_env_id(env_id)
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
    except (KeyError, IndexError) as exc:  # e.g. FrozenLake's map_name="9x9"
        raise ConfigError(f"bad keyword value for {env_id} ({', '.join(kwargs)}): {exc}") from None


def copy_env(env: Any) -> Any:
    """Another copy of ``env`` to step or evaluate in.

    Made again from the env's registered spec, with the wrappers the spec records; where
    Gymnasium cannot remake one of them from it (a wrapper that does not record its
    constructor's arguments, such as a ``gymnasium.Wrapper`` subclass of the user's own), a
    deep copy of ``env`` itself, so that every copy returns what ``env`` returns.

    Raises:
        ConfigError: ``env`` has no spec, or it holds such a wrapper and cannot be copied.
    """
    import gymnasium

    spec = getattr(env, "spec", None)
    if spec is None:
        raise ConfigError(
            "n_envs > 1 and periodic evaluation need an env made from a registered id"
        )
    fixed = [w.name for w in spec.additional_wrappers if w.kwargs is None]
    if not fixed:
        return gymnasium.make(spec)
    try:
        return copy.deepcopy(env)
    except Exception as exc:  # an env holding a handle that cannot be copied
        raise ConfigError(
            f"cannot make another copy of this env: gymnasium cannot remake its wrapper "
            f"{', '.join(fixed)} from the env's spec (it does not record its arguments with "
            f"gymnasium.utils.RecordConstructorArgs) and copying the env failed ({exc}); "
            "use n_envs=1, or build the wrapper on RecordConstructorArgs"
        ) from exc
