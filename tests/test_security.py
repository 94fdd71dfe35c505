"""Nothing gets in: files never delete outside their folder, never choose what is imported,
and every bad input is one ``error:`` line with exit status 2.

Each case is one a hostile or careless file (or command line) could bring: a sweep.json
whose trial points outside the sweep, an env id ``module:Name`` in a file or on the
command line, a run folder that ships a Python file, a directory where a file belongs,
values outside what the settings allow.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from markovrl import sweep as sw
from markovrl.cli import describe, global_options, main
from markovrl.envs import make as make_module
from markovrl.errors import CheckpointError, ConfigError

GRIDMAZE = "markovrl/GridMaze-v0"
PYTHON_M = [sys.executable, "-m", "markovrl"]
TRAIN = ["train", "q-learning", "--env", GRIDMAZE, "--quiet", "--eval-episodes", "0"]


def one_error(capsys: pytest.CaptureFixture[str]) -> str:
    """The single stderr line of a refused command (and nothing else on stderr)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ") and "Traceback" not in err[0]
    return err[0]


def tiny_spec() -> sw.SweepSpec:
    return sw.sweep_from_mapping(
        {"algo": "q-learning", "env": GRIDMAZE, "episodes": 5, "eval_episodes": 1, "seeds": [0, 1]}
    )


def victim(root: Path, name: str) -> Path:
    d = root / name
    d.mkdir()
    (d / "precious.txt").write_text("keep me")
    return d


def edit_trials(sweep_dir: Path, edit) -> None:  # type: ignore[no-untyped-def]
    p = sweep_dir / sw.STATE_FILE
    data = json.loads(p.read_text())
    edit(data["trials"])
    p.write_text(json.dumps(data))


# --------------------------------------------------------------------------- sweep paths
@pytest.mark.parametrize("how", ["relative", "absolute", "symlink"])
def test_resume_never_deletes_outside_the_sweep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], how: str
) -> None:
    target = victim(tmp_path, "victim")
    d = tmp_path / "sw"
    sw.create_state(tiny_spec(), d)
    if how == "symlink":
        (d / "trials").mkdir()
        (d / "trials" / "c00-seed0").symlink_to(target)
    else:
        bad = "../victim" if how == "relative" else str(target)
        edit_trials(d, lambda ts: ts[0].update(run_dir=bad))
    assert main(["sweep", "--resume", str(d), "--quiet", "--no-plot"]) == 2
    assert "run_dir" in one_error(capsys)
    assert (target / "precious.txt").read_text() == "keep me"
    assert sorted(p.name for p in target.iterdir()) == ["precious.txt"]


def test_a_trial_outside_its_sweep_is_refused_by_the_worker_too(tmp_path: Path) -> None:
    target = victim(tmp_path, "victim")
    state = sw.create_state(tiny_spec(), tmp_path / "sw")
    trial = sw.payload(state.spec, state.trials[0], state.directory)
    with pytest.raises(CheckpointError, match="leaves"):
        sw.run_trial({**trial, "run_dir": str(target)})
    assert (target / "precious.txt").exists()
    assert sw.inside(tmp_path, "a/b", "x") == (tmp_path / "a" / "b").resolve()
    for bad in ("..", ".", "/etc", "a/../../x"):
        with pytest.raises(CheckpointError, match="leaves"):
            sw.inside(tmp_path / "sw", bad, "run_dir")


def test_a_duplicated_trial_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "sw"
    sw.create_state(tiny_spec(), d)
    edit_trials(d, lambda ts: ts.append(dict(ts[0])))
    assert main(["sweep", "--resume", str(d), "--quiet"]) == 2
    assert "c00-seed0 appears twice" in one_error(capsys)
    edit_trials(d, lambda ts: ts.__setitem__(slice(None), [ts[0], {**ts[1], "id": "other"}]))
    edit_trials(d, lambda ts: ts[1].update(run_dir=ts[0]["run_dir"]))
    assert main(["sweep", "--resume", str(d), "--quiet"]) == 2
    assert "used twice" in one_error(capsys)


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        "[" * 100_000,
        '{"format": "markovrl-sweep"}',
        '{"format": "markovrl-sweep", "spec": [], "trials": []}',
        "\xff\xfe",
        "SPEC_TRIALS_NOT_A_LIST",
        "SPEC_TRIAL_NOT_AN_OBJECT",
        "SPEC_TRIAL_SEED_STRING",
        "SPEC_TRIAL_NO_ID",
    ],
)
def test_a_malformed_sweep_json_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str
) -> None:
    d = tmp_path / "sw"
    state = sw.create_state(tiny_spec(), d)
    data = json.loads(state.path.read_text())
    if text.startswith("SPEC_"):
        t0 = data["trials"][0]
        data["trials"] = {
            "SPEC_TRIALS_NOT_A_LIST": {"a": 1},
            "SPEC_TRIAL_NOT_AN_OBJECT": [1, 2],
            "SPEC_TRIAL_SEED_STRING": [{**t0, "seed": "zero"}],
            "SPEC_TRIAL_NO_ID": [{k: v for k, v in t0.items() if k != "id"}],
        }[text]
        text = json.dumps(data)
    state.path.write_bytes(text.encode("latin-1"))
    assert main(["sweep", "--resume", str(d), "--quiet"]) == 2
    assert str(state.path) in one_error(capsys)


# --------------------------------------------------------------------------- env ids
@pytest.fixture
def hostile_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[str, Path]:
    """An importable module that leaves a marker file when it is imported."""
    name = f"hostile_{os.getpid()}_{time.monotonic_ns()}"
    marker = tmp_path / "imported.txt"
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / f"{name}.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(lib))
    return name, marker


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real q-learning run folder (config.toml, checkpoint, metrics)."""
    out = tmp_path_factory.mktemp("run") / "run"
    assert main([*TRAIN, "--episodes", "3", "--out", str(out)]) == 0
    return out


def hostile_copy(run_folder: Path, dest: Path, env_id: str) -> Path:
    import shutil

    shutil.copytree(run_folder, dest)
    conf = dest / "config.toml"
    conf.write_text(conf.read_text().replace(f'"{GRIDMAZE}"', json.dumps(env_id)))
    assert env_id in conf.read_text()
    return dest


def test_module_env_ids_are_refused_everywhere(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    hostile_module: tuple[str, Path],
    run_folder: Path,
) -> None:
    name, marker = hostile_module
    env_id = f"{name}:CartPole-v1"
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(f'algo = "q-learning"\nenv = "{env_id}"\nepisodes = 2\n')
    copied = hostile_copy(run_folder, tmp_path / "downloaded", env_id)
    commands = [
        ["solve", env_id],
        ["train", "q-learning", "--env", env_id, "--episodes", "1", "--out", str(tmp_path / "r")],
        ["sweep", str(sweep_file), "--out", str(tmp_path / "sw"), "--quiet"],
        ["eval", str(copied)],
        ["train", "q-learning", "--resume", str(copied), "--quiet"],
    ]
    for argv in commands:
        assert main(argv) == 2, argv
        line = one_error(capsys)
        assert "names a Python module to import" in line and "--env-package" in line, argv
        assert not marker.exists(), argv
    assert not (tmp_path / "r").exists() and not (tmp_path / "sw").exists()
    # naming the package on the command line imports it, on purpose; `module:` stays closed
    assert main(["--env-package", name, "solve", env_id]) == 2
    assert "names a Python module to import" in one_error(capsys)
    assert marker.exists()


def test_nosuchmod_and_an_unknown_id_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["solve", "nosuchmod:X"]) == 2
    assert "nosuchmod:X" in one_error(capsys)
    assert main(["solve", "FrozenLake-v1", "--env-kwargs", '{"map_name": "9x9"}']) == 2
    line = one_error(capsys)
    assert "map_name" in line and "9x9" in line
    assert main(["solve", "FrozenLake-v1", "--env-kwargs", "[" * 100_000]) == 2
    assert "--env-kwargs is nested too deeply" in one_error(capsys)


def test_a_third_party_package_is_named_on_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--env-package PKG`` imports PKG, whose registration makes its ids plain names."""
    name = f"thirdparty_{os.getpid()}_{time.monotonic_ns()}"
    env_id = f"{name}/Lake-v0"
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / f"{name}.py").write_text(
        "import gymnasium\n"
        f"gymnasium.register(id={env_id!r}, "
        "entry_point='gymnasium.envs.toy_text.frozen_lake:FrozenLakeEnv', "
        "kwargs={'is_slippery': False}, max_episode_steps=20)\n"
    )
    monkeypatch.syspath_prepend(str(lib))
    monkeypatch.setattr(make_module, "_IMPORTED", [])  # this test's packages only
    # FrozenLake's 4x4 map without slipping: the optimal value of the start is gamma^5
    assert main(["solve", env_id, "--gamma", "0.5", "--json"]) == 2
    assert "unknown environment" in one_error(capsys)
    assert main(["solve", env_id, "--gamma", "0.5", "--json", "--env-package", name]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["V"][0] == pytest.approx(0.5**5)
    assert main(["--env-package", "no_such_package_xyz", "solve", env_id]) == 2
    assert "--env-package no_such_package_xyz" in one_error(capsys)
    # a sweep's workers import the package named on the driver's command line
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(
        f'algo = "q-learning"\nenv = "{env_id}"\nepisodes = 2\neval_episodes = 1\nseeds = [0]\n'
    )
    out = tmp_path / "sw"
    argv = ["sweep", str(sweep_file), "--workers", "1", "--out", str(out), "--quiet", "--json"]
    assert main([*argv, "--no-plot", "--env-package", name]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["trials"]["done"] == 1 and result["env"] == env_id


def test_eval_inside_a_downloaded_run_folder_runs_no_shipped_code(
    tmp_path: Path, run_folder: Path
) -> None:
    """``python -m markovrl eval .`` puts the folder on sys.path: its .py must still not run."""
    folder = hostile_copy(run_folder, tmp_path / "downloaded", "payload:CartPole-v1")
    marker = tmp_path / "ran.txt"
    (folder / "payload.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    proc = subprocess.run(
        [*PYTHON_M, "eval", "."],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: env id 'payload:")
    assert not marker.exists()


def test_python_m_inside_a_run_folder_does_not_import_its_files(
    tmp_path: Path, run_folder: Path
) -> None:
    """A shipped ``numpy.py``, ``safetensors.py`` or ``rich.py`` must not stand in for a library."""
    import shutil

    folder = tmp_path / "downloaded"
    shutil.copytree(run_folder, folder)
    for name in ("numpy", "safetensors", "rich"):
        (folder / f"{name}.py").write_text(f"open({str(tmp_path / name)!r}, 'w').write('ran')\n")
    proc = subprocess.run(
        [*PYTHON_M, "eval", ".", "--episodes", "2", "--json"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["episodes"] == 2
    assert not [n for n in ("numpy", "safetensors", "rich") if (tmp_path / n).exists()]


# --------------------------------------------------------------------------- the CLI frame
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_train_help_lists_the_algorithms(capsys: pytest.CaptureFixture[str], flag: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", flag])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for algo in ("q-learning", "sarsa", "monte-carlo", "dqn", "a2c", "ppo"):
        assert algo in out


def test_debug_is_accepted_anywhere(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = str(tmp_path / "missing")
    assert main(["sweep", "--resume", missing]) == 2
    one_error(capsys)
    for argv in (
        ["--debug", "sweep", "--resume", missing],
        ["sweep", "--debug", "--resume", missing],
        ["sweep", "--resume", missing, "--debug"],
    ):
        with pytest.raises(CheckpointError, match="not a sweep directory"):
            main(argv)
    assert global_options(["a", "--debug", "--", "--debug"]) == (["a", "--", "--debug"], True, [])


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--bogus"], "unrecognized arguments: --bogus"),
        (["sweep", "--workers", "many"], "argument --workers: expected an integer"),
        (["nosuchcommand"], "invalid choice"),
        ([*TRAIN, "--steps", "x"], "argument --steps"),
        (["eval"], "RUN_DIR"),
    ],
)
def test_argparse_errors_are_one_line_with_a_hint(
    capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    assert main(argv) == 2
    line = one_error(capsys)
    assert needle in line and "--help" in line


def test_a_bug_is_exit_1_with_a_hint_to_rerun_with_debug(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import markovrl.cli.algorithms as algorithms

    def broken(args: object) -> int:
        return {}["missing"]  # a KeyError in markovrl itself is a bug, not bad input

    monkeypatch.setattr(algorithms, "run", broken)
    assert main(["algorithms"]) == 1
    line = one_error(capsys)
    assert "internal error (KeyError" in line and "--debug" in line
    with pytest.raises(KeyError):
        main(["algorithms", "--debug"])


def test_expected_failures_map_to_one_line() -> None:
    assert describe(OverflowError("int too large")) == "number too large: int too large"
    assert describe(MemoryError()) is not None and "memory" in str(describe(MemoryError()))
    assert describe(RecursionError("maximum recursion depth")) is not None
    assert describe(IsADirectoryError(21, "Is a directory", "/x")) == "Is a directory: /x"
    assert describe(KeyError("k")) is None and describe(RuntimeError("r")) is None


def test_paths_that_are_not_files_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for config in (str(tmp_path), "/proc/self/mem"):
        assert main([*TRAIN, "--episodes", "1", "--config", config]) == 2
        assert config in one_error(capsys)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 50_000)
    assert main([*TRAIN, "--episodes", "1", "--config", str(deep)]) == 2
    assert str(deep) in one_error(capsys)
    assert main(["sweep", str(tmp_path)]) == 2
    assert "is a directory" in one_error(capsys)


def test_out_on_a_file_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(f'algo = "q-learning"\nenv = "{GRIDMAZE}"\nepisodes = 100000000\n')
    for argv in (
        [*TRAIN, "--episodes", "100000000", "--out", str(f)],
        [*TRAIN, "--episodes", "100000000", "--out", str(f / "run")],
        ["sweep", str(sweep_file), "--out", str(f / "sw"), "--quiet"],
        ["solve", GRIDMAZE, "--out", str(f / "solved")],
    ):
        t0 = time.perf_counter()
        assert main(argv) == 2
        assert "is a file, not a directory" in one_error(capsys)
        assert time.perf_counter() - t0 < 30  # 10^8 episodes were not trained first
    assert f.read_text() == "x"


def test_ale_banner_does_not_precede_the_error(tmp_path: Path) -> None:
    pytest.importorskip("ale_py")
    proc = subprocess.run(
        [*PYTHON_M, "train", "q-learning", "--env", "ALE/Pong-v5", "--episodes", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and "A.L.E" not in proc.stderr, proc.stderr
    assert "observation" in proc.stderr  # refused after the emulator had started


# --------------------------------------------------------------------------- values
@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        ([*TRAIN, "--episodes", "1", "--eval-episodes", "-1"], "--eval-episodes: must be >= 0"),
        ([*TRAIN, "--episodes", "0"], "--episodes: must be >= 1"),
        ([*TRAIN, "--episodes", "1", "--seed", "-1"], "--seed: must be in [0, 4294967295]"),
        (["eval", "x", "--episodes", "-3"], "--episodes: must be >= 1"),
        (
            ["eval", "x", "--episodes", "9" * 20],
            "--episodes: must be in [1, 9223372036854775807]; got an integer of 67 bits",
        ),
        (["eval", "x", "--episodes", "9" * 5000], "--episodes: expected an integer"),
        (["eval", "x", "--seed", "-1"], "--seed"),
        (["sweep", "x.toml", "--max-trials", "-1"], "--max-trials: must be >= 0"),
        (["sweep", "x.toml", "--workers", "0"], "--workers: must be in [1, 4096]"),
        (["ablate", "dqn", "--env", "CartPole-v1", "--steps", "9", "--seeds", "0"], "--seeds"),
        (["ablate", "dqn", "--env", "CartPole-v1", "--steps", "-9"], "--steps: must be >= 1"),
        (["plot", "x", "--smooth", "0"], "--smooth: must be >= 1"),
        (
            ["train", "ppo", "--env", "CartPole-v1", "--steps", "64", "--set", "n_envs=10**9"],
            "n_envs must be an integer",
        ),
        (
            ["train", "ppo", "--env", "CartPole-v1", "--steps", "64", "--set", "n_envs=1000000000"],
            "n_envs must be in [1, 1024]; got 1000000000",
        ),  # it made envs until the OOM killer came
        (
            ["train", "dqn", "--env", "CartPole-v1", "--steps", "64", "--set", "n_envs=5000"],
            "n_envs must be in [1, 1024]; got 5000",
        ),
        ([*TRAIN, "--episodes", "1", "--set", "max_episode_steps=1e300"], "max_episode_steps"),
        ([*TRAIN, "--episodes", "1", "--set", "log_every=" + "9" * 30], "log_every"),
        ([*TRAIN, "--episodes", "1", "--set", "seed=4294967296"], "seed must be an integer in"),
        ([*TRAIN, "--episodes", "1", "--set", "q_init=nan"], "q_init must be a finite number"),
        ([*TRAIN, "--episodes", "1", "--set", "q_init=1e999"], "q_init must be a finite number"),
        ([*TRAIN, "--episodes", "1", "--set", "log_every=" + "1" * 5000], "log_every"),
    ],
)
def test_values_out_of_bounds_are_refused_by_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    assert main([*argv, "--out", str(tmp_path / "run")] if argv[0] == "train" else argv) == 2
    assert needle in one_error(capsys)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ('alpha = "fast"', "alpha must be a number; got 'fast'"),
        ("alpha = [0.5]", "alpha must be a number"),
        ("epsilon = {a = 1}", "epsilon must be a number"),
        ("max_episode_steps = 1.5", "max_episode_steps must be an integer; got 1.5"),
        ("max_episode_steps = 1e300", "max_episode_steps must be an integer"),
        ("log_every = 99999999999999999999", "log_every"),
        ("q_init = inf", "q_init must be a finite number"),
        ("seed = -1", "seed must be an integer in [0, 4294967295]"),
        ("tie_break = 3", "tie_break must be one of"),
    ],
)
def test_toml_configs_with_wrong_types_name_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, needle: str
) -> None:
    conf = tmp_path / "c.toml"
    conf.write_text("[q-learning]\n" + body + "\n")
    out = tmp_path / "run"
    assert main([*TRAIN, "--episodes", "1", "--config", str(conf), "--out", str(out)]) == 2
    assert needle in one_error(capsys)
    assert not out.exists()


def test_config_reading_refuses_bad_text(tmp_path: Path) -> None:
    from markovrl.config import load_toml

    p = tmp_path / "c.toml"
    p.write_bytes(b"alpha = 0.5\n\xff\n")
    with pytest.raises(ConfigError, match=rf"{p} is not UTF-8"):
        load_toml(p)
    p.write_bytes("\ufeffalpha = 0.5\n".encode())  # a BOM is not part of the text
    assert load_toml(p) == {"alpha": 0.5}


# --------------------------------------------------------------------------- files
@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_written_files_follow_the_umask(tmp_path: Path, mask: int) -> None:
    old = os.umask(mask)
    try:
        assert main([*TRAIN, "--episodes", "2", "--out", str(tmp_path / "run")]) == 0
    finally:
        os.umask(old)
    run = tmp_path / "run"
    modes = {
        p.relative_to(run).as_posix(): stat.S_IMODE(p.stat().st_mode)
        for p in [run, *run.rglob("*")]
    }
    for name in ("config.toml", "summary.json", "metrics.csv", "checkpoint/state.json"):
        assert modes[name] == 0o666 & ~mask, (name, oct(modes[name]))
    assert modes["checkpoint"] == 0o777 & ~mask
    assert set(modes.values()) <= {0o666 & ~mask, 0o777 & ~mask}


# --------------------------------------------------------------------------- processes
def _children(pid: int) -> list[int]:
    import psutil

    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_sweep_workers_exit_when_their_driver_is_killed(tmp_path: Path) -> None:
    pytest.importorskip("psutil")
    sweep_file = tmp_path / "long.toml"
    sweep_file.write_text(
        textwrap.dedent(
            f"""
            algo = "q-learning"
            env = "{GRIDMAZE}"
            episodes = 100000000
            seeds = [0, 1]
            """
        )
    )
    driver = subprocess.Popen(
        [*PYTHON_M, "sweep", str(sweep_file), "--workers", "2", "--out", str(tmp_path / "sw")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        kids: list[int] = []
        while time.monotonic() < deadline and len(kids) < 3:  # 2 workers + resource tracker
            time.sleep(0.2)
            kids = _children(driver.pid)
        assert len(kids) >= 3, kids
        time.sleep(1.0)
    finally:
        driver.kill()
        driver.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    alive = [k for k in kids if _alive(k)]
    for k in alive:  # do not leave them behind if the check fails
        os.kill(k, 9)
    assert not alive, f"{len(alive)} of {len(kids)} sweep processes outlived their driver"


def test_an_address_that_speaks_grpc_but_is_no_ray_fails_fast(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("ray")
    grpc = pytest.importorskip("grpc")
    from concurrent import futures

    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(f'algo = "q-learning"\nenv = "{GRIDMAZE}"\nepisodes = 2\n')
    sweep_args = ["sweep", str(sweep_file), "--out", str(tmp_path / "sw")]
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=1))
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    try:
        t0 = time.perf_counter()
        code = main([*sweep_args, "--backend", "ray", "--address", f"127.0.0.1:{port}", "--quiet"])
        seconds = time.perf_counter() - t0
    finally:
        server.stop(0)
    assert code == 2 and seconds < 5.0
    assert "not as a Ray GCS" in one_error(capsys)
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize(
    ("name", "data", "says"),
    [
        ("config.toml", b"[run]\nalgo = '\xff'\n", "is not UTF-8 text (byte 0xff"),
        ("summary.json", b"{not json", "is not a JSON summary"),
        ("summary.json", b"[1, 2]", "is not a JSON object"),
    ],
)
def test_a_damaged_run_folder_file_is_named(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    run_folder: Path,
    name: str,
    data: bytes,
    says: str,
) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_folder, run)
    (run / name).write_bytes(data)
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "5", "--quiet"]) == 2
    err = one_error(capsys)
    assert str(run / name) in err and says in err, err


@pytest.mark.parametrize("entry", ["metrics.csv", "checkpoint", "tensorboard", ".lock"])
def test_a_link_in_a_run_folder_is_refused_before_a_resume_writes_through_it(
    entry: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a run folder from elsewhere whose metrics.csv (checkpoint, event folder, lock file)
    # is a link: a resume would append rows, write a checkpoint or a pid where it points
    run = tmp_path / "run"
    assert main([*TRAIN, "--episodes", "50", "--seed", "1", "--out", str(run)]) == 0
    capsys.readouterr()
    victim = tmp_path / "victim"
    real = run / entry
    if real.exists():
        real.rename(victim)
    else:
        victim.write_text("someone's file\n")

    def snapshot() -> dict[str, bytes]:
        files = sorted(victim.rglob("*")) if victim.is_dir() else [victim]
        return {str(p): p.read_bytes() for p in files if p.is_file()}

    before = snapshot()
    real.symlink_to(victim)
    kept = (run / "checkpoint").resolve()
    counters = json.loads((kept / "state.json").read_text())["state"]["episodes_done"]
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "100"]) == 2
    err = one_error(capsys)
    assert f"{real}" in err and "symbolic link" in err
    assert snapshot() == before
    assert json.loads((kept / "state.json").read_text())["state"]["episodes_done"] == counters


def test_a_run_is_never_put_inside_a_checkpoint_nor_trained_where_it_cannot_save(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # --out inside a checkpoint folder made that checkpoint unsavable; a resume of that run
    # then trained its whole budget and failed at the save, losing the work
    run = tmp_path / "run"
    assert main([*TRAIN, "--episodes", "50", "--seed", "1", "--out", str(run)]) == 0
    capsys.readouterr()
    inner = run / "checkpoint" / "inner"
    assert main([*TRAIN, "--episodes", "5", "--out", str(inner)]) == 2
    assert "lies inside the checkpoint" in one_error(capsys)
    assert not inner.exists()
    (run / "checkpoint" / "notes.txt").write_text("mine\n")
    rows = (run / "metrics.csv").read_bytes()
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "100"]) == 2
    assert "holds notes.txt, so it is not a checkpoint folder" in one_error(capsys)
    assert (run / "metrics.csv").read_bytes() == rows  # refused before any training
    assert (run / "checkpoint" / "notes.txt").read_text() == "mine\n"
