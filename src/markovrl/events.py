"""TensorBoard event files for a run's scalars, written by markovrl itself.

Every run logs its metrics (:data:`markovrl.runs.VOCABULARY`: ``train/episode_return``,
``eval/mean_return``, ...) to ``metrics.csv`` and, for ``tensorboard --logdir``, to an
event file in the run's ``tensorboard/`` folder. The only records markovrl writes are
scalars, so the file format is written here directly rather than through a logging
package that imports a deep-learning framework on start-up: a file is a sequence of
TFRecords (length, masked CRC-32C of the length, payload, masked CRC-32C of the payload)
whose payloads are ``Event`` protocol buffers: the file version first, then (a run's
session) a ``SessionLog`` START at the session's first step, then one ``Summary.Value(tag,
simple_value)`` per scalar at its step. The encoding follows TensorBoard's ``event.proto``
and ``summary.proto`` field numbers; the tests read the files back with TensorBoard's own
reader. Records are flushed as they are written, so a killed run keeps every scalar it
logged. A resumed run's session starts one step past its checkpoint, and TensorBoard's
readers then drop what earlier sessions logged at or past that step (the scalars of a run
killed between two checkpoints, which the resumed run logs again), as they do for a
restarted TensorFlow session.
"""

from __future__ import annotations

import os
import socket
import struct
import time
from pathlib import Path
from typing import Any

__all__ = ["EventWriter", "crc32c"]


def _crc_table() -> list[int]:
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), the checksum of TFRecord framing."""
    crc = 0xFFFFFFFF
    for b in data:
        crc = _TABLE[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def _masked(crc: int) -> int:
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    n &= (1 << 64) - 1  # int64 fields are encoded as their two's complement
    out = bytearray()
    while True:
        low = n & 0x7F
        n >>= 7
        if n:
            out.append(low | 0x80)
        else:
            out.append(low)
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (wire type 2): strings and nested messages."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _event(wall_time: float, step: int, body: bytes) -> bytes:
    """``Event{wall_time = 1 (double), step = 2 (int64)}`` followed by ``body``."""
    return b"\x09" + struct.pack("<d", wall_time) + b"\x10" + _varint(step) + body


def _scalar(tag: str, value: float) -> bytes:
    """``Event.summary = 5`` holding one ``Summary.Value{tag = 1, simple_value = 2 (float)}``."""
    v = _field(1, tag.encode("utf-8")) + b"\x15" + struct.pack("<f", value)
    return _field(5, _field(1, v))


def _record(payload: bytes) -> bytes:
    length = struct.pack("<Q", len(payload))
    return (
        length
        + struct.pack("<I", _masked(crc32c(length)))
        + payload
        + struct.pack("<I", _masked(crc32c(payload)))
    )


class EventWriter:
    """Scalars for TensorBoard: one new event file in ``logdir`` per writer (per session).

    ``start``, when given, is the session's first step, marked by a ``SessionLog`` START:
    TensorBoard discards what earlier files of the folder hold at that step or later.
    """

    def __init__(self, logdir: str | os.PathLike[str], start: int | None = None) -> None:
        path = Path(logdir)
        path.mkdir(parents=True, exist_ok=True)
        ns = time.time_ns()
        now = ns / 1e9
        # TensorBoard reads a folder's files in name order: seconds, then nanoseconds
        name = f"events.out.tfevents.{ns // 10**9}.{socket.gethostname()}.{ns % 10**9:09d}"
        self.path = path / name
        self._fh: Any = open(self.path, "xb")  # noqa: SIM115
        self._fh.write(_record(_event(now, 0, _field(3, b"brain.Event:2"))))
        if start is not None:  # Event.session_log = 7: SessionLog{status = 1: START = 1}
            self._fh.write(_record(_event(now, int(start), _field(7, b"\x08\x01"))))
        self._fh.flush()

    def add_scalar(self, tag: str, value: float, global_step: int) -> None:
        """Append ``value`` under ``tag`` at ``global_step``."""
        if self._fh is None:
            raise ValueError(f"{self.path} is closed")
        self._fh.write(_record(_event(time.time(), int(global_step), _scalar(tag, value))))

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
