"""Checkpoints: arrays in safetensors, everything else in JSON, written atomically; no pickle.

A checkpoint is a directory holding ``arrays.safetensors`` (every array, named; JAX
parameter trees are flattened to ``"params/Dense_0/kernel"``-style names) and
``state.json`` (config, counters, RNG states, and the SHA-256 and size of the arrays
file). Loading a checkpoint can never execute code: safetensors holds only tensors and
JSON only data. It is written into a temporary sibling directory and renamed into place,
so a crash mid-save leaves the previous checkpoint intact; a truncated or altered arrays
file fails its checksum and is refused with :class:`~markovrl.errors.CheckpointError`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.errors import CheckpointError
from markovrl.runs import _jsonable, current_umask

ARRAYS = "arrays.safetensors"
STATE = "state.json"
FORMAT = "markovrl-checkpoint-1"

__all__ = ["flatten_tree", "load_checkpoint", "save_checkpoint", "unflatten_tree"]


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


def save_checkpoint(
    directory: str | os.PathLike[str], arrays: Mapping[str, Any], state: Mapping[str, Any]
) -> Path:
    """Write a checkpoint directory atomically; replaces an existing one only when complete."""
    from safetensors.numpy import save_file

    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        tmp.chmod(0o777 & ~current_umask())  # mkdtemp makes it 0700
        flat = {k: np.require(np.asarray(v), requirements="C") for k, v in arrays.items()}
        save_file(flat, str(tmp / ARRAYS))
        (tmp / ARRAYS).chmod(0o666 & ~current_umask())  # safetensors writes it 0600
        with open(tmp / ARRAYS, "rb+") as fh:
            os.fsync(fh.fileno())
        meta = {
            "format": FORMAT,
            "arrays_sha256": _sha256(tmp / ARRAYS),
            "arrays_bytes": (tmp / ARRAYS).stat().st_size,
            "state": _jsonable(dict(state)),
        }
        with open(tmp / STATE, "w", encoding="utf-8") as fh:
            json.dump(meta, fh, indent=1)
            fh.flush()
            os.fsync(fh.fileno())
        old = None
        if target.exists():
            old = target.with_name(f".{target.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def load_checkpoint(
    directory: str | os.PathLike[str],
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read ``(arrays, state)`` from a checkpoint directory, verifying its checksum."""
    from safetensors.numpy import load_file

    d = Path(directory)
    if not d.is_dir():
        raise CheckpointError(f"no checkpoint at {d}")
    try:
        meta = json.loads((d / STATE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {d} has no {STATE}") from None
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"checkpoint {d}/{STATE} is corrupted: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{d} is not a markovrl checkpoint (format {meta.get('format')!r})")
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
