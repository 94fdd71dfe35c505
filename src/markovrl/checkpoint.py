"""Checkpoints: arrays in safetensors, everything else in JSON, written atomically; no pickle.

A checkpoint is a directory holding ``arrays.safetensors`` (every array, named; JAX
parameter trees are flattened to ``"params/Dense_0/kernel"``-style names) and
``state.json`` (config, counters, RNG states, a sequence number, and the SHA-256 and
size of the arrays file). Loading a checkpoint can never execute code: safetensors holds
only tensors and JSON only data. A save goes only to a new path, an empty folder or an
earlier checkpoint (a file, or a folder holding anything else, is refused and left as it
was). It writes a new sibling folder (``.NAME.new-*``), fsyncs its files and the folder,
moves the previous checkpoint aside (``.NAME.old``), renames the new one into place and
fsyncs the parent; ``state.json``, written last, is
the manifest that makes a folder complete. A crash at any instant therefore leaves at
least one complete checkpoint, and :func:`load_checkpoint` falls back to the newest
complete sibling when ``NAME`` itself is missing or incomplete. Stale siblings are
removed by the next save. A truncated or altered arrays file fails its checksum;
:func:`check_arrays` and :func:`check_state` hold a loaded checkpoint against the
learner's own template. Every refusal is a :class:`~markovrl.errors.CheckpointError`
that names the folder and the key.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.config import INT_MAX, show_value
from markovrl.errors import CheckpointError
from markovrl.runs import current_umask, jsonable

ARRAYS = "arrays.safetensors"
STATE = "state.json"
FORMAT = "markovrl-checkpoint-1"

__all__ = [
    "COUNTER",
    "check_arrays",
    "check_replaceable",
    "check_state",
    "config_in",
    "ever_saved",
    "flatten_tree",
    "is_checkpoint_folder",
    "load_checkpoint",
    "restore_rng",
    "save_checkpoint",
    "unflatten_tree",
]

COUNTER = "counter"
"""In a :func:`check_state` schema: an integer in [0, 2**63 - 1] (not a bool)."""


def flatten_tree(tree: Mapping[str, Any], prefix: str = "") -> dict[str, np.ndarray]:
    """Flatten nested mappings of arrays to ``{"a/b/c": array}`` (numpy copies)."""
    out: dict[str, np.ndarray] = {}
    for k, v in tree.items():
        name = f"{prefix}/{k}" if prefix else str(k)
        if "/" in str(k):
            raise CheckpointError(f"array name {k!r} may not contain '/'")
        if isinstance(v, Mapping):
            out.update(flatten_tree(v, name))
        else:
            out[name] = np.asarray(v)
    return out


def unflatten_tree(flat: Mapping[str, np.ndarray], prefix: str = "") -> dict[str, Any]:
    """Inverse of :func:`flatten_tree` for the names under ``prefix``."""
    tree: dict[str, Any] = {}
    start = f"{prefix}/" if prefix else ""
    for name, arr in flat.items():
        if not name.startswith(start):
            continue
        parts = name[len(start) :].split("/")
        node = tree
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = arr
    return tree


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    """Make a folder's entries (new files, renames) durable."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def _siblings(target: Path) -> list[Path]:
    """The new and old folders a save leaves beside ``target`` while it works."""
    parent = target.parent
    if not parent.is_dir():
        return []
    names = (f".{target.name}.new-", f".{target.name}.old")
    return [p for p in parent.iterdir() if p.is_dir() and p.name.startswith(names)]


def ever_saved(target: Path) -> bool:
    """Whether a save to ``target`` ever began: the folder (or a link) is there, or a new
    or old folder that a save cut short left beside it."""
    return target.exists() or target.is_symlink() or bool(_siblings(target))


def _sequence(path: Path) -> int:
    try:
        meta = json.loads((path / STATE).read_text(encoding="utf-8"))
        return int(meta.get("sequence", 0))
    except (OSError, ValueError, TypeError, AttributeError):
        return -1


def is_checkpoint_folder(path: Path) -> bool:
    """Whether ``path`` is a checkpoint folder (it holds a save's two files)."""
    return (path / STATE).is_file() and (path / ARRAYS).is_file()


def checkpoint_holding(path: str | os.PathLike[str]) -> Path | None:
    """The checkpoint folder that ``path`` is, or lies inside (None when neither).

    Nothing but a save may be written there: the folder's next save refuses to replace a
    folder holding anything else (:func:`check_replaceable`), so a figure or a recording
    written into ``checkpoint/`` would leave its run unable to save or resume."""
    p = Path(path).absolute()
    return next((d for d in (p, *p.parents) if is_checkpoint_folder(d)), None)


def check_outside_checkpoints(folder: str | os.PathLike[str], what: str) -> None:
    """Refuse to write ``what`` (a folder, or a file, named as the message should name it)
    into ``folder`` when that is, or lies inside, a checkpoint folder (:func:`checkpoint_holding`).

    Raises:
        CheckpointError: naming ``what`` and the checkpoint.
    """
    inside = checkpoint_holding(folder)
    if inside is not None:
        raise CheckpointError(
            f"{what} would lie inside the checkpoint {inside}, which nothing but a save may "
            "hold (its run could no longer be saved or resumed)"
        )


def check_replaceable(target: Path) -> None:
    """Refuse a save over anything but nothing, an empty folder or a checkpoint: a save
    replaces the folder whole, and a user's file or folder is never removed.

    Raises:
        CheckpointError: ``target`` is a file, a link, or a folder holding anything else.
    """
    if not target.exists() and not target.is_symlink():
        return
    if target.is_symlink() or not target.is_dir():
        what = "a symbolic link" if target.is_symlink() else "a file"
        raise CheckpointError(
            f"{target} is {what}, not a checkpoint folder: save to a new path (a save never "
            "replaces anything but a checkpoint)"
        )
    other = sorted(p.name for p in target.iterdir() if p.name not in (ARRAYS, STATE))
    if other:
        shown = ", ".join(other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
        hint = (
            f"; it is a run folder, whose checkpoint is {target / 'checkpoint'}"
            if (target / "config.toml").is_file()
            else ""
        )
        raise CheckpointError(
            f"{target} holds {shown}, so it is not a checkpoint folder: save to a new path "
            f"(a save never replaces anything but a checkpoint){hint}"
        )


def save_checkpoint(
    directory: str | os.PathLike[str], arrays: Mapping[str, Any], state: Mapping[str, Any]
) -> Path:
    """Write a checkpoint directory; see the module docstring for why a crash cannot lose it."""
    from safetensors.numpy import save_file

    target = Path(directory)
    check_replaceable(target)
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    seq = 1 + max([_sequence(p) for p in [target, *_siblings(target)]] + [0])
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=parent))
    try:
        tmp.chmod(0o777 & ~current_umask())  # mkdtemp makes it 0700
        flat = {k: np.require(np.asarray(v), requirements="C") for k, v in arrays.items()}
        save_file(flat, str(tmp / ARRAYS))
        (tmp / ARRAYS).chmod(0o666 & ~current_umask())  # safetensors writes it 0600
        with open(tmp / ARRAYS, "rb+") as fh:
            os.fsync(fh.fileno())
        meta = {
            "format": FORMAT,
            "sequence": seq,
            "arrays_sha256": _sha256(tmp / ARRAYS),
            "arrays_bytes": (tmp / ARRAYS).stat().st_size,
            "state": jsonable(dict(state)),
        }
        with open(tmp / STATE, "w", encoding="utf-8") as fh:
            json.dump(meta, fh, indent=1)
            fh.flush()
            os.fsync(fh.fileno())
        _fsync_dir(tmp)
        old = parent / f".{target.name}.old"
        if old.exists():
            shutil.rmtree(old)
        if target.exists():
            os.replace(target, old)
            _fsync_dir(parent)
        os.replace(tmp, target)
        _fsync_dir(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for stale in _siblings(target):  # the old one, and any left by a crashed save
        shutil.rmtree(stale, ignore_errors=True)
    return target


def load_checkpoint(
    directory: str | os.PathLike[str],
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read ``(arrays, state)`` from a checkpoint directory, verifying its checksum.

    When ``directory`` is missing or incomplete (a save was cut short), the newest
    complete folder a save left beside it is read instead, with a warning.
    """
    d = Path(directory)
    try:
        return _load_one(d)
    except CheckpointError as first:
        for alt in sorted(_siblings(d), key=_sequence, reverse=True):
            try:
                found = _load_one(alt)
            except CheckpointError:
                continue
            warnings.warn(
                f"{d} is missing or incomplete ({first}); loaded the complete checkpoint "
                f"{alt} that an interrupted save left",
                RuntimeWarning,
                stacklevel=2,
            )
            return found
        raise


def _load_one(d: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from safetensors.numpy import load_file

    if not d.is_dir():
        raise CheckpointError(f"no checkpoint at {d}")
    try:
        meta = json.loads((d / STATE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {d} has no {STATE}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"checkpoint {d}/{STATE} is corrupted: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        fmt = meta.get("format") if isinstance(meta, dict) else None
        raise CheckpointError(f"{d} is not a markovrl checkpoint (format {fmt!r})")
    if not isinstance(meta.get("state"), dict):
        raise CheckpointError(f"checkpoint {d}/{STATE} has no state object")
    f = d / ARRAYS
    if not f.exists():
        raise CheckpointError(f"checkpoint {d} has no {ARRAYS}")
    size = f.stat().st_size
    if size != meta.get("arrays_bytes"):
        raise CheckpointError(
            f"checkpoint {f} is truncated or altered: {size} bytes, expected {meta.get('arrays_bytes')}"
        )
    if _sha256(f) != meta.get("arrays_sha256"):
        raise CheckpointError(f"checkpoint {f} is corrupted: its SHA-256 does not match")
    try:
        arrays = load_file(str(f))
    except Exception as exc:
        raise CheckpointError(f"checkpoint {f} cannot be read: {exc}") from None
    return dict(arrays), dict(meta["state"])


def check_arrays(
    arrays: Mapping[str, np.ndarray],
    template: Mapping[str, Any],
    where: str | os.PathLike[str],
) -> None:
    """Every array of ``template`` is in ``arrays`` with the template's exact shape and dtype.

    ``template`` is the learner's own arrays (a freshly built learner's, or its
    :meth:`save` arrays): nothing is reshaped or cast on load.

    Raises:
        CheckpointError: naming ``where`` and the first key that is missing or differs.
    """
    for key, like in template.items():
        want = np.asarray(like)
        if key not in arrays:
            raise CheckpointError(f"checkpoint {where} has no array {key!r}")
        got = np.asarray(arrays[key])
        if got.dtype != want.dtype:
            raise CheckpointError(
                f"checkpoint {where}: array {key!r} is {got.dtype}; this learner's is {want.dtype}"
            )
        if got.shape != want.shape:
            raise CheckpointError(
                f"checkpoint {where}: array {key!r} has shape {got.shape}; this learner's "
                f"is {want.shape}"
            )


def check_state(
    state: Mapping[str, Any], schema: Mapping[str, Any], where: str | os.PathLike[str]
) -> None:
    """Every field of ``schema`` is in ``state`` with its type (:data:`COUNTER`: an int >= 0).

    A schema value is a type, a tuple of types (``type(None)`` for an optional field) or
    :data:`COUNTER`; ``bool`` never passes for ``int``.

    Raises:
        CheckpointError: naming ``where`` and the first field that is missing or wrong.
    """
    for key, kind in schema.items():
        if key not in state:
            raise CheckpointError(f"checkpoint {where} has no field {key!r}")
        v = state[key]
        if kind == COUNTER:
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= INT_MAX:
                raise CheckpointError(
                    f"checkpoint {where}: field {key!r} must be an integer in [0, 2**63 - 1]; "
                    f"got {show_value(v)}"
                )
            continue
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if not isinstance(v, kinds) or (isinstance(v, bool) and bool not in kinds):
            names = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
            raise CheckpointError(
                f"checkpoint {where}: field {key!r} must be {names}; got {type(v).__name__}"
            )


def config_in(state: Mapping[str, Any], config_cls: type, where: str | os.PathLike[str]) -> Any:
    """The learner's config that a checkpoint's ``state`` holds, as ``config_cls``: an
    unknown key, an ill-typed value or a value out of range is a :class:`CheckpointError`
    naming the checkpoint ``where`` (the file was altered or is from another version)."""
    from markovrl.config import config_from_mapping
    from markovrl.errors import ConfigError

    try:
        return config_from_mapping(config_cls, state["config"], where=f"checkpoint {where}")
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None


def restore_rng(
    gen: np.random.Generator, saved: Any, key: str, where: str | os.PathLike[str]
) -> None:
    """Put a saved ``bit_generator.state`` back into ``gen``.

    Raises:
        CheckpointError: naming ``where`` and ``key`` when ``saved`` is not a state of
            ``gen``'s bit generator.
    """
    try:
        if (
            not isinstance(saved, dict)
            or saved.get("bit_generator") != type(gen.bit_generator).__name__
        ):
            raise ValueError("not a state of this generator")
        gen.bit_generator.state = saved
    except (ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(
            f"checkpoint {where}: field {key!r} is not a generator state ({exc})"
        ) from None
