"""Checkpoints hold arrays and JSON only, refuse damage, and never leave half a file."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from markovrl.checkpoint import flatten_tree, load_checkpoint, save_checkpoint, unflatten_tree
from markovrl.errors import CheckpointError


def test_round_trip_arrays_and_rng_state(tmp_path):
    rng = np.random.default_rng(7)
    q = rng.normal(size=(25, 4))
    state = {"step": 12, "rng": rng.bit_generator.state}
    save_checkpoint(tmp_path / "ck", {"q": q}, state)
    arrays, loaded = load_checkpoint(tmp_path / "ck")
    np.testing.assert_array_equal(arrays["q"], q)
    # the RNG restored from JSON continues exactly where the saved one would
    again = np.random.default_rng()
    again.bit_generator.state = loaded["rng"]
    assert again.random() == rng.random()
    assert loaded["step"] == 12


def test_tree_flattening_round_trip():
    tree = {"params": {"Dense_0": {"kernel": np.ones((2, 3)), "bias": np.zeros(3)}}}
    flat = flatten_tree(tree)
    assert set(flat) == {"params/Dense_0/kernel", "params/Dense_0/bias"}
    back = unflatten_tree(flat)
    np.testing.assert_array_equal(back["params"]["Dense_0"]["kernel"], np.ones((2, 3)))


def test_truncated_arrays_file_is_refused(tmp_path):
    save_checkpoint(tmp_path / "ck", {"q": np.arange(100.0)}, {"step": 1})
    f = tmp_path / "ck" / "arrays.safetensors"
    f.write_bytes(f.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(tmp_path / "ck")


def test_altered_arrays_file_is_refused(tmp_path):
    save_checkpoint(tmp_path / "ck", {"q": np.arange(100.0)}, {"step": 1})
    f = tmp_path / "ck" / "arrays.safetensors"
    data = bytearray(f.read_bytes())
    data[-1] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_checkpoint(tmp_path / "ck")


def test_not_a_checkpoint(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "state.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(CheckpointError, match="not a markovrl checkpoint"):
        load_checkpoint(tmp_path / "x")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing")


def test_failed_save_keeps_previous_checkpoint(tmp_path):
    save_checkpoint(tmp_path / "ck", {"q": np.ones(3)}, {"step": 1})

    class Unserialisable:
        pass

    with pytest.raises(TypeError):
        save_checkpoint(tmp_path / "ck", {"q": np.ones(3)}, {"bad": Unserialisable()})
    _, state = load_checkpoint(tmp_path / "ck")
    assert state["step"] == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_scalars_keep_their_shape(tmp_path):
    save_checkpoint(tmp_path / "ck", {"count": np.int32(7), "view": np.arange(6)[::2]}, {})
    arrays, _ = load_checkpoint(tmp_path / "ck")
    assert arrays["count"].shape == () and int(arrays["count"]) == 7
    np.testing.assert_array_equal(arrays["view"], [0, 2, 4])


def test_a_save_replaces_only_a_checkpoint_never_a_users_file_or_folder(tmp_path):
    """``agent.save(".")`` or ``agent.save("notes")`` used to swap the folder for the
    checkpoint whole, deleting what it held; now anything but a checkpoint is left alone."""
    (tmp_path / "notes.txt").write_text("mine")
    folder = tmp_path / "stuff"
    folder.mkdir()
    (folder / "data.csv").write_text("1,2")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text("[run]\n")
    for target, needle in (
        (tmp_path / "notes.txt", "is a file, not a checkpoint folder"),
        (folder, "holds data.csv, so it is not a checkpoint folder"),
        (run, f"it is a run folder, whose checkpoint is {run / 'checkpoint'}"),
    ):
        with pytest.raises(CheckpointError, match=re.escape(needle)):
            save_checkpoint(target, {"q": np.ones(3)}, {"step": 1})
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (folder / "data.csv").read_text() == "1,2" and (run / "config.toml").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # nothing left behind
    (tmp_path / "empty").mkdir()
    for target in (tmp_path / "empty", tmp_path / "new", tmp_path / "new"):  # and over itself
        save_checkpoint(target, {"q": np.ones(3)}, {"step": 2})
        assert load_checkpoint(target)[1]["step"] == 2
