"""JAX's persistent compilation cache for markovrl's deep agents (text section 5's networks).

The function approximators of text section 5 (DQN, A2C, PPO) are jitted: XLA compiles
each update step once per process, which for CartPole-sized problems takes longer than
the learning itself. :func:`enable_compilation_cache` points JAX's persistent cache at a
directory, so a second process with the same settings loads the compiled code from disk
instead of compiling it again. The cache lives in ``~/.cache/markovrl/jax`` (or
``$XDG_CACHE_HOME/markovrl/jax``); the environment variable ``MARKOVRL_JAX_CACHE`` names
another directory, and ``MARKOVRL_JAX_CACHE=off`` turns the cache off. A cache directory
the user gave JAX itself (``JAX_COMPILATION_CACHE_DIR`` or ``jax.config``) is left as it
is. Entries are keyed by the compiled program, the JAX version and the machine, so a
changed network, setting or JAX install simply compiles (and stores) anew; the directory
grows by a few hundred kilobytes per distinct configuration. Deleting it is always
safe: it only costs the next run its compile time again.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["MIN_COMPILE_SECONDS", "cache_dir", "enable_compilation_cache"]

#: compilations faster than this are not written to the cache (JAX's default is 1 s). 0:
#: everything, the many small eager operations of building an agent included (each
#: entry is small, and reading one back is quicker than compiling it).
MIN_COMPILE_SECONDS = 0.0

_OFF = {"off", "0", "false", "no", "none", ""}
_enabled: Path | None = None
_done = False


def cache_dir() -> Path | None:
    """Where markovrl keeps compiled code: ``MARKOVRL_JAX_CACHE``, or the default; None if off."""
    env = os.environ.get("MARKOVRL_JAX_CACHE")
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "markovrl" / "jax"


def enable_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache once per process; return its directory.

    Safe to call many times; call it before the first compilation (markovrl's deep
    agents call it when their module is imported). Imports JAX. Returns None when the cache is off (``MARKOVRL_JAX_CACHE=off``); returns the user's
    own directory when JAX was already given one.
    """
    global _done, _enabled
    if _done:
        return _enabled
    _done = True
    import jax

    own = getattr(jax.config, "jax_compilation_cache_dir", None)  # JAX_COMPILATION_CACHE_DIR
    if own:
        _enabled = Path(own)
        return _enabled
    path = cache_dir()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache rather than fail
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    _enabled = path
    return path
