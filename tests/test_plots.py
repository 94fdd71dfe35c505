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
