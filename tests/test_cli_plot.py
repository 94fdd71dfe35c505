"""``markovrl plot`` on real run directories: what the figures show equals what the run logged.

Every run here is a real, short training run through the command line or
:mod:`markovrl.training`; nothing is faked. The tabular run is on the text's robot maze
(section 4.3), where the exact model gives ``Q*``, so the figures can be checked against
the learned Q-table and against ``||Q - Q*||`` as logged.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from PIL import Image

from markovrl.checkpoint import load_checkpoint
from markovrl.cli import main
from markovrl.cli.plot import draw
from markovrl.envs.layout import ARROWS
from markovrl.runs import read_metrics

MAZE = "markovrl/GridMaze-v0"


@pytest.fixture(scope="module")
def tabular_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs") / "ql"
    argv = ["train", "q-learning", "--env", MAZE, "--episodes", "500", "--seed", "0"]
    assert main([*argv, "--out", str(d), "--quiet", "--eval-episodes", "2"]) == 0
    return d


def _size(path):
    with Image.open(path) as im:
        return im.size


def _line_data(fig):
    ax = fig.axes[0]
    return [(line.get_xdata(), line.get_ydata()) for line in ax.lines]


def test_tabular_run_figures(tabular_run, tmp_path, capsys):
    assert main(["plot", str(tabular_run), "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    for name in ("learning_curve.png", "metrics.png", "values.png", "q_table.png"):
        assert (tmp_path / name).exists() and str(tmp_path / name) in printed
        w, h = _size(tmp_path / name)
        assert w > 300 and h > 250
    figs = {p.name: f for p, f in draw([str(tabular_run)], tmp_path / "again").items()}
    rows = read_metrics(tabular_run)
    # the learning curve is the logged mean return at the logged steps, point for point
    ((x, y),) = _line_data(figs["learning_curve.png"])
    np.testing.assert_array_equal(x, [r["step"] for r in rows])
    np.testing.assert_allclose(y, [r["train/episode_return"] for r in rows])
    # a panel for ||Q - Q*||, ending where the run ended, and none left empty
    panels = {ax.get_title(): ax for ax in figs["metrics.png"].axes if ax.get_visible()}
    assert "truth/q_error_inf" in panels and "truth/greedy_gap" in panels
    assert all(ax.lines for ax in panels.values())
    err = rows[-1]["truth/q_error_inf"]
    assert panels["truth/q_error_inf"].lines[0].get_ydata()[-1] == pytest.approx(err)
    # values: max_a Q as the heat map, argmax_a Q as the arrows, bombs/goal/start marked
    arrays, _ = load_checkpoint(tabular_run / "checkpoint")
    q = arrays["q"]
    ax = figs["values.png"].axes[0]
    np.testing.assert_allclose(ax.images[0].get_array(), q.max(axis=1).reshape(5, 5))
    texts = {
        (round(t.get_position()[1]), round(t.get_position()[0])): t.get_text() for t in ax.texts
    }
    assert len(texts) == 25
    for s in (6, 8, 16, 19, 22):
        assert texts[divmod(s, 5)] == "B"
    assert texts[(4, 4)] == "G"
    assert texts[(0, 0)] == "S" + ARROWS[int(np.argmax(q[0]))]
    for s in range(25):
        if s not in (0, 6, 8, 16, 19, 22, 24):
            assert texts[divmod(s, 5)] == ARROWS[int(np.argmax(q[s]))]
    # Q-table: one panel per action, each the action's column as a 5x5 grid
    qpanels = [a for a in figs["q_table.png"].axes if a.images]
    assert len(qpanels) == 4
    for a, pax in enumerate(qpanels):
        np.testing.assert_allclose(pax.images[0].get_array(), q[:, a].reshape(5, 5))


def test_up_arrow_points_up(tabular_run, tmp_path):
    """Action 0 moves to the row above (row - 1); the heat map draws row 0 at the top."""
    from markovrl.envs.layout import MOVES_4

    assert MOVES_4[0] == (-1, 0) and ARROWS[0] == "↑"
    fig = draw([str(tabular_run)], tmp_path)[tmp_path / "values.png"]
    ax = fig.axes[0]
    top, bottom = ax.get_ylim()[1], ax.get_ylim()[0]
    assert top < bottom  # row 0 is drawn above row 4


def test_half_written_metrics_still_plot(tabular_run, tmp_path):
    run = tmp_path / "killed"
    shutil.copytree(tabular_run, run)
    text = (run / "metrics.csv").read_text()
    lines = text.splitlines(keepends=True)
    keep = 1 + 7  # the header and seven complete rows
    cut = "".join(lines[:keep]) + lines[keep][: len(lines[keep]) // 2]
    (run / "metrics.csv").write_text(cut)
    figs = draw([str(run)], tmp_path / "figs")
    ((x, y),) = _line_data(figs[tmp_path / "figs" / "learning_curve.png"])
    assert len(x) == 7
    full = read_metrics(tabular_run)[:7]
    np.testing.assert_allclose(y, [r["train/episode_return"] for r in full])


def test_seeds_are_one_line_with_a_band(tmp_path):
    dirs = []
    for seed in (0, 1, 2):
        d = tmp_path / f"seed{seed}"
        argv = ["train", "q-learning", "--env", MAZE, "--episodes", "80", "--seed", str(seed)]
        assert main([*argv, "--out", str(d), "--quiet", "--eval-episodes", "1"]) == 0
        dirs.append(str(d))
    fig = draw(dirs, tmp_path / "figs")[tmp_path / "figs" / "learning_curve.png"]
    ax = fig.axes[0]
    assert len(ax.lines) == 1 and len(ax.collections) == 1  # one mean, one 95% band
    assert ax.get_legend().get_texts()[0].get_text().endswith("(n=3)")


def _one_line_error(capsys, argv, expect):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expect in err[0], err


def test_not_a_run_directory(tmp_path, capsys):
    _one_line_error(capsys, ["plot", str(tmp_path)], "is not a markovrl run directory")
    _one_line_error(capsys, ["plot", str(tmp_path / "nowhere")], "is not a folder")


def test_run_with_no_metrics_yet(tabular_run, tmp_path, capsys):
    run = tmp_path / "fresh"
    run.mkdir()
    shutil.copy(tabular_run / "config.toml", run / "config.toml")
    _one_line_error(capsys, ["plot", str(run)], "has no metrics yet")
    header = (tabular_run / "metrics.csv").read_text().splitlines()[0]
    (run / "metrics.csv").write_text(header + "\n")
    _one_line_error(capsys, ["plot", str(run)], "has no metrics yet")
    (run / "metrics.csv").write_bytes(b"\x00\xff not text")  # a file of someone else's
    _one_line_error(capsys, ["plot", str(run)], f"{run / 'metrics.csv'} is not UTF-8 text")


def test_unknown_metric_names_the_columns(tabular_run, tmp_path, capsys):
    argv = ["plot", str(tabular_run), "--out", str(tmp_path), "--metric", "nope"]
    _one_line_error(capsys, argv, "has no column 'nope'; it has train/episodes, train/epsilon")
    argv[-1] = "q_error"  # close to a tag's own name
    _one_line_error(capsys, argv, "no column 'q_error' (did you mean q_error_inf?); it has")


def test_a_metric_may_be_named_without_its_group(tabular_run, tmp_path, capsys):
    # epsilon is train/epsilon: the only column of that name, as TensorBoard's tags read
    from markovrl.cli.plot import pick_metric

    rows = read_metrics(tabular_run)
    assert pick_metric(rows, "epsilon", str(tabular_run)) == "train/epsilon"
    assert pick_metric(rows, "truth/greedy_gap", str(tabular_run)) == "truth/greedy_gap"
    assert main(["plot", str(tabular_run), "--out", str(tmp_path), "--metric", "epsilon"]) == 0


def test_sweep_directory_plots_its_trials(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'name = "tiny"\nalgo = "q-learning"\nenv = "markovrl/GridMaze-v0"\n'
        "episodes = 60\neval_episodes = 1\nseeds = [0, 1]\n\n"
        "[config]\ngamma = 0.9\n\n[grid]\nalpha = [0.1, 0.5]\n"
    )
    out = tmp_path / "sw"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    figs = draw([str(out)], tmp_path / "figs")
    ax = figs[tmp_path / "figs" / "learning_curve.png"].axes[0]
    labels = sorted(t.get_text() for t in ax.get_legend().get_texts())
    assert len(ax.lines) == 2 and len(ax.collections) == 2
    assert "alpha=0.1" in labels[0] and "alpha=0.5" in labels[1]
    assert all(label.endswith("(n=2)") for label in labels)


def _train(algo, env, steps, out, **overrides):
    from markovrl.training import resolve, train

    spec = resolve(algo, env, steps=steps, seed=0, overrides=overrides)
    return train(spec, out=out, eval_episodes=1)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("algo", "overrides", "loss"),
    [
        ("dqn", {"learning_starts": 100, "log_interval": 200, "eval_every": 400}, "train/loss"),
        ("ppo", {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2}, "train/loss"),
        ("a2c", {"n_envs": 2}, "train/loss"),
    ],
)
def test_deep_runs_plot(algo, overrides, loss, tmp_path):
    pytest.importorskip("jax")
    run = tmp_path / algo
    _train(algo, "CartPole-v1", 800, run, **overrides)  # every override is a config field
    figs = {p.name: f for p, f in draw([str(run)], tmp_path / "figs").items()}
    assert set(figs) >= {"learning_curve.png", "metrics.png"}
    assert "values.png" not in figs  # no Q-table, no grid
    rows = read_metrics(run)
    ((x, y),) = _line_data(figs["learning_curve.png"])
    col = next(c for c in ("eval/mean_return", "train/episode_return") if c in rows[0])
    want = [(r["step"], r[col]) for r in rows if not math.isnan(r[col])]
    np.testing.assert_allclose(np.c_[x, y], np.array(want))
    panels = {ax.get_title() for ax in figs["metrics.png"].axes if ax.get_visible() and ax.lines}
    assert loss in panels
    summary = json.loads((run / "summary.json").read_text())
    assert summary["run_dir"] == str(run)


def test_solve_run_plots_residuals_beside_v_star(tmp_path):
    from markovrl.envs.make import make_env
    from markovrl.planning import value_iteration

    run = tmp_path / "vi"
    assert main(["solve", MAZE, "--gamma", "0.9", "--out", str(run), "--quiet", "--json"]) == 0
    fig = draw([str(run)], tmp_path / "figs")[tmp_path / "figs" / "planning.png"]
    res = value_iteration(make_env(MAZE).unwrapped.model(0.9), tol=1e-6)
    left, right = fig.axes[0], fig.axes[1]
    assert left.get_yscale() == "log"
    positive = res.residuals[res.residuals > 0]
    np.testing.assert_allclose(left.lines[0].get_ydata(), positive)
    # with Jacobi sweeps the news of the goal travels one cell per sweep in the deterministic
    # maze; the default Gauss-Seidel sweeps carry it further each time, so they need fewer
    jac = value_iteration(make_env(MAZE).unwrapped.model(0.9), tol=1e-6, sweep="jacobi")
    jac_pos = jac.residuals[jac.residuals > 0]
    np.testing.assert_allclose(jac_pos, 1000 * 0.9 ** np.arange(jac_pos.size))
    assert positive.size < jac_pos.size
    np.testing.assert_allclose(res.V, jac.V, atol=1e-6)
    np.testing.assert_allclose(right.images[0].get_array(), res.V.reshape(5, 5))
    texts = {
        (round(t.get_position()[1]), round(t.get_position()[0])): t.get_text() for t in right.texts
    }
    assert texts[(4, 3)] == ARROWS[3] and texts[(4, 4)] == "G"


def test_policy_evaluation_run_plots_v_with_numbers(tmp_path):
    run = tmp_path / "pe"
    argv = ["solve", MAZE, "--method", "evaluate-uniform", "--gamma", "0.9", "--out", str(run)]
    assert main([*argv, "--quiet", "--json"]) == 0
    fig = draw([str(run)], tmp_path / "figs")[tmp_path / "figs" / "planning.png"]
    (ax,) = [a for a in fig.axes if a.images]
    texts = [t.get_text() for t in ax.texts]
    assert "S\n-52.7" in texts and texts.count("B") == 5 and "G" in texts
