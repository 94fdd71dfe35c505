"""``markovrl solve``: optimal values, arrows, JSON and run directories from exact models."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from markovrl import planning
from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.mdp import TabularMDP
from markovrl.policies import uniform


def solve_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:  # type: ignore[type-arg]
    assert main(["solve", *argv, "--json", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON object
    return dict(json.loads(out))


def test_frozenlake_text_shows_values_and_arrows(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["solve", "FrozenLake-v1", "--gamma", "0.9", "--quiet"]) == 0
    out = capsys.readouterr().out
    mdp = TabularMDP.from_gymnasium(gym.make("FrozenLake-v1"), 0.9)
    res = planning.value_iteration(mdp)
    assert "converged" in out and "tol-optimal" in out
    grid = [line for line in out.splitlines() if "H" in line or "G" in line]
    assert len(grid) == 3  # rows 1, 2 and 3 of the 4x4 map hold holes or the goal
    assert f"V(start state 0) = {res.V[0]:.6g}" in out
    # the greedy action of the start state (0 left in FrozenLake) is drawn first
    assert out.splitlines()[3].split()[0] == "←←↓→↑"[1:][res.actions[0]]


def test_json_matches_the_library_and_policy_iteration(capsys: pytest.CaptureFixture[str]) -> None:
    kw = '{"map_name": "8x8"}'
    vi = solve_json(capsys, "FrozenLake-v1", "--env-kwargs", kw, "--gamma", "0.95", "--tol", "1e-8")
    pi = solve_json(
        capsys,
        "FrozenLake-v1",
        "--env-kwargs",
        kw,
        "--gamma",
        "0.95",
        "--method",
        "policy-iteration",
    )
    for obj in (vi, pi):
        assert {
            "V",
            "policy",
            "iterations",
            "seconds",
            "converged",
            "residual",
            "gamma",
            "method",
        } <= set(obj)
        assert obj["converged"] is True and obj["gamma"] == 0.95 and len(obj["V"]) == 64
    assert vi["method"] == "value-iteration" and pi["method"] == "policy-iteration"
    np.testing.assert_allclose(vi["V"], pi["V"], atol=5e-9)
    mdp = TabularMDP.from_gymnasium(gym.make("FrozenLake-v1", map_name="8x8"), 0.95)
    np.testing.assert_allclose(vi["V"], planning.policy_iteration(mdp).V, atol=5e-9)


def test_evaluate_uniform_is_v_of_the_random_policy(capsys: pytest.CaptureFixture[str]) -> None:
    obj = solve_json(capsys, "CliffWalking-v1", "--gamma", "0.9", "--method", "evaluate-uniform")
    mdp = TabularMDP.from_gymnasium(gym.make("CliffWalking-v1"), 0.9)
    expected = planning.evaluate_policy(mdp, uniform(48, 4))
    np.testing.assert_allclose(obj["V"], expected, atol=1e-9)
    assert obj["V"][47] == 0.0 and min(obj["V"]) < -100  # the cliff costs -100 a fall


def test_out_writes_a_run_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    obj = solve_json(capsys, "FrozenLake-v1", "--gamma", "0.9", "--out", str(run_dir))
    assert (run_dir / "config.toml").read_text().count('method = "value-iteration"') == 1
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["iterations"] == obj["iterations"] and summary["converged"] is True
    arrays, state = load_checkpoint(run_dir / "checkpoint")
    np.testing.assert_array_equal(arrays["V"], obj["V"])
    assert arrays["Q"].shape == (16, 4) and state["method"] == "value-iteration"
    np.testing.assert_allclose(arrays["Q"].max(axis=1), arrays["V"], atol=1e-6)  # T V vs V
    assert (run_dir / "metrics.csv").read_text().count("\n") == obj["iterations"] + 1


def test_an_existing_run_is_kept_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    solve_json(capsys, "FrozenLake-v1", "--gamma", "0.9", "--out", str(run_dir))
    first = (run_dir / "summary.json").read_bytes()
    assert main(["solve", "FrozenLake-v1", "--gamma", "0.5", "--out", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "already holds a markovrl value-iteration run (markovrl solve)" in err
    assert "--resume" not in err  # solving has nothing to continue
    for argv in (["train", "q-learning", "--resume", str(run_dir)], ["report", str(run_dir)]):
        assert main(argv) == 2  # a planner's answer is neither resumed nor reported
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is a value-iteration run of markovrl solve" in err
        assert f"markovrl eval {run_dir}" in err
    assert (run_dir / "summary.json").read_bytes() == first
    solve_json(capsys, "FrozenLake-v1", "--gamma", "0.5", "--out", str(run_dir), "--force")
    assert "gamma = 0.5" in (run_dir / "config.toml").read_text()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("kept")
    assert main(["solve", "FrozenLake-v1", "--out", str(other), "--force"]) == 2
    assert "is not a markovrl run folder" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "kept"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["CartPole-v1"], "no exact model"),
        (["FrozenLake-v1", "--gamma", "1.5"], "gamma"),
        (["FrozenLake-v1", "--tol", "0"], "tol"),
        (["FrozenLake-v1", "--max-iter", "0"], "max_iter"),
        (["FrozenLake-v1", "--env-kwargs", "[1]"], "env-kwargs"),
    ],
)
def test_bad_input_is_one_line_and_status_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["solve", *argv, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


@pytest.mark.parametrize("method", ["value-iteration", "policy-iteration"])
def test_undiscounted_episodic_problems_are_solved(
    method: str, capsys: pytest.CaptureFixture[str]
) -> None:
    obj = solve_json(capsys, "FrozenLake-v1", "--gamma", "1", "--method", method)
    assert obj["converged"] is True and obj["V"][0] == pytest.approx(14 / 17, abs=1e-9)
    obj = solve_json(capsys, "CliffWalking-v1", "--gamma", "1", "--method", method)
    assert obj["V"][36] == -13.0


def test_horizon_is_backward_induction(capsys: pytest.CaptureFixture[str]) -> None:
    obj = solve_json(capsys, "FrozenLake-v1", "--gamma", "1", "--horizon", "6")
    fh = planning.backward_induction(TabularMDP.from_gymnasium(gym.make("FrozenLake-v1"), 1.0), 6)
    np.testing.assert_allclose(obj["V"], fh.V[0], atol=1e-15)
    assert obj["horizon"] == 6 and len(obj["V_by_stage"]) == 7
    # with 6 steps the goal (6 moves away) is reached only if every slip goes right: from
    # state 0 the chance is positive, and the 1-step values are 1/3 next to the goal
    assert 0 < obj["V"][0] < 14 / 17
    assert obj["V_by_stage"][5][14] == pytest.approx(1 / 3)
    assert main(["solve", "FrozenLake-v1", "--horizon", "3", "--quiet"]) == 0
    assert "horizon T=3" in capsys.readouterr().out


def test_average_criterion_and_lp(capsys: pytest.CaptureFixture[str]) -> None:
    # every policy of FrozenLake ends absorbed, or loops, at reward 0: the gain is 0
    obj = solve_json(capsys, "FrozenLake-v1", "--criterion", "average", "--tol", "1e-9")
    assert abs(obj["gain"]) <= 0.5e-9 and obj["gain_lower"] <= 0 <= obj["gain_upper"]
    lp = solve_json(capsys, "FrozenLake-v1", "--gamma", "0.9", "--method", "lp")
    vi = solve_json(capsys, "FrozenLake-v1", "--gamma", "0.9", "--tol", "1e-10")
    np.testing.assert_allclose(lp["V"], vi["V"], atol=1e-9)
    assert lp["method"] == "linear-programming"
    assert main(["solve", "FrozenLake-v1", "--horizon", "3", "--method", "lp", "--quiet"]) == 2
    assert "one method of its own" in capsys.readouterr().err


def test_auto_picks_policy_iteration_on_a_large_model_and_says_so(
    capsys: pytest.CaptureFixture[str],
) -> None:
    kw = '{"size": 120, "moves": 8}'  # 14,400 states x 8 moves: 115,200 state-action pairs
    assert main(["solve", "markovrl/Grid-v0", "--env-kwargs", kw, "--gamma", "0.9"]) == 0
    captured = capsys.readouterr()
    assert "method: policy-iteration (auto, 115,200 state-action pairs" in captured.err
    assert "policy stable after" in captured.out
    obj = solve_json(capsys, "markovrl/Grid-v0", "--env-kwargs", kw, "--gamma", "0.9")
    assert obj["method"] == "policy-iteration"
    assert main(["solve", "FrozenLake-v1", "--gamma", "0.9"]) == 0
    assert "method: value-iteration (auto, 64 state-action pairs" in capsys.readouterr().err


def test_unknown_method_lists_the_known_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["solve", "FrozenLake-v1", "--method", "magic"]) == 2
    err = capsys.readouterr().err
    assert "value-iteration" in err and "policy-iteration" in err and "evaluate-uniform" in err


def test_max_iter_reports_not_converged(capsys: pytest.CaptureFixture[str]) -> None:
    obj = solve_json(capsys, "FrozenLake-v1", "--max-iter", "3")
    assert obj["converged"] is False and obj["iterations"] == 3


def test_gridmaze_prints_values_and_arrows(capsys: pytest.CaptureFixture[str]) -> None:
    try:
        gym.make("markovrl/GridMaze-v0")
    except gym.error.Error:
        pytest.skip("markovrl/GridMaze-v0 is not registered")
    assert main(["solve", "markovrl/GridMaze-v0", "--gamma", "0.9", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "G" in out and "B" in out and any(a in out for a in "↑↓←→")


@pytest.mark.parametrize(
    ("env_id", "marks"), [("FrozenLake-v1", {"H", "G"}), ("markovrl/GridMaze-v0", {"B", "G"})]
)
def test_plot_writes_residuals_beside_the_value_heat_map(
    env_id: str, marks: set[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import matplotlib.image

    from markovrl.cli.solve import solution_figure
    from markovrl.envs.make import make_env

    png = tmp_path / "vi.png"
    obj = solve_json(capsys, env_id, "--gamma", "0.9", "--plot", str(png))
    assert obj["plot"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert matplotlib.image.imread(png).shape[1] > 600  # two panels side by side
    env = make_env(env_id)
    res = planning.value_iteration(TabularMDP.from_gymnasium(env, 0.9))
    fig = solution_figure(env, res)
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert len(panels) == 2
    assert panels[0].get_yscale() == "log"
    # the residual curve is the recorded change per sweep, ending below the threshold line
    y = panels[0].lines[0].get_ydata()
    np.testing.assert_allclose(y, res.residuals[res.residuals > 0])
    thr = [ln for ln in panels[0].lines if ln.get_label() == "stopping threshold"]
    assert thr and res.residuals[-1] < thr[0].get_ydata()[0]
    assert panels[1].images and panels[1].images[0].get_array().shape == grid_shape_of(env)
    texts = {t.get_text()[:1] for t in panels[1].texts}
    assert marks <= texts


def grid_shape_of(env: object) -> tuple[int, int]:
    from markovrl.cli.plot import grid_shape

    shape = grid_shape(env)
    assert shape is not None
    return shape


def test_plot_of_an_exact_evaluation_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["solve", "FrozenLake-v1", "--method", "evaluate-uniform", "--plot", "x.png"]
    assert main([*argv, "--quiet"]) == 2
    assert "no sweeps" in capsys.readouterr().err


def test_the_installed_command_runs() -> None:
    exe = Path(sys.executable).parent / "markovrl"
    proc = subprocess.run(
        [str(exe), "solve", "FrozenLake-v1", "--json", "--gamma", "0.9"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert obj["converged"] and len(obj["policy"]) == 16


def test_eval_plays_a_solved_greedy_policy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``markovrl eval`` of a ``solve --out`` run plays ``argmax_a Q*(s, a)``: on the
    deterministic maze the text's optimal path (seven +1 steps, then +1000); on
    FrozenLake the share of episodes that reach the goal within the 100-step limit is the
    probability the model gives, computed exactly by stepping the distribution of states
    under the policy 100 times."""
    maze = tmp_path / "maze"
    solve_json(capsys, "markovrl/GridMaze-v0", "--gamma", "0.9", "--out", str(maze))
    assert main(["eval", str(maze), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["mean_return"] == 1007.0 and obj["std_return"] == 0.0 and obj["mean_length"] == 8
    assert obj["algo"] == "value-iteration" and obj["best"] is None  # auto: a small model
    gif = tmp_path / "optimal.gif"
    assert main(["eval", str(maze), "--episodes", "1", "--record", str(gif)]) == 0
    assert "recorded 9 frames (8 steps, return 1007.00)" in capsys.readouterr().out
    assert gif.stat().st_size > 0

    lake = tmp_path / "lake"
    solve_json(capsys, "FrozenLake-v1", "--gamma", "0.9", "--out", str(lake))
    actions = load_checkpoint(lake / "checkpoint")[0]["actions"]
    model = gym.make("FrozenLake-v1").unwrapped.P
    dist = np.zeros(16)
    dist[0] = 1.0
    reached = 0.0
    for _ in range(100):
        nxt = np.zeros(16)
        for s in np.flatnonzero(dist):
            for p, s2, r, done in model[s][int(actions[s])]:
                if done:
                    reached += dist[s] * p * r  # r = 1 at the goal, 0 in a hole
                else:
                    nxt[s2] += dist[s] * p
        dist = nxt
    n = 2000
    assert main(["eval", str(lake), "--episodes", str(n), "--json"]) == 0
    played = json.loads(capsys.readouterr().out)
    sd = np.sqrt(reached * (1 - reached) / n)
    assert abs(played["mean_return"] - reached) < 4 * sd, (played["mean_return"], reached)
    assert 0.5 < reached < 0.9  # a real test: neither always nor never


def test_eval_of_a_solve_run_refuses_what_it_cannot_play(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "maze"
    solve_json(capsys, "markovrl/GridMaze-v0", "--gamma", "0.9", "--out", str(run_dir))
    conf = run_dir / "config.toml"
    text = conf.read_text()
    conf.write_text(text.replace('"markovrl/GridMaze-v0"', '"FrozenLake-v1"'))
    assert main(["eval", str(run_dir)]) == 2
    assert (
        "'actions' must be 16 integers (one per state); got int64 (25,)" in capsys.readouterr().err
    )
    conf.write_text(text.replace('"markovrl/GridMaze-v0"', '"CartPole-v1"'))
    assert main(["eval", str(run_dir)]) == 2
    assert "has no discrete states and actions" in capsys.readouterr().err
    uniform_run = tmp_path / "uniform"
    solve_json(
        capsys, "markovrl/GridMaze-v0", "--method", "evaluate-uniform", "--out", str(uniform_run)
    )
    assert main(["eval", str(uniform_run)]) == 2
    assert "holds no greedy policy to play" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("v.txt", "a figure file ends in .png, .svg or .pdf"),
        ("v", "a figure file ends in .png, .svg or .pdf"),
        (".", "is a directory"),
    ],
)
def test_a_plot_file_that_cannot_be_written_as_asked_is_refused_first(
    name: str, says: str, tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a directory was written "into" its parent after the solve ran; .txt got PNG bytes
    target = str(tmp_path / name) if name != "." else str(tmp_path)
    assert main(["solve", "FrozenLake-v1", "--plot", target]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and says in err


def test_a_plot_is_written_in_the_format_its_suffix_names(tmp_path) -> None:
    magic = {"png": b"\x89PNG", "svg": b"<?xml", "pdf": b"%PDF"}
    for fmt, head in magic.items():
        path = tmp_path / f"v.{fmt}"
        assert main(["solve", "FrozenLake-v1", "--gamma", "0.9", "--plot", str(path)]) == 0
        assert path.read_bytes().startswith(head), fmt
