"""``markovrl ablate dqn``: four variants, a table with intervals, JSON and a plot."""

from __future__ import annotations

import json
from pathlib import Path

from markovrl.cli import main
from markovrl.deep.ablation import variant_config
from markovrl.deep.dqn import DQNConfig


def test_variants_remove_exactly_one_thing_each() -> None:
    base = DQNConfig(batch_size=32, buffer_size=10_000)
    assert variant_config(base, True, True) == base
    no_target = variant_config(base, False, True)
    assert not no_target.target_network and no_target.buffer_size == 10_000
    no_replay = variant_config(base, True, False)
    assert no_replay.target_network and no_replay.buffer_size == 32  # the latest batch only


def test_ablate_writes_table_json_and_plot(tmp_path: Path, capsys) -> None:
    out = tmp_path / "abl"
    rc = main(
        [
            "ablate",
            "dqn",
            "--env",
            "CartPole-v1",
            "--seeds",
            "2",
            "--steps",
            "400",
            "--set",
            "learning_starts=100",
            "--set",
            "train_freq=50",
            "--set",
            "gradient_steps=10",
            "--set",
            "net_arch=[16]",
            "--eval-every",
            "200",
            "--eval-episodes",
            "2",
            "--out",
            str(out),
            "--json",
            "--quiet",
        ]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert [v["variant"] for v in result["variants"]] == [
        "replay + target network",
        "replay, no target network",
        "target network, no replay",
        "neither",
    ]
    for v in result["variants"]:
        lo, hi = v["ci95"]
        assert len(v["final_returns"]) == 2 and lo <= v["mean_final_return"] <= hi
        assert all(r["final_return"] >= 8 for r in v["runs"])  # CartPole pays 1 per step
        assert [c[0] for c in v["runs"][0]["curve"]] == [200, 400]
    assert result["preset"] == "cartpole"  # the preset whose env is --env: batch 64
    assert (out / "ablation.png").stat().st_size > 1000
    assert "| neither | no | no (last 64) |" in (out / "ablation.md").read_text()


def test_ablate_refuses_learning_starts_beyond_the_run(capsys) -> None:
    rc = main(["ablate", "dqn", "--env", "CartPole-v1", "--steps", "500", "--preset", "cartpole"])
    assert (
        rc == 2 and "learning_starts 1000 is beyond the run of 500 steps" in capsys.readouterr().err
    )


TINY = ["--seeds", "1", "--steps", "300", "--set", "learning_starts=100", "--set", "train_freq=50"]
TINY += ["--set", "gradient_steps=5", "--set", "net_arch=[8]", "--eval-episodes", "1", "--quiet"]


def test_an_earlier_ablation_is_kept_unless_forced(tmp_path: Path, capsys) -> None:
    out = tmp_path / "abl"
    argv = ["ablate", "dqn", "--env", "CartPole-v1", *TINY, "--out", str(out)]
    assert main(argv) == 0
    first = (out / "ablation.json").read_bytes()
    capsys.readouterr()
    assert main(argv) == 2  # refused before any training: the first results stay
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already holds a markovrl ablation" in err and "--force" in err
    assert (out / "ablation.json").read_bytes() == first
    assert main([*argv, "--force"]) == 0
    assert json.loads((out / "ablation.json").read_text())["variants"]


def test_a_folder_of_something_else_is_never_replaced(tmp_path: Path, capsys) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    argv = ["ablate", "dqn", "--env", "CartPole-v1", *TINY, "--out", str(tmp_path), "--force"]
    assert main(argv) == 2
    assert "is not a markovrl ablation folder" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_compiled_loop_ablation_on_minatar_breakout(tmp_path: Path, capsys) -> None:
    """``--loop compiled``: the four variants through the compiled MinAtar loop, each run's
    greedy evaluations at every --eval-every steps, the last one the final return."""
    out = tmp_path / "abl"
    args = ["ablate", "dqn", "--env", "markovrl/MinAtar-Breakout-v0", "--preset", "minatar"]
    args += ["--loop", "compiled", "--seeds", "1", "--steps", "1200", "--eval-every", "600"]
    args += ["--eval-episodes", "2", "--set", "learning_starts=300", "--set", "buffer_size=600"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "ablation.json").read_text())
    assert [v["variant"] for v in data["variants"]] == [
        "replay + target network",
        "replay, no target network",
        "target network, no replay",
        "neither",
    ]
    for v in data["variants"]:
        (run,) = v["runs"]
        assert [s for s, _ in run["curve"]] == [600, 1200]
        assert run["final_return"] == run["curve"][-1][1] >= 0.0
    assert data["variants"][2]["buffer_size"] == 32


def test_compiled_loop_refuses_what_it_cannot_run(tmp_path: Path, capsys) -> None:
    base = ["ablate", "dqn", "--loop", "compiled", "--seeds", "1", "--out", str(tmp_path / "a")]
    minatar = ["--env", "markovrl/MinAtar-Breakout-v0", "--preset", "minatar"]
    cases = [
        (["--env", "CartPole-v1", "--steps", "5000"], "MinAtar-Breakout-v0"),
        ([*minatar, "--steps", "10000", "--eval-every", "3000"], "must divide --steps 10000"),
        ([*minatar, "--steps", "10000", "--set", "double_q=true"], "double_q"),
    ]
    for extra, words in cases:
        assert main([*base, *extra]) == 2
        assert words in capsys.readouterr().err
        assert not (tmp_path / "a").exists()


def test_ctrl_c_says_how_far_the_ablation_got_and_writes_nothing(tmp_path):
    import signal
    import subprocess
    import sys

    out = tmp_path / "abl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "markovrl", "ablate", "dqn", "--env", "CartPole-v1",
         "--seeds", "2", "--steps", "3000", "--out", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    assert proc.stderr is not None
    for line in proc.stderr:  # the first run is done: seven to go
        if "seed 0: final greedy return" in line:
            break
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 130
    assert "of 8 runs; an ablation is written whole, so nothing was" in err, err
    assert "Traceback" not in err and not out.exists()
