"""Figures: each renders what a person would look for (axes, lines, bands, no empty panel)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from markovrl import plots


def _png_size(path):
    with Image.open(path) as im:
        return im.size


def test_mean_and_band_of_identical_runs_has_zero_width():
    x = np.arange(10.0)
    grid, mean, half = plots.mean_and_band([(x, x**2), (x, x**2), (x, x**2)])
    np.testing.assert_allclose(mean, np.interp(grid, x, x**2))
    np.testing.assert_allclose(half, 0.0, atol=1e-12)


def test_band_covers_the_spread_of_seeds():
    x = np.arange(5.0)
    runs = [(x, np.full(5, v)) for v in (0.0, 1.0, 2.0)]
    _, mean, half = plots.mean_and_band(runs)
    np.testing.assert_allclose(mean, 1.0)
    # t(0.975, 2) * s / sqrt(3) with s = 1
    np.testing.assert_allclose(half, 4.302652729911275 / np.sqrt(3), rtol=1e-6)


def test_learning_curves_figure(tmp_path):
    x = np.linspace(0, 1000, 50)
    rng = np.random.default_rng(0)
    groups = {
        "dqn": [(x, np.sqrt(x) + rng.normal(size=50)) for _ in range(3)],
        "no target": [(x, np.sqrt(x) / 2 + rng.normal(size=50)) for _ in range(3)],
    }
    fig = plots.learning_curves(groups, tmp_path / "lc.png", threshold=20.0)
    ax = fig.axes[0]
    assert len(ax.lines) == 3  # two means and the threshold
    assert len(ax.collections) == 2  # two 95% bands
    w, h = _png_size(tmp_path / "lc.png")
    assert w > 400 and h > 250


def test_value_heatmap_has_an_arrow_per_cell(tmp_path):
    v = np.arange(25.0)
    acts = np.full(25, 3)
    fig = plots.value_heatmap(v, (5, 5), acts, tmp_path / "v.png", labels={6: "B", 24: "G"})
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert len(texts) == 25
    assert texts.count("→") == 23 and "B" in texts and "G" in texts
    assert fig.axes[0].images[0].get_array().shape == (5, 5)
    assert (tmp_path / "v.png").stat().st_size > 1000


def test_q_table_panels_one_per_action(tmp_path):
    q = np.random.default_rng(1).normal(size=(25, 4))
    fig = plots.q_table_heatmaps(q, (5, 5), out=tmp_path / "q.png")
    panels = [ax for ax in fig.axes if ax.images]
    assert len(panels) == 4
    for a, ax in enumerate(panels):
        np.testing.assert_allclose(ax.images[0].get_array(), q[:, a].reshape(5, 5))


def test_residual_figure_is_log_scale(tmp_path):
    res = 0.9 ** np.arange(1, 40)
    fig = plots.residual_and_values(
        res, np.arange(25.0), (5, 5), np.zeros(25, int), tmp_path / "r.png", threshold=1e-3
    )
    assert fig.axes[0].get_yscale() == "log"
    assert len(fig.axes[0].lines[0].get_xdata()) == res.size


def test_seeds_logged_at_the_same_steps_are_averaged_step_by_step():
    x = np.array([0.0, 10.0, 30.0])
    grid, mean, half = plots.mean_and_band(
        [(x, np.array([0.0, 1.0, 2.0])), (x, np.array([2.0, 3.0, 4.0]))]
    )
    np.testing.assert_array_equal(grid, x)
    np.testing.assert_allclose(mean, [1.0, 2.0, 3.0])
    # t(0.975, 1) * s / sqrt(2) with s = sqrt(2)
    np.testing.assert_allclose(half, 12.706204736174698, rtol=1e-6)


def test_few_seeds_keep_the_axis_on_the_data(tmp_path):
    x = np.arange(10.0)
    fig = plots.learning_curves({"a": [(x, x), (x, x + 1.0)]}, tmp_path / "lc.png")
    lo, hi = fig.axes[0].get_ylim()
    assert -2.0 < lo < 0.0 and 10.0 < hi < 12.0  # the band (t with 1 dof) would reach far past


def test_metric_panels_one_per_metric_none_empty(tmp_path):
    x = np.arange(1.0, 21.0)
    groups = {
        "q_error_inf": {"q-learning": [(x, 1000 * 0.8**x)]},
        "epsilon": {"q-learning": [(x, np.full(20, 0.1))]},
        "loss": {"dqn": [(x, 1 + 0 * x)], "ppo": [(x, 2 + 0 * x)]},
        "steps_per_second": {"dqn": [(x, 500 + x)]},
    }
    fig = plots.metric_panels(groups, tmp_path / "m.png")
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in shown] == list(groups)
    assert all(ax.lines for ax in shown)
    assert shown[0].get_yscale() == "log"  # ||Q - Q*|| falls over decades
    assert shown[1].get_yscale() == "linear"
    assert len(shown[2].lines) == 2 and shown[2].get_legend() is None  # legend on panel 0 only
    w, h = _png_size(tmp_path / "m.png")
    assert w > 3 * h / 2 * 0.9  # 3 panels wide, 2 high


def test_returns_figure_matches_the_recursion(tmp_path):
    from markovrl.mdp import discounted_return

    r = np.array([1.0, 1.0, -100.0])
    g = discounted_return(r, 0.9)
    fig = plots.returns_along_trajectories({"walk": (r, g)}, 0.9, tmp_path / "g.png")
    ax = fig.axes[0]
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [1 + 0.9 * (1 - 90.0), 1 - 90.0, -100.0])
    assert len(ax.patches) == 3  # one bar per reward
    assert "G_0 = -79.1" in ax.get_title()


def test_exact_zero_residual_is_marked_not_plotted_as_a_tiny_number(tmp_path):
    res = np.array([1000.0, 900.0, 810.0, 0.0])
    fig = plots.residual_and_values(res, np.arange(4.0), None, out=tmp_path / "r.png")
    ax = fig.axes[0]
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), res[:3])
    assert ax.get_ylim()[0] > 1.0  # the axis is not stretched down to 1e-300
    assert "change exactly 0" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_value_heatmap_without_policy_writes_values_and_reads_on_bright_cells(tmp_path):
    v = np.array([-50.0, 0.0, 18.5, 300.0])
    fig = plots.value_heatmap(v, (2, 2), None, tmp_path / "v.png", labels={1: "B"})
    texts = {t.get_text(): t.get_color() for t in fig.axes[0].texts}
    assert set(texts) == {"-50", "B", "18.5", "300"}
    assert texts["300"] == "black" and texts["-50"] == "white"


def test_chain_diagram_has_an_edge_per_nonzero_entry(tmp_path):
    from markovrl.markov import MarkovChain

    P = np.array([[0.25, 0.5, 0.25], [1 / 3, 0.0, 2 / 3], [0.5, 0.0, 0.5]])
    chain = MarkovChain(P, states=[1, 2, 3])
    fig = plots.chain_diagram(chain, tmp_path / "c.png")
    ax = fig.axes[0]
    labels = sorted(t.get_text() for t in ax.texts if "/" in t.get_text())
    assert labels == sorted(["1/4", "1/2", "1/4", "1/3", "2/3", "1/2", "1/2"])
    assert sorted(t.get_text() for t in ax.texts if t.get_text() in {"1", "2", "3"}) == [
        "1",
        "2",
        "3",
    ]
    w, h = _png_size(tmp_path / "c.png")
    assert 250 < w < 1000 and 250 < h < 1000


def test_bands_are_clipped_to_the_range_of_their_quantity():
    mean = np.array([2.0, 5.0, 0.5])
    half = np.array([3.0, 1.0, 0.8])
    lo, hi = plots.clipped_band("mean_length", mean, half)
    np.testing.assert_array_equal(lo, [0.0, 4.0, 0.0])  # a length is never negative
    np.testing.assert_array_equal(hi, [5.0, 6.0, 1.3])
    lo, hi = plots.clipped_band("train/epsilon", mean / 10, half / 10)  # prefixed names too
    assert lo.min() >= 0.0 and hi.max() <= 1.0
    lo, hi = plots.clipped_band("v_greedy_s0", mean, half)  # a value may be negative
    np.testing.assert_array_equal(lo, mean - half)


def test_metric_panels_have_y_labels_and_no_band_below_zero(tmp_path):
    x = np.arange(1.0, 11.0)
    lengths = [(x, np.full(10, 1.0)), (x, np.full(10, 2.0)), (x, np.full(10, 40.0))]
    groups = {
        "mean_length": {"q-learning": lengths},
        "greedy_gap": {"q-learning": [(x, np.zeros(10)), (x, np.zeros(10)), (x, 400 / x)]},
        "some_new_column": {"q-learning": [(x, x)]},
    }
    fig = plots.metric_panels(groups, tmp_path / "m.png")
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_ylabel() for ax in shown] == [
        "steps per episode",
        "V*(s0) - V_greedy(s0)",
        "some new column",
    ]
    for ax in shown[:2]:
        (band,) = ax.collections
        # the t-interval over 3 seeds (1, 2, 40) reaches about -37; the band stops at 0
        assert min(p.vertices[:, 1].min() for p in band.get_paths()) == 0.0


def test_legends_sit_outside_the_data(tmp_path):
    x = np.linspace(0, 1000, 40)
    groups = {f"variant {i}": [(x, x * i), (x, x * i + 5)] for i in range(4)}
    fig = plots.learning_curves(groups, tmp_path / "lc.png")
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    assert not legend.overlaps(ax.get_window_extent())
    fig = plots.metric_panels({"loss": groups, "epsilon": groups}, tmp_path / "m.png")
    fig.canvas.draw()
    (legend,) = fig.legends
    for ax in fig.axes:
        if ax.get_visible():
            assert not legend.get_window_extent().overlaps(ax.get_window_extent())


def test_chain_diagram_loops_are_arrows_and_labels_fit(tmp_path):
    from matplotlib.patches import FancyArrowPatch

    from markovrl.markov import MarkovChain

    P = np.array([[0.25, 0.5, 0.25], [1 / 3, 0.0, 2 / 3], [0.5, 0.0, 0.5]])
    fig = plots.chain_diagram(MarkovChain(P, states=[1, 2, 3]), tmp_path / "c.png")
    ax = fig.axes[0]
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    assert len(arrows) == int((P > 0).sum())  # the two self-loops included
    assert all(type(a.get_arrowstyle()).__name__ == "CurveFilledB" for a in arrows)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    fig.canvas.draw()
    inside = ax.get_window_extent()
    for t in ax.texts:
        box = t.get_window_extent()
        assert inside.x0 <= box.x0 and box.x1 <= inside.x1, t.get_text()
        assert inside.y0 <= box.y0 and box.y1 <= inside.y1, t.get_text()
    assert x1 > x0 and y1 > y0


def test_tabular_steps_per_second_covers_the_time_between_rows(tmp_path):
    # each row's rate is over the interval since the previous row, its own work included,
    # so the rows' intervals add up to the learning time
    from markovrl import QLearning
    from markovrl.runs import Run, read_metrics

    agent = QLearning(preset="gridmaze")
    run = Run.create("q-learning", "markovrl/GridMaze-v0", out=tmp_path / "run")
    summary = agent.learn(episodes=3_000, run=run)
    run.close()
    rows = read_metrics(tmp_path / "run")
    steps = np.array([r["step"] for r in rows], dtype=float)
    rates = np.array([r["time/steps_per_second"] for r in rows])
    seconds = float(np.sum(np.diff(np.concatenate([[0.0], steps])) / rates))
    assert 0.9 * summary["learn_seconds"] <= seconds <= summary["learn_seconds"] * 1.0001
