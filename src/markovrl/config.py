"""Configs: frozen dataclasses, loaded from TOML presets, files, ``--set`` and derived CLI flags.

Every agent has one frozen config dataclass. Its fields (with a ``help`` string in the
field metadata) are the single source of the agent's hyperparameters: the command line
derives its flags from them (:func:`add_config_arguments`), TOML files and the presets
shipped in ``markovrl/presets/`` fill them by name (:func:`config_from_mapping`), and
``--set key=value`` overrides them (:func:`parse_set`). Unknown keys are refused with
the closest known names; values are converted to the field's type or refused with the
key named (integers exact and within int64, seeds within [0, 2**32 - 1], floats finite,
so no file or ``--set`` value can ask for a billion-digit number). A config built in Python is
typed the same way (:func:`check_types`, the first step of every config's ``__post_init__``),
after which each dataclass validates its own ranges.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import json
import math
import numbers
import os
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from markovrl.errors import ConfigError

T = TypeVar("T")

SEED_MAX = 2**32 - 1  # NumPy's and JAX's seeds are unsigned 32-bit integers
INT_MAX = 2**63 - 1  # every integer setting fits a signed 64-bit integer
MAX_ENVS = 1024  # environment copies a learner steps: each is a Python object of its own
MAX_TOML_BYTES = 16 * 2**20  # a config or sweep file is a few hundred bytes

__all__ = [
    "INT_MAX",
    "MAX_ENVS",
    "MAX_TOML_BYTES",
    "SEED_MAX",
    "add_config_arguments",
    "as_integer",
    "check_types",
    "config_from_args",
    "config_from_mapping",
    "config_to_dict",
    "known_presets",
    "load_preset",
    "load_toml",
    "parse_set",
    "show_value",
]


_FIELD_TYPES: dict[type, dict[str, Any]] = {}


def _field_types(cls: type) -> dict[str, Any]:
    """The type hint of each ``__init__`` field of the dataclass ``cls`` (read once a class)."""
    if cls not in _FIELD_TYPES:
        hints = typing.get_type_hints(cls)
        _FIELD_TYPES[cls] = {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}
    return _FIELD_TYPES[cls]


def _unknown_key(key: str, known: Iterable[str], where: str) -> ConfigError:
    known = sorted(known)
    close = difflib.get_close_matches(key, known, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else f"; known keys: {', '.join(known)}"
    return ConfigError(f"unknown config key {key!r} in {where}{hint}")


def _convert(key: str, value: Any, tp: Any) -> Any:
    """Convert ``value`` (from TOML, JSON or a command-line string) to the field type ``tp``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        is_none = value is None or (isinstance(value, str) and value.lower() in ("none", "null"))
        if is_none and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(key, value, a)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: cannot take {value!r}")
    if origin is typing.Literal:
        allowed = list(args)
        if value in allowed:
            return value
        raise ConfigError(
            f"{key} must be one of {', '.join(map(repr, allowed))}; got {show_value(value)}"
        )
    if origin in (tuple, list):
        seq = value
        if isinstance(value, str):
            text = value.strip()
            try:
                seq = json.loads(text if text.startswith("[") else f"[{text}]")
            except (json.JSONDecodeError, RecursionError):
                raise ConfigError(
                    f"{key} must be a list such as [256, 256]; got {value!r}"
                ) from None
        if not isinstance(seq, list | tuple):
            raise ConfigError(
                f"{key} must be a list; got {type(value).__name__} {show_value(value)}"
            )
        inner = args[0] if args else Any
        items = [_convert(key, v, inner) for v in seq]
        return tuple(items) if origin is tuple else items
    if tp is bool:
        if isinstance(value, bool | np.bool_):  # numpy's bool too
            return bool(value)
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "on"):
            return True
        if isinstance(value, str) and value.lower() in ("false", "0", "no", "off"):
            return False
        raise ConfigError(f"{key} must be true or false; got {show_value(value)}")
    if tp is int:
        return as_integer(key, value)
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"{key} must be a number; got {value!r}")
        x: float | None = None
        if isinstance(value, numbers.Real):  # numpy's numbers too
            try:
                x = float(value)
            except OverflowError:
                x = math.inf
        elif isinstance(value, str):
            with contextlib.suppress(ValueError):
                x = float(value.strip().replace("_", ""))
        if x is None:
            raise ConfigError(f"{key} must be a number; got {show_value(value)}")
        if not math.isfinite(x):
            raise ConfigError(f"{key} must be a finite number; got {show_value(value)}")
        return x
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key} must be a string; got {show_value(value)}")
    return value


def show_value(value: Any) -> str:
    """``repr(value)`` cut to a readable length (a huge integer is described, not printed)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of {value.bit_length()} bits"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def as_integer(key: str, value: Any) -> int:
    """An integer field's value: exact, within int64 (a seed within [0, 2**32 - 1])."""
    n: int | None = None
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        n = int(value)  # numpy's integers too
    elif isinstance(value, float) and value.is_integer() and abs(value) <= 2**53:
        n = int(value)
    elif isinstance(value, str) and len(value) <= 100:
        text = value.strip().replace("_", "")
        try:
            n = int(text)
        except ValueError:
            try:
                f = float(text)
            except ValueError:
                pass
            else:
                if f.is_integer() and abs(f) <= 2**53:
                    n = int(f)
    if n is None:
        raise ConfigError(f"{key} must be an integer; got {show_value(value)}")
    lo, hi = (0, SEED_MAX) if key == "seed" else (-INT_MAX - 1, INT_MAX)
    if not lo <= n <= hi:
        raise ConfigError(f"{key} must be an integer in [{lo}, {hi}]; got {show_value(n)}")
    return n


def described(text: str) -> dict[str, str]:
    """A config field's metadata giving its help string: ``field(default=..., metadata=described(...))``."""
    return {"help": text}


def check_types(cfg: Any) -> None:
    """Convert every field of the config dataclass ``cfg`` to its type as a file's value
    would be, or refuse it by name: a config built in Python (``DQNConfig(learning_rate="x")``,
    ``n_envs=2.5``) gets the same one-line error as a TOML file or ``--set``, before its
    ``__post_init__`` compares a value with a bound. Each config's ``__post_init__`` calls it."""
    for key, tp in _field_types(type(cfg)).items():
        value = getattr(cfg, key)
        new = _convert(key, value, tp)
        if new is not value:
            object.__setattr__(cfg, key, new)  # a frozen dataclass, still being built


def config_from_mapping(cls: type[T], data: Mapping[str, Any], where: str = "config") -> T:
    """Build ``cls`` from a mapping, refusing unknown keys and ill-typed values by name."""
    types_ = _field_types(cls)
    kwargs: dict[str, Any] = {}
    for raw_key, value in data.items():
        key = raw_key.replace("-", "_")
        if key not in types_:
            raise _unknown_key(raw_key, types_, where)
        try:
            kwargs[key] = _convert(key, value, types_[key])
        except ConfigError as exc:  # the value's error, said where it was read
            raise ConfigError(f"{where}: {exc}") from None
    try:
        return cls(**kwargs)
    except (TypeError, OverflowError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except ConfigError as exc:  # a range or a combination refused, said where it was read
        raise type(exc)(f"{where}: {exc}") from None


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """The config's fields as plain data (tuples become lists), for TOML and JSON."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def load_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a TOML file; every way it can fail is a ConfigError naming the file."""
    p = Path(path)
    try:
        if p.is_dir():
            raise ConfigError(f"config file {p} is a directory, not a TOML file")
        if p.exists() and p.stat().st_size > MAX_TOML_BYTES:
            raise ConfigError(f"config file {p} is over {MAX_TOML_BYTES >> 20} MiB")
        text = p.read_text(encoding="utf-8-sig")
        return tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"config file {p} cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"config file {p} is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p} is not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"config file {p} is nested too deeply") from None


def known_presets() -> list[str]:
    """Names of the presets shipped in ``markovrl/presets/`` (file stems)."""
    root = resources.files("markovrl") / "presets"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_preset(algo: str, name: str) -> dict[str, Any]:
    """The ``[agent]`` table of preset ``name`` for ``algo`` (and its ``[run]`` table, if any).

    A preset file ``presets/<name>.toml`` holds one table per algorithm, e.g.
    ``[dqn]`` and ``[ppo]``, plus an optional ``[env]`` table with ``id`` and ``kwargs``.
    The budget comes from the ``[run]`` table, overridden key by key by the algorithm's
    own ``[<algo>.run]`` table (e.g. ``[ppo.run] steps = 100_000``).
    """
    names = known_presets()
    if name not in names:
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.4)
        hint = f"did you mean {', '.join(close)}? " if close else ""
        raise ConfigError(f"unknown preset {name!r}; {hint}known presets: {', '.join(names)}")
    text = (resources.files("markovrl") / "presets" / f"{name}.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    if algo not in data:
        have = [k for k in data if k not in ("env", "run")]
        raise ConfigError(f"preset {name!r} has no settings for {algo}; it has: {', '.join(have)}")
    out = dict(data[algo])
    if "env" in data:
        out["__env__"] = dict(data["env"])
    run = dict(data.get("run", {}))
    if isinstance(out.get("run"), dict):  # an algorithm's own budget, [<algo>.run]
        run.update(out.pop("run"))
    if run:
        out["__run__"] = run
    return out


def parse_set(items: Iterable[str]) -> dict[str, str]:
    """Parse ``--set key=value`` items; a malformed one is refused with the item shown."""
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value; got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"--set expects key=value; got {item!r}")
        out[key] = value.strip()
    return out


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_config_arguments(
    parser: argparse.ArgumentParser, cls: type, skip: Iterable[str] = ()
) -> None:
    """Add one ``--field-name`` flag per config field (default: unset, so files and presets win)."""
    skip = set(skip)
    group = parser.add_argument_group(f"{cls.__name__} fields")
    for f in dataclasses.fields(cls):
        if not f.init or f.name in skip:
            continue
        help_text = f.metadata.get("help", "")
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        group.add_argument(
            _flag(f.name),
            dest=f"cfg__{f.name}",
            default=None,
            metavar="V",
            help=f"{help_text} (default: {default})".replace("%", "%%"),
        )


def config_from_args(
    cls: type[T],
    args: argparse.Namespace,
    base: Mapping[str, Any] | None = None,
    where: str = "command line",
) -> T:
    """Merge, in rising priority: ``base`` (preset and config file), ``--set``, then flags."""
    merged: dict[str, Any] = dict(base or {})
    for k, v in parse_set(getattr(args, "set", None) or []).items():
        merged[k.replace("-", "_")] = v
    for k, v in vars(args).items():
        if k.startswith("cfg__") and v is not None:
            merged[k[5:]] = v
    return config_from_mapping(cls, merged, where=where)
