"""Fuzzing the files and values a user hands to ``markovrl``: TOML configs, sweep files, ``--set``.

Whatever the input, the command ends within a time bound with exit status 0, or 2 and
exactly one ``error:`` line on stderr: never a traceback, never exit 1, and nothing is
written outside the run (or sweep) folder named with ``--out``. The cases run in-process
(``markovrl.cli.main`` with an argv list); a brief run is part of the normal suite, a
longer one is marked slow.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from markovrl.cli import main
from markovrl.sweep import TOP_KEYS

GRIDMAZE = "markovrl/GridMaze-v0"
SECONDS = 60.0  # one command, on a loaded 2-core machine

#: Keys of the q-learning config (and near misses), the values they may take, and junk.
CONFIG_KEYS = (
    "alpha",
    "gamma",
    "epsilon",
    "seed",
    "q_init",
    "max_episode_steps",
    "log_every",
    "tie_break",
    "alpha_schedule",
    "epsilon_schedule",
    "alfa",
    "",
    "gamma.x",
)

scalars = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, 2, -1, 2**31, 2**32, 2**63, 0.5, 1.0, 0.9]),
    st.floats(min_value=0.0, max_value=1.0),
    st.integers(min_value=0, max_value=200),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(["constant", "linear", "random", "first", "1/N", "nan", "1e999", "[1]"]),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(st.sampled_from(CONFIG_KEYS), inner, max_size=2)
    ),
    max_leaves=6,
)


def toml_value(v: Any) -> str:
    """``v`` as TOML (nan, inf and integers of any size included)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml_table(table: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in table.items())


def run_cli(argv: list[str], folder: Path, out: Path) -> None:
    """Run ``markovrl argv`` in ``folder``; check the outcome and that only ``out`` was written."""
    before = {p.name for p in folder.iterdir()}
    err, std = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    t0 = time.perf_counter()
    try:
        os.chdir(folder)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
            code = main(argv)
    finally:
        os.chdir(cwd)
    seconds = time.perf_counter() - t0
    lines = err.getvalue().splitlines()
    event(f"{argv[0]}: exit {code}")
    assert seconds < SECONDS, (argv, seconds)
    assert code in (0, 2), (code, lines)
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "Traceback" not in err.getvalue()
    after = {p.name for p in folder.iterdir()}
    assert after - before <= {out.name}, after - before


def in_fresh_folder(fn: Callable[[Path], None]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        fn(Path(tmp))


# --------------------------------------------------------------------------- configs and --set
def check_train(config_text: str | bytes, sets: list[tuple[str, str]]) -> None:
    def body(folder: Path) -> None:
        conf = folder / "config.toml"
        if isinstance(config_text, bytes):
            conf.write_bytes(config_text)
        else:
            conf.write_text(config_text, encoding="utf-8")
        out = folder / "run"
        argv = ["train", "q-learning", "--env", GRIDMAZE, "--episodes", "1"]
        argv += ["--eval-episodes", "1", "--quiet", "--config", str(conf), "--out", str(out)]
        for k, v in sets:
            argv += ["--set", f"{k}={v}"]
        run_cli(argv, folder, out)

    in_fresh_folder(body)


set_items = st.lists(
    st.tuples(
        st.sampled_from(CONFIG_KEYS),
        st.one_of(st.text(max_size=12), scalars.map(str), values.map(toml_value)),
    ),
    max_size=3,
)
config_texts = st.one_of(
    st.dictionaries(st.sampled_from(CONFIG_KEYS), values, max_size=4).map(
        lambda t: "[q-learning]\n" + toml_table(t)
    ),
    st.dictionaries(st.sampled_from(CONFIG_KEYS), values, max_size=4).map(toml_table),
    st.text(max_size=40),
    st.binary(max_size=40),
)


def _train_property(config_text: str | bytes, sets: list[tuple[str, str]]) -> None:
    check_train(config_text, sets)


BRIEF = settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
LONG = settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)


@BRIEF
@given(config_texts, set_items)
@example("[q-learning]\nalpha = 0.5\n", [("gamma", "0.9")])  # a run that trains
def test_train_configs_and_set_values_are_exit_0_or_one_error_line(
    config_text: str | bytes, sets: list[tuple[str, str]]
) -> None:
    _train_property(config_text, sets)


@pytest.mark.slow
@LONG
@given(config_texts, set_items)
def test_train_configs_and_set_values_long(
    config_text: str | bytes, sets: list[tuple[str, str]]
) -> None:
    _train_property(config_text, sets)


# --------------------------------------------------------------------------- sweep files
sweep_values = st.one_of(
    values,
    st.sampled_from(
        [
            "q-learning",
            "dqn",
            GRIDMAZE,
            "this:CartPole-v1",
            "../x",
            "/tmp",
            1,
            5,
            10**6,
            [0, 1],
            [0, 0],
            [-1],
            [2**40],
            {"alpha": [0.1, 0.5]},
            {"n_samples": 2, "alpha": {"low": 0.1, "high": 0.5}},
            {"n_samples": 10**9, "alpha": {"low": 0.1, "high": 0.5}},
            {"gamma": 0.9},
        ]
    ),
)
BASE_SWEEP = {"algo": "q-learning", "env": GRIDMAZE, "episodes": 1, "seeds": [0]}


def sweep_text(changes: dict[str, Any], drop: list[str]) -> str:
    data = {k: v for k, v in {**BASE_SWEEP, **changes}.items() if k not in drop}
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    text = toml_table(top)
    for name, table in tables.items():
        text += f"[{json.dumps(name)}]\n" + toml_table(table)
    return text


def _sweep_property(text: str) -> None:
    def body(folder: Path) -> None:
        f = folder / "sweep.toml"
        f.write_text(text, encoding="utf-8")
        out = folder / "sw"
        argv = ["sweep", str(f), "--out", str(out), "--max-trials", "0", "--quiet", "--no-plot"]
        run_cli(argv, folder, out)

    in_fresh_folder(body)


sweep_files = st.one_of(
    st.builds(
        sweep_text,
        st.dictionaries(st.sampled_from((*TOP_KEYS, "trials", "sweep")), sweep_values, max_size=3),
        st.lists(st.sampled_from(TOP_KEYS), max_size=2),
    ),
    st.text(max_size=60),
)


@BRIEF
@given(sweep_files)
@example(sweep_text({"grid": {"alpha": [0.1, 0.5]}}, []))  # a sweep that is accepted
def test_sweep_files_are_exit_0_or_one_error_line(text: str) -> None:
    _sweep_property(text)


@pytest.mark.slow
@LONG
@given(sweep_files)
def test_sweep_files_long(text: str) -> None:
    _sweep_property(text)
