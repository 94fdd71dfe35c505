"""``markovrl sweep``: named errors before any trial, JSON output, resume after a kill."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from markovrl.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "sweep_gridmaze.toml"

TINY = """
name = "tiny"
algo = "q-learning"
env = "markovrl/GridMaze-v0"
episodes = 40
eval_episodes = 2
seeds = [0, 1]
[config]
epsilon = 0.3
[grid]
alpha = [0.1, 0.5]
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            TINY.replace("q-learning", "q-lerning"),
            "unknown algorithm 'q-lerning'; did you mean q-learning",
        ),
        (TINY.replace("alpha = [", "alhpa = ["), "unknown config key 'alhpa'"),
        (TINY.replace("alpha = [0.1, 0.5]", "alpha = []"), "grid.alpha is an empty list"),
        (TINY.replace("episodes = 40", 'episodes = "forty"'), "episodes must be an integer"),
        (TINY.replace("seeds", "sedes"), "did you mean seeds"),
    ],
)
def test_bad_sweep_file_is_one_error_line_and_no_trial_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    out = tmp_path / "out"
    assert main(["sweep", str(write(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and needle in err and "Traceback" not in err
    assert not out.exists()  # refused before anything was written


def test_ray_address_that_does_not_answer_fails_fast(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    code = main(
        [
            "sweep",
            str(write(tmp_path, TINY)),
            "--backend",
            "ray",
            "--address",
            f"127.0.0.1:{port}",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 2 and time.perf_counter() - t0 < 10
    assert f"Ray address 127.0.0.1:{port} does not answer" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_resume_of_a_directory_without_a_sweep_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "is not a sweep directory" in capsys.readouterr().err
    assert main(["sweep", "--backend", "local", "--address", "auto", str(EXAMPLE)]) == 2
    assert "--address is for --backend ray" in capsys.readouterr().err


def test_example_sweep_file_is_two_by_two_by_three() -> None:
    from markovrl import sweep as sw

    spec = sw.load_sweep(EXAMPLE)
    sw.validate(spec)
    trials = sw.expand(spec)
    assert spec.algo == "q-learning" and spec.env == "markovrl/GridMaze-v0"
    assert len({t["config_id"] for t in trials}) == 4 and len(trials) == 12


def _sweep_cmd(*args: str) -> list[str]:
    code = "import sys; from markovrl.cli import main; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, "sweep", *args]


@pytest.mark.slow
def test_killed_sweep_resumes_without_rerunning_finished_trials(tmp_path: Path) -> None:
    sweep_file = write(tmp_path, TINY.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))
    d = tmp_path / "sw"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        _sweep_cmd(str(sweep_file), "--out", str(d), "--workers", "1", "--quiet"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    state_file = d / "sweep.json"
    deadline = time.monotonic() + 120
    done: list[str] = []
    while time.monotonic() < deadline and proc.poll() is None:
        if state_file.exists():
            try:
                trials = json.loads(state_file.read_text())["trials"]
            except (json.JSONDecodeError, KeyError):
                trials = []
            done = [t["id"] for t in trials if t["status"] == "done"]
            if done:
                break
        time.sleep(0.2)
    assert done, "no trial finished in time"
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, as a crash would
    proc.wait()
    stamps = {i: (d / "trials" / i / "summary.json").stat().st_mtime_ns for i in done}
    res = subprocess.run(
        _sweep_cmd("--resume", str(d), "--json", "--quiet"),
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["trials"] == {"total": 6, "done": 6, "failed": 0, "pending": 0}
    assert {i: (d / "trials" / i / "summary.json").stat().st_mtime_ns for i in done} == stamps
    state = json.loads(state_file.read_text())
    assert len(state["history"]) == 2  # the killed session and the resumed one
    assert all(t["attempts"] == 1 for t in state["trials"] if t["id"] in done)
    assert (d / "sweep.png").stat().st_size > 0 and (d / "results.json").exists()
    ranks = [c["rank"] for c in out["configs"]]
    means = [c["mean"] for c in out["configs"]]
    assert ranks == [1, 2] and means == sorted(means, reverse=True)


DQN_SWEEP = """
name = "dqn-seeds"
algo = "dqn"
env = "CartPole-v1"
steps = 600
eval_episodes = 2
seeds = [0, 1, 2]
[config]
learning_starts = 200
train_freq = 4
target_update_interval = 100
[grid]
learning_rate = [1e-3, 3e-4]
"""


def test_a_configurations_seeds_train_as_one_batch_equal_to_separate_trials(
    tmp_path: Path, capsys
) -> None:
    """DQN's seeds of each configuration go to one task (``train --seeds``'s batch), each
    seed an ordinary run folder; the networks equal those of one task per seed."""
    from safetensors.numpy import load_file

    sweep_file = write(tmp_path, DQN_SWEEP)
    for name, extra in (("batched", []), ("separate", ["--separate-seeds"])):
        args = [str(sweep_file), "--out", str(tmp_path / name), "--workers", "1", "--json"]
        assert main(["sweep", *args, "--quiet", *extra]) == 0
        assert json.loads(capsys.readouterr().out)["trials"]["done"] == 6
    batched = json.loads((tmp_path / "batched" / "sweep.json").read_text())["trials"]
    separate = json.loads((tmp_path / "separate" / "sweep.json").read_text())["trials"]
    for b, s in zip(batched, separate, strict=True):
        assert b["id"] == s["id"]
        assert b["run_dir"] == f"trials/{b['config_id']}-seeds/seed-{b['seed']}"
        assert s["run_dir"] == f"trials/{s['id']}"
        group = tmp_path / "batched" / "trials" / f"{b['config_id']}-seeds"
        assert json.loads((group / "seeds.json").read_text())["seeds"] == [0, 1, 2]
        run_b, run_s = tmp_path / "batched" / b["run_dir"], tmp_path / "separate" / s["run_dir"]
        assert {p.name for p in run_b.iterdir()} == {p.name for p in run_s.iterdir()}
        assert b["result"].keys() == s["result"].keys()
        assert b["result"]["steps_done"] == s["result"]["steps_done"] == 600
        assert b["result"]["n_updates"] == s["result"]["n_updates"] == 100
        w_b = load_file(str(run_b / "checkpoint" / "arrays.safetensors"))
        w_s = load_file(str(run_s / "checkpoint" / "arrays.safetensors"))
        assert w_b.keys() == w_s.keys()
        for k in w_b:
            np.testing.assert_allclose(w_b[k], w_s[k], rtol=1e-4, atol=1e-5, err_msg=k)


LONG_TRIAL = """
name = "one-long-trial"
algo = "q-learning"
env = "markovrl/GridMaze-v0"
steps = 1500000
eval_episodes = 5
seeds = [0]
[config]
backend = "generic"
"""


def test_sigterm_stops_a_trial_with_a_checkpoint_and_resume_carries_it_on_bit_for_bit(
    tmp_path: Path,
) -> None:
    # SIGTERM to the driver alone (as a process manager sends it): the trial in flight is
    # stopped by its run engine with a checkpoint, the sweep says how to carry on, and the
    # resumed trial ends exactly where an uninterrupted one does (tables, counters, rows)
    from markovrl.checkpoint import load_checkpoint

    sweep_file = write(tmp_path, LONG_TRIAL)
    d = tmp_path / "sw"
    proc = subprocess.Popen(
        _sweep_cmd(str(sweep_file), "--out", str(d), "--workers", "1", "--quiet"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    run_dir = d / "trials" / "c00-seed0"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (run_dir / "metrics.csv").exists():
        time.sleep(0.1)
    time.sleep(1.0)  # well inside the trial (it takes several seconds)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert f"carry on with: markovrl sweep --resume {d}" in err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["steps_done"] < 1_500_000
    assert [t["status"] for t in json.loads((d / "sweep.json").read_text())["trials"]] == [
        "pending"
    ]

    assert main(["sweep", "--resume", str(d), "--quiet", "--no-plot"]) == 0
    ref = tmp_path / "ref"
    assert main(["sweep", str(sweep_file), "--out", str(ref), "--quiet", "--no-plot"]) == 0
    xa, sa = load_checkpoint(run_dir / "checkpoint")
    xb, sb = load_checkpoint(ref / "trials" / "c00-seed0" / "checkpoint")
    assert sa == sb and xa.keys() == xb.keys()
    assert all(np.array_equal(xa[k], xb[k]) for k in xb)
    rows = [(run_dir / "metrics.csv").read_text().splitlines(),
            (ref / "trials" / "c00-seed0" / "metrics.csv").read_text().splitlines()]  # fmt: skip
    steps = [[r.split(",")[0] for r in f] for f in rows]
    assert steps[0] == steps[1] and len(steps[0]) > 10


def test_a_running_sweep_is_not_resumed_from_another_process(
    tmp_path: Path, held_elsewhere
) -> None:
    """``markovrl sweep --resume DIR`` in a second terminal while the sweep runs is one
    error naming the holder; it used to run the 'running' trials again beside the first
    process and remove their folders under it."""
    d = tmp_path / "sw"
    assert main(["sweep", str(write(tmp_path, TINY)), "--out", str(d), "--quiet", "--no-plot"]) == 0
    before = (d / "sweep.json").read_bytes()
    with held_elsewhere(d) as pid:
        proc = subprocess.run(
            _sweep_cmd("--resume", str(d), "--quiet"), capture_output=True, text=True
        )
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1
        assert f"is in use by another markovrl process (pid {pid})" in proc.stderr
        assert (d / "sweep.json").read_bytes() == before  # not even its history was touched
    assert main(["sweep", "--resume", str(d), "--quiet", "--no-plot"]) == 0


def test_a_new_sweep_never_writes_into_a_users_folder(tmp_path: Path, capsys) -> None:
    mine = tmp_path / "mine"
    (mine / "trials").mkdir(parents=True)
    (mine / "trials" / "notes.txt").write_text("mine")
    assert main(["sweep", str(write(tmp_path, TINY)), "--out", str(mine), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists and is not a markovrl sweep folder" in err
    assert [p.name for p in mine.rglob("*")] == ["trials", "notes.txt"]  # untouched
