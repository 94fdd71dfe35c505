"""The recorder: one greedy episode of any agent into a GIF or MP4 that plays back frame for frame."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image, ImageSequence

from markovrl.cli import main
from markovrl.errors import ConfigError
from markovrl.record import prepare_recording, record_episode


def frames_in(path: Path) -> list[np.ndarray]:
    """Every frame of a GIF or MP4 as read back by imageio (the ffmpeg plugin for MP4)."""
    with imageio.get_reader(path) as reader:
        return [np.asarray(f) for f in reader]


def frame_times(path: Path, fps: int) -> int:
    """How many frame periods (1/fps s) a file plays for.

    An MP4 has one image per period. A GIF writer merges identical consecutive frames
    into one shown for longer, so a GIF's count is its total duration over the period.
    """
    if path.suffix == ".mp4":
        return len(frames_in(path))
    with Image.open(path) as im:
        total_ms = sum(frame.info["duration"] for frame in ImageSequence.Iterator(im))
    return round(total_ms * fps / 1000)


@pytest.fixture(scope="module")
def maze_agent():
    from markovrl import QLearning

    agent = QLearning(preset="gridmaze")
    agent.learn(episodes=10_000)
    return agent


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_q_learning_records_the_optimal_path(maze_agent, tmp_path, suffix) -> None:
    env = prepare_recording(tmp_path / f"q{suffix}", "markovrl/GridMaze-v0")
    rec = record_episode(maze_agent, env, tmp_path / f"q{suffix}", seed=0)
    # the text's maze: the optimal path is 8 moves and returns 1007 undiscounted
    assert (rec.length, rec.episode_return) == (8, 1007.0)
    frames = frames_in(rec.path)
    assert len(frames) == frame_times(rec.path, rec.fps) == rec.frames == rec.length + 1
    # the first frame is the start state as the environment draws it
    env.reset(seed=0)
    first = env.render()
    if suffix == ".gif":
        np.testing.assert_array_equal(frames[0], first)
    else:  # lossy H.264: close, not equal
        assert np.abs(frames[0].astype(int) - first.astype(int)).mean() < 8


def test_dqn_records_its_greedy_episode(tmp_path) -> None:
    from markovrl import DQN

    agent = DQN("CartPole-v1", preset="cartpole")
    agent.learn(1_500)
    env = prepare_recording(tmp_path / "dqn.gif", "CartPole-v1")
    rec = record_episode(agent, env, tmp_path / "dqn.gif", seed=7)
    # the same greedy policy from the same reset seed: the evaluation's episode length
    assert rec.length == agent.evaluate(episodes=1, seed=7).mean_length
    assert frame_times(rec.path, rec.fps) == rec.frames == rec.length + 1
    assert frames_in(rec.path)[0].shape == (400, 600, 3)


@pytest.mark.parametrize("name", ["PPO", "A2C"])
def test_actor_critics_record_an_mp4(tmp_path, name) -> None:
    import markovrl

    agent = getattr(markovrl, name)(preset="cartpole")
    agent.learn(2_048)
    env = prepare_recording(tmp_path / "ac.mp4", "CartPole-v1")
    rec = record_episode(agent, env, tmp_path / "ac.mp4", seed=3)
    assert rec.length == agent.evaluate(episodes=1, seed=3).mean_length
    assert frame_times(rec.path, rec.fps) == rec.frames == rec.length + 1


class _Blind(gymnasium.Env[int, int]):
    """A real environment that has no rgb_array rendering."""

    metadata = {"render_modes": ["ansi"]}  # noqa: RUF012

    def __init__(self, render_mode: str | None = None) -> None:
        self.observation_space = gymnasium.spaces.Discrete(2)
        self.action_space = gymnasium.spaces.Discrete(2)
        self.render_mode = render_mode


def test_an_env_that_cannot_render_is_refused_by_name() -> None:
    gymnasium.register("markovrl-test/Blind-v0", entry_point=_Blind)
    try:
        with pytest.raises(ConfigError, match="markovrl-test/Blind-v0 cannot render RGB frames"):
            prepare_recording("x.gif", "markovrl-test/Blind-v0")
    finally:
        gymnasium.registry.pop("markovrl-test/Blind-v0")


def test_eval_checks_the_file_before_any_work(tmp_path, capsys) -> None:
    # a run whose checkpoint is missing: the suffix is refused first, so nothing was loaded
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text('[run]\nalgo = "q-learning"\nenv = "markovrl/GridMaze-v0"\n')
    assert main(["eval", str(run), "--record", str(tmp_path / "x.avi")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "must end in .gif or .mp4" in err


@pytest.mark.parametrize("algo", ["sarsa", "monte-carlo"])
def test_eval_records_a_trained_run(tmp_path, capsys, algo) -> None:
    out = tmp_path / "run"
    argv = ["train", algo, "--preset", "gridmaze", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    assert main(["eval", str(out), "--episodes", "1", "--record", str(tmp_path / "s.gif")]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    n = frame_times(tmp_path / "s.gif", 4)  # GridMaze renders at 4 frames per second
    assert line.startswith(f"recorded {n} frames ({n - 1} steps")


def test_a_missing_renderer_is_one_line_naming_the_extra(monkeypatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "pygame", None)  # as if pygame were not installed
    with pytest.raises(ConfigError, match=r"CartPole-v1 cannot render here .*markovrl\[record\]"):
        prepare_recording("x.gif", "CartPole-v1")


def test_nothing_is_written_into_a_checkpoint_folder(tmp_path, capsys) -> None:
    # a recording or a figure in checkpoint/ (or best/) made the run's next save refuse
    # the folder ("holds x.gif, so it is not a checkpoint folder"): the run could no
    # longer be resumed
    run = tmp_path / "run"
    argv = ["train", "q-learning", "--env", "FrozenLake-v1", "--episodes", "20", "--out", str(run)]
    assert main([*argv, "--quiet"]) == 0
    ckpt = run / "checkpoint"
    before = sorted(p.name for p in ckpt.iterdir())
    for cmd in (
        ["eval", str(run), "--record", str(ckpt / "x.gif")],
        ["plot", str(run), "--out", str(ckpt)],
        ["plot", str(run), "--out", str(ckpt / "figures")],
    ):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"inside the checkpoint {ckpt}" in err, err
    assert sorted(p.name for p in ckpt.iterdir()) == before
    assert main(["train", "q-learning", "--resume", str(run), "--episodes", "30", "--quiet"]) == 0
