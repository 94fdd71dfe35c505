"""markovrl's own TensorBoard event files, read back with TensorBoard's reader."""

from __future__ import annotations

import struct

import pytest

from markovrl.events import EventWriter, crc32c

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def _scalars(logdir, tag):
    acc = event_accumulator.EventAccumulator(str(logdir))
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def test_crc32c_check_value():
    # the CRC-32C catalogue's check value, and RFC 3720's 32 bytes of zeros
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(bytes(32)) == 0x8A9136AA


def test_scalars_read_back_in_order(tmp_path):
    w = EventWriter(tmp_path)
    for step, v in [(0, 1.5), (10, -2.25), (2**40, 3.0e6)]:
        w.add_scalar("eval/mean_return", v, global_step=step)
    w.add_scalar("train/loss", 0.125, global_step=10)
    w.close()
    assert _scalars(tmp_path, "eval/mean_return") == [(0, 1.5), (10, -2.25), (2**40, 3.0e6)]
    assert _scalars(tmp_path, "train/loss") == [(10, 0.125)]


def test_flushed_records_survive_without_close(tmp_path):
    w = EventWriter(tmp_path)
    w.add_scalar("train/episode_return", 21.0, global_step=7)
    w.flush()  # a killed run never calls close
    assert _scalars(tmp_path, "train/episode_return") == [(7, 21.0)]
    w.close()


def test_a_resumed_run_adds_a_second_file_and_both_are_read(tmp_path):
    first = EventWriter(tmp_path)
    first.add_scalar("eval/mean_return", 10.0, global_step=100)
    first.close()
    second = EventWriter(tmp_path)
    second.add_scalar("eval/mean_return", 20.0, global_step=200)
    second.close()
    assert first.path != second.path
    assert _scalars(tmp_path, "eval/mean_return") == [(100, 10.0), (200, 20.0)]


def test_record_framing(tmp_path):
    w = EventWriter(tmp_path)
    w.close()
    data = w.path.read_bytes()
    (length,) = struct.unpack("<Q", data[:8])
    assert len(data) == 8 + 4 + length + 4  # the file-version record alone
    session = EventWriter(tmp_path / "run", start=0)  # a run's session: + its START record
    session.close()
    assert session.path.stat().st_size > len(data)
    assert b"brain.Event:2" in data[12 : 12 + length]


def test_closed_writer_refuses(tmp_path):
    w = EventWriter(tmp_path)
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.add_scalar("train/loss", 1.0, global_step=1)


def test_a_session_start_drops_what_earlier_sessions_logged_from_that_step(tmp_path):
    # a run killed after its checkpoint at step 150 had logged 200; resumed from 150, its
    # session starts at 151 and logs 200 again: each reader keeps one 200, the new one
    plugin = pytest.importorskip("tensorboard.backend.event_processing.plugin_event_accumulator")
    first = EventWriter(tmp_path, start=0)
    for step, v in [(100, 1.0), (150, 2.0), (200, 3.0)]:
        first.add_scalar("eval/mean_return", v, global_step=step)
    first.close()
    second = EventWriter(tmp_path, start=151)
    second.add_scalar("eval/mean_return", 4.0, global_step=200)
    second.close()
    assert _scalars(tmp_path, "eval/mean_return") == [(100, 1.0), (150, 2.0), (200, 4.0)]
    acc = plugin.EventAccumulator(str(tmp_path))
    acc.Reload()
    got = [(e.step, e.tensor_proto.float_val[0]) for e in acc.Tensors("eval/mean_return")]
    assert got == [(100, 1.0), (150, 2.0), (200, 4.0)]
