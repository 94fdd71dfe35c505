"""The memory a replay buffer D (text section 5) and a network need, checked before either
is allocated.

DQN's replay buffer is preallocated arrays, and numpy maps their pages lazily: a capacity
that cannot fit would be accepted, then fail (or push the machine into swap) hours later as
the ring fills. Every buffer therefore computes its bytes up front and :func:`check_fits`
refuses a capacity larger than the memory available now, naming the largest that would fit.
A network's parameters are counted from their shapes before they exist
(:func:`check_network_fits`): a layer too wide for the machine is a setting to lower, not an
allocator's crash.
"""

from __future__ import annotations

import math
from typing import Any

from markovrl.errors import ConfigError

__all__ = ["available_memory", "check_fits", "check_network_fits", "gigabytes"]


def available_memory() -> int:
    """Bytes of memory available to a new allocation: Linux's ``MemAvailable`` (what
    psutil reports there, read in a tenth of a millisecond instead of psutil's 40 ms
    import), else psutil's figure."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:  # not Linux
        pass
    try:  # pragma: no cover - not Linux
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:  # pragma: no cover
        return 1 << 62  # unknown: do not refuse


def gigabytes(n: float) -> str:
    return f"{n / 1e9:.2f} GB"


def check_fits(n_items: int, bytes_per_item: int, what: str, setting: str = "buffer_size") -> None:
    """Raise :class:`ConfigError` when ``n_items * bytes_per_item`` exceeds available memory.

    The message names the buffer, its size, what is available and the largest ``setting``
    that would fit (80% of what is available, leaving room for everything else).
    """
    need = int(n_items) * int(bytes_per_item)
    avail = available_memory()
    if need > avail:
        fits = int(0.8 * avail) // max(int(bytes_per_item), 1)
        raise ConfigError(
            f"{what} of {n_items:,} transitions needs {gigabytes(need)} "
            f"({bytes_per_item:,} bytes each) but only {gigabytes(avail)} of memory is "
            f"available; lower {setting} (about {fits:,} would fit)"
        )


def check_network_fits(shapes: Any, copies: int, what: str) -> None:
    """Raise :class:`ConfigError` when a network's parameters, given as a tree of leaves
    with a ``shape`` and a ``dtype`` (``jax.ShapeDtypeStruct``: counted before they exist),
    held ``copies`` times (theta, a target network, the optimiser's moments, a gradient),
    exceed the memory available now; the message names the network and its size."""
    import jax

    leaves = jax.tree.leaves(shapes)
    n_params = sum(math.prod(x.shape) for x in leaves)
    need = sum(math.prod(x.shape) * x.dtype.itemsize for x in leaves) * int(copies)
    avail = available_memory()
    if need > avail:
        raise ConfigError(
            f"{what} has {n_params:,} parameters, {gigabytes(need)} held {copies} times over "
            f"(the parameters, the optimiser's state and a gradient), but only "
            f"{gigabytes(avail)} of memory is available; lower net_arch"
        )
