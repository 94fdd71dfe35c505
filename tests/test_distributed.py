"""The Ray backend on loopback: the same trials give the same Q-tables as the local pool."""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from markovrl import sweep as sw
from markovrl.distributed import INSTALL_HINT, LocalBackend, RayBackend, check_address, import_ray
from markovrl.errors import ConfigError

sys.path.insert(0, str(Path(__file__).parent))
import test_sweep_trials as trials

ray = pytest.importorskip("ray")


def tiny_spec() -> sw.SweepSpec:
    return sw.sweep_from_mapping(
        {
            "algo": "q-learning",
            "env": "markovrl/GridMaze-v0",
            "episodes": 60,
            "eval_episodes": 3,
            "seeds": [0, 1],
            "config": {"epsilon": 0.3},
            "grid": {"alpha": [0.1, 0.5]},
        }
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ray_backend() -> RayBackend:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    backend = RayBackend(workers=2)  # joins the running instance, does not own it
    yield backend
    backend.close()
    ray.shutdown()


def q_table(run_dir: Path) -> dict[str, np.ndarray]:
    from safetensors.numpy import load_file

    return load_file(str(run_dir / "checkpoint" / "arrays.safetensors"))


@pytest.mark.slow
def test_ray_and_local_give_identical_trials(tmp_path: Path, ray_backend: RayBackend) -> None:
    s = tiny_spec()
    sw.validate(s)
    ray_state = sw.execute(sw.create_state(s, tmp_path / "ray"), ray_backend)
    with LocalBackend(2) as local:
        local_state = sw.execute(sw.create_state(s, tmp_path / "local"), local)
    assert ray_state.counts()["done"] == local_state.counts()["done"] == 4, local_state.trials[0]
    for a, b in zip(ray_state.trials, local_state.trials, strict=True):
        assert a["id"] == b["id"]
        for key in ("steps", "episodes", "mean_return"):
            assert a["result"][key] == b["result"][key]
        assert a["result"]["eval"]["returns"] == b["result"]["eval"]["returns"]
        qa, qb = (
            q_table(tmp_path / "ray" / a["run_dir"]),
            q_table(tmp_path / "local" / b["run_dir"]),
        )
        assert qa.keys() == qb.keys()
        for k in qa:
            np.testing.assert_array_equal(qa[k], qb[k])
    # different seeds really are different experiments
    assert ray_state.trials[0]["result"]["steps"] != ray_state.trials[1]["result"]["steps"]
    strip = ("label", "config_id", "params", "n", "mean", "ci_low", "ci_high", "returns", "rank")
    rows_r = [{k: r[k] for k in strip} for r in sw.aggregate(ray_state)]
    rows_l = [{k: r[k] for k in strip} for r in sw.aggregate(local_state)]
    assert rows_r == rows_l


def test_a_live_ray_address_passes_the_check(ray_backend: RayBackend) -> None:
    gcs = ray.get_runtime_context().gcs_address
    assert check_address(gcs) == gcs


def test_ray_failing_trial_is_isolated(tmp_path: Path, ray_backend: RayBackend) -> None:
    ray.cloudpickle.register_pickle_by_value(trials)  # Ray workers do not share our sys.path
    spec = sw.sweep_from_mapping(
        {
            "algo": "q-learning",
            "env": "markovrl/GridMaze-v0",
            "episodes": 10,
            "seeds": [0, 1],
            "grid": {"gamma": [0.5, 0.9]},
        }
    )
    state = sw.execute(sw.create_state(spec, tmp_path / "sw"), ray_backend, trials.crash_trial)
    status = {t["id"]: (t["status"], t["attempts"]) for t in state.trials}
    assert status == {
        "c00-seed0": ("failed", 2),
        "c00-seed1": ("failed", 2),
        "c01-seed0": ("done", 1),
        "c01-seed1": ("done", 1),
    }
    assert "simulated crash in c00-seed1" in state.trials[1]["error"]


def test_stopping_a_ray_sweep_checkpoints_its_running_trial_which_carries_on_bit_for_bit(
    tmp_path: Path, ray_backend: RayBackend
) -> None:
    # Ctrl-C on `markovrl sweep --backend ray` closes the backend with cancel: Ray cancels
    # the running task without force, which reaches the trial's run engine as SIGINT, so it
    # stops with a checkpoint (no kill); carried on, it ends as an uninterrupted trial does
    from markovrl.checkpoint import load_checkpoint

    spec = sw.sweep_from_mapping(
        {
            "algo": "q-learning",
            "env": "markovrl/GridMaze-v0",
            "steps": 1_500_000,
            "eval_episodes": 3,
            "seeds": [0],
            "config": {"backend": "generic"},
        }
    )
    state = sw.create_state(spec, tmp_path / "sw")
    trial = sw.payload(spec, state.trials[0], state.directory)
    backend = RayBackend(workers=1)  # joins the fixture's instance
    fut = backend.submit(sw.run_trial, trial)
    run_dir = Path(trial["run_dir"])
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and not (run_dir / "metrics.csv").exists():
        time.sleep(0.1)
    time.sleep(1.0)  # inside the training loop
    assert not fut.done()
    backend.close(cancel=True)
    out = fut.result(timeout=5)  # a killed task would raise here instead
    assert not out["ok"] and "training was interrupted" in out["error"]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] and summary["signal"] == "SIGINT"
    assert 0 < summary["steps_done"] < 1_500_000

    carried = sw.run_trial(trial)  # what `--resume` runs: on from the checkpoint
    assert carried["steps_done"] == 1_500_000 and not carried["interrupted"]
    ref = sw.create_state(spec, tmp_path / "ref")
    sw.run_trial(sw.payload(spec, ref.trials[0], ref.directory))
    xa, sa = load_checkpoint(run_dir / "checkpoint")
    xb, sb = load_checkpoint(tmp_path / "ref" / ref.trials[0]["run_dir"] / "checkpoint")
    assert sa == sb and xa.keys() == xb.keys()
    assert all(np.array_equal(xa[k], xb[k]) for k in xb)


def test_an_address_that_does_not_answer_is_refused_within_seconds() -> None:
    port = free_port()  # nothing listens there
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=rf"Ray address 127.0.0.1:{port} does not answer"):
        RayBackend(workers=1, address=f"127.0.0.1:{port}")
    # a port that accepts connections but never speaks gRPC: bounded by the timeout
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        addr = f"127.0.0.1:{silent.getsockname()[1]}"
        with pytest.raises(ConfigError, match=r"does not answer \(no answer within 1 s\)"):
            check_address(addr, timeout=1.0)
    assert time.perf_counter() - t0 < 5.0
    with pytest.raises(ConfigError, match="auto or HOST:PORT"):
        check_address("nonsense")


def test_missing_ray_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ConfigError) as exc:
        import_ray()
    assert INSTALL_HINT in str(exc.value)
