"""Figures a person would rather look at than read: learning curves, values, Q-tables, residuals.

Each function draws one kind of figure with matplotlib (the non-interactive Agg backend,
so it works on a machine with no display) and, given ``out``, writes it atomically as a
PNG. Learning curves of several runs or seeds are drawn as their mean with a 95% band
(a t-interval over runs at each step, after interpolating every run onto a common step
grid). Grid values are drawn as a heat map with the greedy policy as arrows, and a
Q-table as one small heat map per action, as the text's section 4.3 tables lay it out.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from markovrl.errors import ValidationError
from markovrl.runs import atomic_write_bytes

__all__ = [
    "ARROWS_4",
    "ARROWS_8",
    "FIGURE_FORMATS",
    "RANGES",
    "YLABELS",
    "chain_diagram",
    "clipped_band",
    "figure_format",
    "learning_curves",
    "mean_and_band",
    "metric_panels",
    "performance_profiles",
    "q_table_heatmaps",
    "residual_and_values",
    "returns_along_trajectories",
    "save_figure",
    "sweep_intervals",
    "value_heatmap",
    "ylabel_for",
]

ARROWS_4 = ("↑", "↓", "←", "→")
ARROWS_8 = ("↑", "↓", "←", "→", "↗", "↘", "↙", "↖")


def _pyplot() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "cairo"):
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


#: the figure files markovrl writes, by suffix
FIGURE_FORMATS = ("png", "svg", "pdf")


def figure_format(out: str | os.PathLike[str]) -> str:
    """The format a figure file is written in: its suffix's (``.png``, ``.svg``, ``.pdf``).

    Raises:
        ValidationError: another suffix, or none (its file would hold what it does not say).
    """
    fmt = Path(out).suffix.lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise ValidationError(
            f"cannot draw to {str(out)!r}: a figure file ends in .png, .svg or .pdf"
        )
    return fmt


def save_figure(fig: Any, out: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` atomically, in the format its suffix names (:func:`figure_format`), and close it."""
    fmt = figure_format(out)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight")
    _pyplot().close(fig)
    return atomic_write_bytes(out, buf.getvalue())


def _t_quantile_975(df: int) -> float:
    try:
        from scipy.stats import t

        return float(t.ppf(0.975, df))
    except ImportError:  # pragma: no cover
        return 1.96


def mean_and_band(
    curves: Sequence[tuple[np.ndarray, np.ndarray]], points: int = 200
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95% t-interval of several ``(x, y)`` curves on their common x range.

    Runs logged at the same steps are averaged step by step; others are first
    interpolated onto ``points`` steps of their common range. Returns
    ``(x, mean, half_width)``; with one curve the half width is 0.
    """
    cleaned = []
    for x, y in curves:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() >= 1:
            order = np.argsort(x[ok])
            cleaned.append((x[ok][order], y[ok][order]))
    if not cleaned:
        return np.array([]), np.array([]), np.array([])
    if all(
        c[0].shape == cleaned[0][0].shape and np.array_equal(c[0], cleaned[0][0]) for c in cleaned
    ):
        # the runs logged at the same steps (seeds of one setting): no interpolation needed
        ys0 = np.stack([c[1] for c in cleaned])
        n0 = ys0.shape[0]
        if n0 < 2:
            return cleaned[0][0], ys0[0], np.zeros(ys0.shape[1])
        half0 = _t_quantile_975(n0 - 1) * ys0.std(axis=0, ddof=1) / math.sqrt(n0)
        return cleaned[0][0], ys0.mean(axis=0), half0
    lo = max(c[0][0] for c in cleaned)
    hi = min(c[0][-1] for c in cleaned)
    if hi <= lo:
        lo, hi = min(c[0][0] for c in cleaned), max(c[0][-1] for c in cleaned)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.stack([np.interp(grid, x, y) for x, y in cleaned])
    mean = ys.mean(axis=0)
    n = ys.shape[0]
    if n < 2:
        return grid, mean, np.zeros_like(mean)
    half = _t_quantile_975(n - 1) * ys.std(axis=0, ddof=1) / math.sqrt(n)
    return grid, mean, half


def _curve(
    runs: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str | None]:
    """The line to draw for a group: one run as logged, several as the mean with a band."""
    if len(runs) == 1:
        x = np.asarray(runs[0][0], dtype=float)
        y = np.asarray(runs[0][1], dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        half = np.zeros_like(y)
        n_points = x.size
    else:
        x, y, half = mean_and_band(runs)
        n_points = max(int(np.isfinite(np.asarray(r[1], dtype=float)).sum()) for r in runs)
    return x, y, half, ("." if n_points < 30 else None)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or y.size < window:
        return y
    kernel = np.ones(window) / window
    padded = np.concatenate([np.full(window - 1, y[0]), y])
    return np.convolve(padded, kernel, mode="valid")


#: The range each logged quantity can take (by its name after any ``train/``-style
#: prefix): a 95% band is clipped to it, so a length or a gap never reaches below zero.
RANGES: dict[str, tuple[float | None, float | None]] = {
    "mean_length": (0.0, None),
    "episode_length": (0.0, None),
    "length": (0.0, None),
    "greedy_gap": (0.0, None),
    "q_error_inf": (0.0, None),
    "epsilon": (0.0, 1.0),
    "clip_fraction": (0.0, 1.0),
    "success_rate": (0.0, 1.0),
    "steps_per_second": (0.0, None),
    "approx_kl": (0.0, None),
    "value_loss": (0.0, None),
    "explained_variance": (None, 1.0),
}

#: What each quantity's y axis measures, in the text's notation where it has one.
YLABELS: dict[str, str] = {
    "q_error_inf": "max |Q(s,a) - Q*(s,a)|",
    "greedy_gap": "V*(s0) - V_greedy(s0)",
    "v_greedy_s0": "V of the greedy policy at s0",
    "mean_q": "mean Q(s, a)",
    "epsilon": "exploration rate epsilon",
    "mean_length": "steps per episode",
    "episode_length": "steps per episode",
    "steps_per_second": "environment steps per second",
    "loss": "loss",
    "value_loss": "value loss",
    "policy_loss": "policy loss",
    "entropy": "policy entropy (nats)",
    "approx_kl": "approximate KL(old, new)",
    "clip_fraction": "fraction of ratios clipped",
    "explained_variance": "explained variance of V",
    "success_rate": "fraction of episodes",
}

_STYLES = ("-", "--", "-.", ":")


def _base_name(metric: str) -> str:
    return metric.rsplit("/", 1)[-1]


def ylabel_for(metric: str) -> str:
    """The y-axis label of a logged quantity: its meaning, else its name in words."""
    base = _base_name(metric)
    if base in YLABELS:
        return YLABELS[base]
    return metric.replace("_", " ") if " " not in metric else metric


def clipped_band(metric: str, mean: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of the band ``mean -/+ half``, clipped to the quantity's :data:`RANGES`."""
    low, high = mean - half, mean + half
    lo, hi = RANGES.get(_base_name(metric), (None, None))
    if lo is not None:
        low = np.maximum(low, lo)
    if hi is not None:
        high = np.minimum(high, hi)
    return low, high


def _draw_group(
    ax: Any,
    k: int,
    x: np.ndarray,
    mean: np.ndarray,
    band: tuple[np.ndarray, np.ndarray] | None,
    label: str,
    marker: str | None,
) -> None:
    """One group's mean line over its band: bands faint and edged, lines styled apart.

    Bands go under every line (zorder) with their edges drawn, so where two overlap both
    stay readable; each group gets its own colour and line style.
    """
    from matplotlib.colors import to_rgba

    color = f"C{k % 10}"
    if band is not None:
        ax.fill_between(
            x,
            band[0],
            band[1],
            facecolor=to_rgba(color, 0.13),
            edgecolor=to_rgba(color, 0.55),
            linewidth=0.6,
            zorder=1,
        )
    ax.plot(
        x,
        mean,
        color=color,
        ls=_STYLES[k % len(_STYLES)],
        lw=1.8,
        label=label,
        marker=marker,
        markersize=4,
        zorder=3,
    )


def _legend_below(fig: Any, ax: Any | None, n: int) -> None:
    """A legend under the plot, outside the data, so that it never covers a curve.

    With ``ax`` it belongs to that axes (below its x label); without, to the figure.
    """
    ncols = min(n, 2)
    if ax is not None:
        ax.legend(
            loc="upper center",
            bbox_to_anchor=(0.5, -0.16),
            ncols=ncols,
            fontsize=8,
            frameon=False,
        )
        return
    handles, labels = fig.axes[0].get_legend_handles_labels()
    for other in fig.axes[1:]:
        for h, lab in zip(*other.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(
            handles, labels, loc="outside lower center", ncols=ncols, fontsize=8, frameon=False
        )


def learning_curves(
    groups: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    out: str | Path | None = None,
    xlabel: str = "environment steps",
    ylabel: str = "episode return",
    title: str | None = None,
    smooth: int = 1,
    threshold: float | None = None,
) -> Any:
    """One line per group (label -> list of ``(x, y)`` runs): the mean with a 95% band."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    seen: list[np.ndarray] = []
    clipped = False
    for k, (label, runs) in enumerate(groups.items()):
        runs = [(x, _smooth(np.asarray(y, dtype=float), smooth)) for x, y in runs]
        x, mean, half, marker = _curve(runs)
        if x.size == 0:
            continue
        n = len(runs)
        band = clipped_band(ylabel, mean, half) if n > 1 else None
        _draw_group(ax, k, x, mean, band, f"{label} (n={n})" if n > 1 else label, marker)
        seen.extend(np.asarray(y, dtype=float) for _, y in runs)
        clipped = clipped or bool(n > 1 and np.any(half > 0))
    if clipped and seen:
        # with few seeds a t-interval can reach far past anything observed; keep the
        # axis on the observed runs (the band runs on past the edge)
        allv = np.concatenate(seen)
        allv = allv[np.isfinite(allv)]
        if allv.size:
            lo, hi = float(allv.min()), float(allv.max())
            if threshold is not None:
                lo, hi = min(lo, threshold), max(hi, threshold)
            pad = 0.08 * (hi - lo) if hi > lo else max(1.0, abs(hi) * 0.1)
            ax.set_ylim(lo - pad, hi + pad)
    if threshold is not None:
        ax.axhline(threshold, color="grey", linestyle="--", linewidth=1, label=f"{threshold:g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel_for(ylabel))
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    if groups:
        _legend_below(fig, ax, len(groups) + (threshold is not None))
    if out is not None:
        save_figure(fig, out)
    return fig


def _grid_axes(ax: Any, rows: int, cols: int) -> None:
    ax.set_xticks(range(cols))
    ax.set_yticks(range(rows))
    if rows > 20 or cols > 20:
        ax.set_xticks([])
        ax.set_yticks([])


def value_heatmap(
    values: np.ndarray,
    shape: tuple[int, int],
    actions: np.ndarray | None = None,
    out: str | Path | None = None,
    title: str = "V(s) and the greedy policy",
    labels: Mapping[int, str] | None = None,
    ax: Any = None,
) -> Any:
    """V as a heat map over a ``rows x cols`` grid, with greedy actions as arrows.

    ``actions`` has one action per state (0 up, 1 down, 2 left, 3 right, then the
    diagonals for 8 moves); ``labels`` marks special cells (``{6: "B", 24: "G"}``).
    Arrows are drawn only on grids of at most 40 x 40 cells. Without ``actions`` the
    value of each cell is written in it instead (grids of at most 12 x 12).
    """
    plt = _pyplot()
    rows, cols = shape
    v = np.asarray(values, dtype=float).reshape(rows, cols)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(min(8, 1.0 + 0.9 * cols), min(8, 0.6 + 0.9 * rows)))
    else:
        fig = ax.figure
    im = ax.imshow(v, cmap="viridis", origin="upper")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    small = rows <= 40 and cols <= 40
    numbers = actions is None and rows <= 12 and cols <= 12
    if small and (actions is not None or labels or numbers):
        acts = None if actions is None else np.asarray(actions).reshape(rows, cols)
        arrows = ARROWS_8 if acts is not None and int(np.max(acts)) >= 4 else ARROWS_4
        lo, hi = float(np.min(v)), float(np.max(v))
        for r in range(rows):
            for c in range(cols):
                s = r * cols + c
                text = labels.get(s) if labels else None
                if not text:
                    if acts is None:
                        if not numbers:
                            continue
                        text = f"{v[r, c]:.3g}"  # no policy to draw: write V itself
                    else:
                        text = arrows[int(acts[r, c])]
                # dark text on the bright end of viridis, white on the dark end
                bright = hi > lo and (v[r, c] - lo) / (hi - lo) > 0.6
                ax.text(
                    c,
                    r,
                    text,
                    ha="center",
                    va="center",
                    color="black" if bright else "white",
                    fontsize=12 if rows <= 10 else 7,
                    fontweight="bold",
                )
    _grid_axes(ax, rows, cols)
    ax.set_title(title)
    if own and out is not None:
        save_figure(fig, out)
    return fig


def q_table_heatmaps(
    q: np.ndarray,
    shape: tuple[int, int],
    action_names: Sequence[str] | None = None,
    out: str | Path | None = None,
    title: str = "Q(s, a), one panel per action",
    labels: Mapping[int, str] | None = None,
) -> Any:
    """The Q-table as one small heat map per action, on a shared colour scale.

    ``labels`` marks special cells in every panel (``{6: "B", 24: "G"}``).
    """
    plt = _pyplot()
    q = np.asarray(q, dtype=float)
    rows, cols = shape
    A = q.shape[1]
    names = list(action_names) if action_names else list((ARROWS_8 if A > 4 else ARROWS_4)[:A])
    ncols = min(A, 4)
    nrows = math.ceil(A / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 3.0 * nrows), squeeze=False)
    vmin, vmax = float(np.min(q)), float(np.max(q))
    im = None
    for a in range(nrows * ncols):
        ax = axes[a // ncols][a % ncols]
        if a >= A:
            ax.set_visible(False)
            continue
        im = ax.imshow(q[:, a].reshape(rows, cols), cmap="viridis", vmin=vmin, vmax=vmax)
        ax.set_title(f"a = {a} ({names[a]})")
        _grid_axes(ax, rows, cols)
        if labels and rows <= 40 and cols <= 40:
            for cell, mark in labels.items():
                r, c = divmod(int(cell), cols)
                ax.text(c, r, mark, ha="center", va="center", color="white", fontsize=9)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), fraction=0.03, pad=0.02)
    fig.suptitle(title)
    if out is not None:
        save_figure(fig, out)
    return fig


def residual_and_values(
    residuals: Sequence[float],
    values: np.ndarray,
    shape: tuple[int, int] | None,
    actions: np.ndarray | None = None,
    out: str | Path | None = None,
    threshold: float | None = None,
    labels: Mapping[int, str] | None = None,
) -> Any:
    """Value iteration's sup-norm change per sweep (log scale) beside the final V."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    res = np.asarray(residuals, dtype=float)
    sweeps = np.arange(1, res.size + 1)
    pos = res > 0
    ax1.semilogy(sweeps[pos], res[pos], marker="." if res.size < 60 else None)
    if (~pos).any():
        # a change of exactly 0 has no place on a log axis: mark it at the bottom edge
        ax1.plot(
            sweeps[~pos],
            np.full(int((~pos).sum()), 0.0),
            linestyle="none",
            marker="v",
            color="C3",
            label="change exactly 0",
            transform=ax1.get_xaxis_transform(),
            clip_on=False,
        )
    if threshold is not None:
        ax1.axhline(threshold, color="grey", linestyle="--", label="stopping threshold")
    if threshold is not None or (~pos).any():
        ax1.legend(fontsize=8)
    ax1.set_xlabel("sweep")
    ax1.set_ylabel("||V_k+1 - V_k||_inf")
    ax1.set_title("Bellman residual per sweep")
    ax1.grid(alpha=0.3, which="both")
    v = np.asarray(values, dtype=float)
    if shape is not None:
        value_heatmap(
            v,
            shape,
            actions,
            ax=ax2,
            labels=labels,
            title="V*(s) and the greedy policy" if actions is not None else "V(s)",
        )
    else:
        ax2.bar(np.arange(v.size), v)
        ax2.set_xlabel("state")
        ax2.set_ylabel("V*(s)")
        ax2.set_title("V*(s)")
    if out is not None:
        save_figure(fig, out)
    return fig


def _prob_label(p: float) -> str:
    from fractions import Fraction

    f = Fraction(p).limit_denominator(12)
    return (
        f"{f.numerator}/{f.denominator}"
        if abs(float(f) - p) < 1e-9 and f.denominator > 1
        else f"{p:.3g}"
    )


def chain_diagram(chain: Any, out: str | Path | None = None, max_states: int = 20) -> Any:
    """The state transition diagram of a Markov chain, as the text's figure in section 1.2.

    States sit on a circle; each transition ``i -> j`` with ``P[i, j] > 0`` is a curved
    arrow labelled with its probability (as a fraction when it is one), and a self-loop
    is an arrow leaving its state outwards and coming back, labelled beyond it. Returns the figure (written to ``out`` as a PNG if given).
    """
    n = int(chain.n_states)
    if n > max_states:
        from markovrl.errors import ValidationError

        raise ValidationError(
            f"a state diagram of {n} states would be unreadable (limit {max_states})"
        )
    plt = _pyplot()
    from matplotlib.patches import Circle, FancyArrowPatch

    P = chain.dense()
    fig, ax = plt.subplots(figsize=(1.6 + 1.1 * max(n, 3), 1.6 + 1.1 * max(n, 3)))
    angle = np.pi / 2 - 2 * np.pi * np.arange(n) / n
    xy = np.stack([np.cos(angle), np.sin(angle)], axis=1) * (1.0 if n > 1 else 0.0)
    r = 0.16
    label_xy: list[np.ndarray] = []  # where the self-loop labels sit (the limits hold them)
    for i in range(n):
        ax.add_patch(Circle(tuple(xy[i]), r, fc="#dbe9f6", ec="#1f4e79", lw=1.5, zorder=3))
        ax.text(*xy[i], str(chain.states[i]), ha="center", va="center", fontsize=12, zorder=4)
    for i in range(n):
        for j in range(n):
            p = float(P[i, j])
            if p <= 0:
                continue
            if i == j:
                d = xy[i] / (np.linalg.norm(xy[i]) or 1.0) if n > 1 else np.array([0.0, 1.0])
                # a loop that leaves the state and comes back to it, arrowhead at its end
                tangent = np.array([-d[1], d[0]])
                start = xy[i] + r * (np.cos(0.75) * d + np.sin(0.75) * tangent)
                end = xy[i] + r * (np.cos(0.75) * d - np.sin(0.75) * tangent)
                loop = FancyArrowPatch(
                    tuple(start),
                    tuple(end),
                    connectionstyle="arc3,rad=-2.6",
                    arrowstyle="-|>",
                    mutation_scale=12,
                    shrinkA=0,
                    shrinkB=0,
                    color="#444",
                    lw=1.0,
                    zorder=2,
                )
                ax.add_patch(loop)
                where = xy[i] + d * (r + 0.42)
                label_xy.append(where)
                ax.text(*where, _prob_label(p), ha="center", va="center", fontsize=10)
                continue
            arrow = FancyArrowPatch(
                tuple(xy[i]),
                tuple(xy[j]),
                connectionstyle="arc3,rad=0.2",
                arrowstyle="-|>",
                mutation_scale=14,
                shrinkA=r * 110,
                shrinkB=r * 110,
                color="#444",
                lw=1.0,
                zorder=1,
            )
            ax.add_patch(arrow)
            mid = (xy[i] + xy[j]) / 2
            normal = np.array([xy[j][1] - xy[i][1], xy[i][0] - xy[j][0]]) * 0.15
            ax.text(
                *(mid + normal),
                _prob_label(p),
                ha="center",
                va="center",
                fontsize=10,
                bbox={"fc": "white", "ec": "none", "pad": 0.5},
            )
    # room for every state, loop and label: the limits hold all of them with a margin
    pts = np.vstack([xy - r, xy + r, *label_xy]) if label_xy else np.vstack([xy - r, xy + r])
    margin = 0.25
    ax.set_xlim(float(pts[:, 0].min()) - margin, float(pts[:, 0].max()) + margin)
    ax.set_ylim(float(pts[:, 1].min()) - margin, float(pts[:, 1].max()) + margin)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("state transition diagram (rows 'from', columns 'to')", fontsize=10)
    if out is not None:
        save_figure(fig, out)
    return fig


def sweep_intervals(
    rows: Sequence[Mapping[str, Any]], out: str | Path | None = None, title: str = ""
) -> Any:
    """A sweep's configurations, best first: mean final return with its 95% interval, seeds as dots.

    ``rows`` are :func:`markovrl.sweep.aggregate`'s (keys ``config_id``, ``label``, ``mean``,
    ``ci_low``, ``ci_high``, ``returns``); configurations with no finished trial are left out.
    """
    plt = _pyplot()
    shown = [r for r in rows if r.get("mean") is not None]
    fig, ax = plt.subplots(figsize=(7.0, 0.9 + 0.45 * max(1, len(shown))))
    ys = np.arange(len(shown))[::-1]
    for y, r in zip(ys, shown, strict=True):
        mean = float(r["mean"])
        lo = float(r["ci_low"]) if r.get("ci_low") is not None else mean
        hi = float(r["ci_high"]) if r.get("ci_high") is not None else mean
        ax.errorbar(mean, y, xerr=[[mean - lo], [hi - mean]], fmt="o", color="C0", capsize=4)
        rets = list(r.get("returns", []))
        ax.scatter(rets, [y] * len(rets), color="C1", s=10, alpha=0.6, zorder=3)
    ax.set_yticks(ys)
    ax.set_yticklabels([f"{r['config_id']}: {r['label']}" for r in shown], fontsize=8)
    ax.set_xlabel("final greedy return (mean, 95% t-interval; dots: seeds)")
    ax.set_title(title or "sweep", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    if out is not None:
        save_figure(fig, out)
    return fig


def metric_panels(
    groups: Mapping[str, Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]]],
    out: str | Path | None = None,
    log_scale: Sequence[str] = (
        "q_error_inf",
        "loss",
        "value_loss",
        "greedy_gap",
    ),
    xlabel: str = "environment steps",
    ncols: int = 3,
    title: str | None = None,
) -> Any:
    """One small panel per metric (metric -> label -> list of ``(x, y)`` runs), mean and 95% band.

    What a run logs besides its return (``||Q - Q*||``, the loss, epsilon, steps per
    second, ...) side by side. Metrics named in ``log_scale`` whose values are all
    positive and span more than a decade get a log y axis.
    """
    plt = _pyplot()
    names = list(groups)
    n = max(1, len(names))
    ncols = min(ncols, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(4.2 * ncols, 2.9 * nrows), squeeze=False, layout="constrained"
    )
    for k in range(nrows * ncols):
        ax = axes[k // ncols][k % ncols]
        if k >= len(names):
            ax.set_visible(False)
            continue
        metric = names[k]
        drawn = [(label, len(runs), *_curve(runs)) for label, runs in groups[metric].items()]
        drawn = [d for d in drawn if d[2].size]
        lows = [float(np.min(d[3])) for d in drawn]
        highs = [float(np.max(d[3])) for d in drawn]
        # a log axis only where it helps: positive values spanning more than a decade
        log = bool(
            _base_name(metric) in log_scale
            and lows
            and min(lows) > 0
            and max(highs) > 10 * min(lows)
        )
        for g, (label, n_runs, x, mean, half, marker) in enumerate(drawn):
            band = clipped_band(metric, mean, half) if n_runs > 1 else None
            if band is not None and log:  # a log axis has no 0: stop a decade below the data
                band = (np.maximum(band[0], min(lows) / 10), band[1])
            _draw_group(ax, g, x, mean, band, label, marker)
        if log:
            ax.set_yscale("log")
        ax.set_title(metric, fontsize=10)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel(ylabel_for(metric), fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    labels = {label for metric in names for label in groups[metric]}
    if len(labels) > 1:
        _legend_below(fig, None, len(labels))
    if title:
        fig.suptitle(title)
    if out is not None:
        save_figure(fig, out)
    return fig


def returns_along_trajectories(
    episodes: Mapping[str, tuple[np.ndarray, np.ndarray]],
    gamma: float,
    out: str | Path | None = None,
) -> Any:
    """Rewards ``R_{t+1}`` (bars) and returns ``G_t`` (line) along sampled episodes, one panel each.

    ``episodes`` maps a title to ``(rewards, returns)`` of one trajectory, with
    ``rewards[t] = R_{t+1}`` and ``returns[t] = G_t`` (text section 1.3). The y axis is
    symmetric-log, so a +1 step and a +1000 goal are both visible.
    """
    plt = _pyplot()
    n = max(1, len(episodes))
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 3.6), squeeze=False, layout="constrained")
    for ax, (title, (rewards, returns)) in zip(axes[0], episodes.items(), strict=False):
        r = np.asarray(rewards, dtype=float)
        g = np.asarray(returns, dtype=float)
        t = np.arange(r.size)
        ax.bar(t, r, color="#9ecae1", label="R_{t+1}")
        ax.plot(t, g, color="#d62728", marker="o", markersize=3, label="G_t")
        ax.axhline(0.0, color="grey", linewidth=0.8)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("t")
        ax.set_title(f"{title} (gamma = {gamma:g}, G_0 = {g[0]:.4g})", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    if out is not None:
        save_figure(fig, out)
    return fig


def performance_profiles(
    taus: np.ndarray,
    curves: Mapping[str, np.ndarray],
    out: str | Path | None = None,
    title: str = "",
) -> Any:
    """Performance profiles (Agarwal et al. 2021): the fraction of runs scoring above tau.

    ``curves`` maps a label (``final``, ``best``) to the fractions at each of ``taus``
    (:func:`markovrl.stats.performance_profile`).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for label, y in curves.items():
        ax.step(taus, y, where="post", label=label)
    ax.set_xlabel("greedy return tau")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title or "performance profile", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    if out is not None:
        save_figure(fig, out)
    return fig
