"""Figures of the evaluation: normalised returns, learning curves, return variance, visit times.

Each ``plot_*`` function draws one self-contained figure (title, a one-line caption under it,
axis labels with units, a legend when there are several series), saves it as a PNG through
:func:`envs.rendering.save_figure` (atomic write), closes it and returns the saved ``Path``.
The figures mirror the paper's:

* :func:`plot_normalised_returns` -- Figs. 2 and 4, grouped bars with confidence intervals;
* :func:`plot_learning_curves` -- training curves over seeds (with :func:`read_training_csv`
  to load one seed's log and :func:`mean_band` for the numbers behind a curve);
* :func:`plot_return_variance` -- Fig. 3, variance of the truncated return vs the horizon;
* :func:`plot_cumulative_visit_times` -- Fig. 5 (right), when the i-th zone is reached;
* :func:`plot_trajectories` -- Fig. 5 (left), robot paths over an instance.

Sizes: every figure is created with an explicit ``figsize`` and :data:`DPI`, but
``save_figure`` saves with ``bbox_inches="tight"``, which crops the white margin and grows the
canvas to fit an outside legend, so the PNG is *about* ``figsize * DPI`` pixels, not exactly.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import matplotlib

# Figures are only ever written to files, never shown; Agg needs no display.
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from combrl.envs import Instance  # noqa: E402
from combrl.envs.rendering import draw_instance, save_figure  # noqa: E402

from .statistics import Interval  # noqa: E402

__all__ = [
    "BAR_FIGSIZE",
    "CURVE_FIGSIZE",
    "DPI",
    "TRAJECTORY_FIGSIZE",
    "mean_band",
    "mean_visit_times",
    "plot_cumulative_visit_times",
    "plot_learning_curves",
    "plot_normalised_returns",
    "plot_return_variance",
    "plot_trajectories",
    "read_training_csv",
]

DPI = 100
"""Resolution of every figure's PNG, in pixels per inch."""
VECTOR_FORMATS = ("pdf", "svg")
"""Every figure is also written in these formats beside its PNG (same name), for a paper."""
BAR_FIGSIZE = (7.0, 4.0)
"""Inches, for the grouped bar chart."""
CURVE_FIGSIZE = (6.0, 4.0)
"""Inches, for the line plots (learning curves, return variance, visit times)."""
TRAJECTORY_FIGSIZE = (5.0, 5.0)
"""Inches, for the top-down trajectory drawing (square: the arena is square)."""

_CAPTION_STYLE: dict[str, Any] = {"fontsize": 8, "color": "0.35"}

LAYOUT_WIDTHS = {"one-column": 3.5, "two-column": 7.0}
"""Inches: a figure's width in one column of a two-column paper, and across the whole page."""
_layout_width: float | None = None


@contextmanager
def layout(name: str | None) -> Iterator[None]:
    """Within it, every figure is drawn :data:`LAYOUT_WIDTHS` ``[name]`` inches wide, its height
    scaled in proportion and its fonts kept at their point sizes, so that it is printed at 100 % in
    that layout; ``None``: each figure's own size."""
    global _layout_width
    if name is not None and name not in LAYOUT_WIDTHS:
        raise ValueError(f"unknown layout {name!r}; choose one of {', '.join(LAYOUT_WIDTHS)}")
    before = _layout_width
    _layout_width = None if name is None else LAYOUT_WIDTHS[name]
    try:
        yield
    finally:
        _layout_width = before


def _sized(figsize: tuple[float, float]) -> tuple[float, float]:
    """``figsize`` at the layout's width (see :func:`layout`)."""
    if _layout_width is None:
        return figsize
    width, height = figsize
    return _layout_width, height * _layout_width / width


# ------------------------------------------------------------------------ helpers


def _titled(fig: Figure, ax: Axes, title: str, caption: str) -> None:
    """A bold figure title with a small grey caption line under it (as the axes title)."""
    fig.suptitle(title, fontsize=11, fontweight="bold")
    ax.set_title(caption, **_CAPTION_STYLE)


def _legend_outside(ax: Axes) -> None:
    """Legend to the right of the axes, so it never hides data; the tight bbox keeps it."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


@contextmanager
def _figure(figsize: tuple[float, float]) -> Iterator[tuple[Figure, Axes]]:
    """A new (figure, axes) pair, closed on exit whether drawing and saving succeed or not.

    Closing matters: pyplot keeps every open figure alive, and a long evaluation run draws
    many of them.
    """
    fig, ax = plt.subplots(figsize=_sized(figsize), dpi=DPI)
    try:
        yield fig, ax
    finally:
        plt.close(fig)


def _require_nonempty(mapping: Mapping, name: str) -> None:
    if not mapping:
        raise ValueError(f"{name} is empty: nothing to plot")


# ------------------------------------------------------------- normalised returns


def plot_normalised_returns(
    results: Mapping[str, Mapping[str, Interval]],
    path: str | Path,
    *,
    statistic: str = "IQM",
) -> Path:
    """Grouped bar chart of normalised returns: one group per task, one bar per method.

    Args:
        results: ``results[method][task]`` is the :class:`~evaluation.statistics.Interval`
            of the normalised return (return / best-known). A method may lack some tasks;
            its bar is then left out of that group, as is a bar whose point is not
            finite. Tasks are drawn in order of first appearance.
        path: where to write the PNG.
        statistic: the aggregate the bars show (e.g. ``"IQM"`` or ``"mean"``), for the labels.

    The whiskers span ``[low, high]``. A bootstrap percentile interval need not contain the
    point estimate, so each whisker length is clipped at zero rather than drawn negative.
    """
    _require_nonempty(results, "results")
    tasks: list[str] = []
    for per_task in results.values():
        tasks.extend(t for t in per_task if t not in tasks)
    if not tasks:
        raise ValueError("results has methods but no tasks")
    methods = list(results)
    levels = {iv.level for per_task in results.values() for iv in per_task.values()}

    with _figure(BAR_FIGSIZE) as (fig, ax):
        # The bars of a group share 80 % of the unit spacing between group centres.
        width = 0.8 / len(methods)
        centres = np.arange(len(tasks), dtype=float)
        for m, method in enumerate(methods):
            xs, heights, err_lo, err_hi = [], [], [], []
            for t, task in enumerate(tasks):
                iv = results[method].get(task)
                if iv is None or not math.isfinite(iv.point):
                    continue
                xs.append(centres[t] + (m - (len(methods) - 1) / 2) * width)
                heights.append(iv.point)
                err_lo.append(max(iv.point - iv.low, 0.0))
                err_hi.append(max(iv.high - iv.point, 0.0))
            ax.bar(
                xs,
                heights,
                width=width * 0.95,
                label=method,
                color=f"C{m % 10}",
                yerr=[err_lo, err_hi],
                capsize=3,
                error_kw={"lw": 1, "ecolor": "0.15"},
            )
        ax.axhline(1.0, ls="--", lw=1, color="0.3", label="best-known (1.0)")
        ax.set_xticks(centres, tasks)
        ax.set_xlabel("task")
        ax.set_ylabel("normalised return (return / best-known)")
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
        level_text = ", ".join(f"{lv:.0%}" for lv in sorted(levels))
        _titled(
            fig,
            ax,
            f"{statistic} normalised return per task",
            f"bars: {statistic}; whiskers: {level_text} bootstrap CI",
        )
        _legend_outside(ax)
        return save_figure(fig, path, VECTOR_FORMATS)


AGGREGATE_METRICS = ("IQM", "mean", "median", "optimality gap")
"""The panels of :func:`plot_aggregate_metrics`, in order (rliable's four)."""
PROFILE_THRESHOLDS = np.linspace(0.0, 1.0, 21)
"""The normalised scores τ at which :func:`plot_performance_profile` is evaluated."""


def plot_aggregate_metrics(results: Mapping[str, Mapping[str, Interval]], path: str | Path) -> Path:
    """rliable's aggregate-metrics figure: one panel per metric of :data:`AGGREGATE_METRICS`,
    one row per method, the point and its bootstrap interval.

    ``results[metric][method]`` is the :class:`~evaluation.statistics.Interval` of that metric
    over the method's normalised scores (higher is better, but for the optimality gap)."""
    _require_nonempty(results, "results")
    metrics = [m for m in AGGREGATE_METRICS if m in results] + [m for m in results if m not in AGGREGATE_METRICS]
    methods = list(dict.fromkeys(method for per in results.values() for method in per))
    figsize = _sized((2.4 * len(metrics), 0.45 * len(methods) + 1.4))
    fig, axes = plt.subplots(1, len(metrics), figsize=figsize, dpi=DPI)
    try:
        axes = np.atleast_1d(axes)
        for ax, metric in zip(axes, metrics, strict=True):
            for row, method in enumerate(methods):
                iv = results[metric].get(method)
                if iv is None or not math.isfinite(iv.point):
                    continue
                ax.barh(row, iv.high - iv.low, left=iv.low, height=0.6, color=f"C{row % 10}", alpha=0.75)
                ax.plot([iv.point], [row], marker="|", markersize=14, color="0.1")  # seen where the CI is 0 wide
            ax.set_title(metric, fontsize=10)
            ax.set_xlim(-0.05, 1.05)  # normalised scores and the gap both lie in [0, 1]
            ax.set_yticks(range(len(methods)), methods if ax is axes[0] else [""] * len(methods))
            ax.set_xlabel("normalised score", fontsize=8)
            ax.grid(axis="x", alpha=0.3)
            ax.invert_yaxis()
        levels = {iv.level for per in results.values() for iv in per.values()}
        fig.suptitle(
            f"Aggregate metrics of the normalised return ({', '.join(f'{lv:.0%}' for lv in sorted(levels))} "
            "bootstrap CIs; optimality gap: lower is better)",
            fontsize=10,
            y=1.02,
        )
        return save_figure(fig, path, VECTOR_FORMATS)
    finally:
        plt.close(fig)


def plot_performance_profile(
    profiles: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], path: str | Path, *, level: float = 0.90
) -> Path:
    """rliable's performance profile: for each method, the fraction of its scores above each
    normalised score τ of :data:`PROFILE_THRESHOLDS`, with its bootstrap band.

    ``profiles[method]`` is ``(fraction, low, high)``, each one value per threshold."""
    _require_nonempty(profiles, "profiles")
    with _figure(CURVE_FIGSIZE) as (fig, ax):
        for m, (method, (fraction, low, high)) in enumerate(profiles.items()):
            ax.plot(PROFILE_THRESHOLDS, fraction, color=f"C{m % 10}", label=method, lw=1.5)
            ax.fill_between(PROFILE_THRESHOLDS, low, high, color=f"C{m % 10}", alpha=0.2, lw=0)
        ax.set_xlabel("normalised return τ (return / best-known)")
        ax.set_ylabel("fraction of episodes with score > τ")
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
        _titled(fig, ax, "Performance profile", f"bands: {level:.0%} bootstrap CI over seeds and maps")
        _legend_outside(ax)
        return save_figure(fig, path, VECTOR_FORMATS)


# ----------------------------------------------------------------- learning curves


def read_training_csv(
    path: str | Path, x: str = "frames", y: str = "episode_return_mean"
) -> tuple[np.ndarray, np.ndarray]:
    """Columns ``x`` and ``y`` of a training log CSV (header row first) as float arrays.

    Rows where either cell is blank or ``nan`` are skipped: a logger writes such rows
    before the first episode has finished, and they carry no point of the curve. A file
    with a header but no usable rows gives two empty arrays.

    Raises:
        ValueError: a requested column is missing (the message names the file, the column
            and the columns present), or a cell is not a number.
    """
    path = Path(path)
    xs: list[float] = []
    ys: list[float] = []
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        columns = reader.fieldnames or []
        for column in (x, y):
            if column not in columns:
                raise ValueError(
                    f"{path}: no column {column!r} in the header (columns: {', '.join(columns) or 'none'})"
                )
        for row in reader:
            cells = (row[x], row[y])
            if any(cell is None or cell.strip() == "" for cell in cells):
                continue
            try:
                xv, yv = float(cells[0]), float(cells[1])
            except ValueError:
                raise ValueError(
                    f"{path}, line {reader.line_num}: {x}={cells[0]!r}, {y}={cells[1]!r} is not numeric"
                ) from None
            if math.isnan(xv) or math.isnan(yv):
                continue
            xs.append(xv)
            ys.append(yv)
    return np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)


def mean_band(
    seeds: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and min-max band over seeds of curves logged on different frame grids.

    Each seed's ``(frames, values)`` is linearly interpolated onto a common grid: the union
    of all seeds' frame points, restricted to ``[max of first frames, min of last frames]``,
    the range where every seed has data (extrapolating a seed past its last log point would
    invent results). Using the union keeps every logged point of every seed in range.

    Args:
        seeds: one ``(frames [T], values [T])`` pair per training seed; frames strictly
            increasing, everything finite.
    Returns:
        ``(grid, mean, low, high)``, each ``[G]``: the grid, the mean over seeds and the
        pointwise minimum and maximum over seeds.
    Raises:
        ValueError: no seeds, a malformed seed, or seeds whose frame ranges do not overlap.
    """
    if len(seeds) == 0:
        raise ValueError("no seeds: need at least one (frames, values) pair")
    checked = []
    for s, (frames, values) in enumerate(seeds):
        f = np.asarray(frames, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64)
        if f.ndim != 1 or f.shape != v.shape:
            raise ValueError(f"seed {s}: frames {f.shape} and values {v.shape} must be equal 1-D shapes")
        if f.size == 0:
            raise ValueError(f"seed {s}: no data points")
        if not (np.isfinite(f).all() and np.isfinite(v).all()):
            raise ValueError(f"seed {s}: frames and values must be finite")
        if np.any(np.diff(f) <= 0):
            raise ValueError(f"seed {s}: frames must be strictly increasing")
        checked.append((f, v))
    start = max(f[0] for f, _ in checked)
    stop = min(f[-1] for f, _ in checked)
    if start > stop:
        raise ValueError(f"the seeds' frame ranges do not overlap (latest start {start:g} > earliest end {stop:g})")
    union = np.unique(np.concatenate([f for f, _ in checked]))
    grid = union[(union >= start) & (union <= stop)]
    stacked = np.stack([np.interp(grid, f, v) for f, v in checked])  # [S, G]
    return grid, stacked.mean(axis=0), stacked.min(axis=0), stacked.max(axis=0)


def plot_learning_curves(
    curves: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    path: str | Path,
    *,
    ylabel: str = "episode return",
) -> Path:
    """Training curves: per method, the mean over seeds and a shaded min-max band.

    Args:
        curves: ``curves[method]`` is a list over training seeds of ``(frames, values)``;
            the seeds may be logged at different frames (see :func:`mean_band`).
        path: where to write the PNG.
        ylabel: what ``values`` are, with units (the x axis is always frames).

    Min-max rather than a standard deviation: with the handful of seeds a training study
    affords, the band then shows exactly the best and worst seed, with no normality assumed.
    """
    _require_nonempty(curves, "curves")
    # Every method's numbers first, so that bad input fails before any drawing.
    bands = {}
    for method, seeds in curves.items():
        try:
            bands[method] = (len(seeds), mean_band(seeds))
        except ValueError as err:
            raise ValueError(f"method {method!r}: {err}") from None
    with _figure(CURVE_FIGSIZE) as (fig, ax):
        for m, (method, (n, (grid, mean, low, high))) in enumerate(bands.items()):
            colour = f"C{m % 10}"
            label = f"{method} (mean of {n} seed{'s' if n != 1 else ''})"
            if len(grid) == 1:  # one logged point: a marker with its min-max bar, not an invisible line
                bar = [[mean[0] - low[0]], [high[0] - mean[0]]]
                ax.errorbar(grid, mean, yerr=bar, fmt="o", color=colour, capsize=4, label=label)
                continue
            ax.plot(grid, mean, color=colour, lw=1.5, label=label)
            # The band is unlabelled: the caption says what it is, once for all methods.
            ax.fill_between(grid, low, high, color=colour, alpha=0.2, lw=0)
        ax.set_xlabel("frames")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        _titled(
            fig,
            ax,
            f"Learning curves: {ylabel}",
            "line: mean over training seeds; shaded: min-max over seeds (where every seed has data)",
        )
        _legend_outside(ax)
        return save_figure(fig, path, VECTOR_FORMATS)


# ----------------------------------------------------------------- return variance


def plot_return_variance(
    variances: Mapping[float, np.ndarray],
    path: str | Path,
    *,
    over: str = "sample variance over rollouts",
) -> Path:
    """Variance of the truncated discounted return vs the horizon, one line per gamma.

    Args:
        variances: ``variances[gamma]`` is ``[T]``: entry ``h - 1`` is the variance over
            rollouts of the return truncated at horizon ``h`` (as produced by
            :func:`evaluation.statistics.return_variance_vs_horizon`).
        path: where to write the PNG.
        over: what the variance is taken over (the subtitle's first words).

    The y axis is logarithmic when every value is positive, because the variances of
    different gammas differ by orders of magnitude. Zeros (e.g. at h = 1 when the first
    reward is deterministic) have no logarithm; then the axis is symlog, linear below the
    smallest positive value, so the zeros are drawn at 0 instead of being dropped. All-zero
    data keeps a linear axis. Negative or non-finite values are rejected: a variance
    cannot be negative.
    """
    _require_nonempty(variances, "variances")
    series = {}
    for gamma, values in variances.items():
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"gamma {gamma}: expected a non-empty 1-D array, got shape {v.shape}")
        if not np.isfinite(v).all() or (v < 0).any():
            raise ValueError(f"gamma {gamma}: variances must be finite and non-negative")
        series[float(gamma)] = v
    everything = np.concatenate(list(series.values()))
    positive = everything[everything > 0]

    with _figure(CURVE_FIGSIZE) as (fig, ax):
        for m, gamma in enumerate(sorted(series, reverse=True)):
            v = series[gamma]
            ax.plot(np.arange(1, v.size + 1), v, color=f"C{m % 10}", lw=1.5, label=f"γ = {gamma:g}")
        if positive.size == everything.size:
            ax.set_yscale("log")
            scale_note = "log scale"
        elif positive.size > 0:
            ax.set_yscale("symlog", linthresh=float(positive.min()))
            scale_note = f"symlog scale, linear below {positive.min():.2g}"
        else:
            scale_note = "all variances are zero"
        ax.set_xlabel("horizon (env steps)")
        ax.set_ylabel("variance of truncated return (reward²)")
        ax.grid(alpha=0.3, which="both")
        _titled(
            fig,
            ax,
            "Variance of the discounted return vs horizon",
            f"{over} of the return truncated at h steps ({scale_note})",
        )
        _legend_outside(ax)
        return save_figure(fig, path, VECTOR_FORMATS)


# ------------------------------------------------------------------- visit times


def mean_visit_times(times: npt.ArrayLike, n_zones: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean step at which the i-th zone was entered, over the episodes that got there.

    Args:
        times: ``[episodes, n_zones]``; entry ``[e, i - 1]`` is the env step at which
            episode ``e`` entered its i-th zone, ``nan`` where it never did.
        n_zones: zones per instance (the width ``times`` must have).
    Returns:
        ``(mean [n_zones], reached [n_zones])``: the mean step (``nan`` where no episode
        reached that many zones) and how many episodes it averages.
    """
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != n_zones:
        raise ValueError(f"times must be [episodes, {n_zones}], got shape {t.shape}")
    reached = np.sum(~np.isnan(t), axis=0)
    # nansum / count rather than np.nanmean, which warns on a column no episode reached.
    mean = np.full(n_zones, np.nan)
    some = reached > 0
    mean[some] = np.nansum(t, axis=0)[some] / reached[some]
    return mean, reached


def plot_cumulative_visit_times(times: Mapping[str, np.ndarray], path: str | Path, *, n_zones: int) -> Path:
    """Mean env step at which the i-th zone is entered, for i = 1..n_zones, per method.

    Args:
        times: ``times[method]`` is ``[episodes, n_zones]`` (see :func:`mean_visit_times`).
        path: where to write the PNG.
        n_zones: zones per instance.

    Each point averages only the episodes that reached i zones, so late points can rest
    on few episodes (and are biased toward the fast ones); the legend gives how many
    episodes finished all zones. Points no episode reached are left out of the line.
    """
    _require_nonempty(times, "times")
    if n_zones < 1:
        raise ValueError(f"n_zones must be >= 1, got {n_zones}")
    stats = {}
    for method, t in times.items():
        try:
            stats[method] = (np.asarray(t).shape[0], *mean_visit_times(t, n_zones))
        except ValueError as err:
            raise ValueError(f"method {method!r}: {err}") from None
    zones = np.arange(1, n_zones + 1)
    with _figure(CURVE_FIGSIZE) as (fig, ax):
        for m, (method, (episodes, mean, reached)) in enumerate(stats.items()):
            ax.plot(
                zones,
                mean,
                marker="o",
                ms=4,
                lw=1.5,
                color=f"C{m % 10}",
                label=f"{method} ({reached[-1]}/{episodes} episodes visit all)",
            )
        ax.set_xticks(zones)
        ax.set_xlabel("zones visited")
        ax.set_ylabel("env steps")
        ax.grid(alpha=0.3)
        _titled(
            fig,
            ax,
            "When the i-th zone is reached",
            "mean env step of the i-th zone entry, over episodes that reached i zones",
        )
        _legend_outside(ax)
        return save_figure(fig, path, VECTOR_FORMATS)


# -------------------------------------------------------------------- trajectories


def plot_trajectories(
    instance: Instance,
    trajectories: Mapping[str, np.ndarray],
    path: str | Path,
    *,
    order: Sequence[int] | None = None,
    title: str | None = None,
) -> Path:
    """Top-down drawing of ``instance`` with labelled robot paths (and a planned order).

    Args:
        instance: an :class:`envs.Instance`.
        trajectories: ``{label: [T, 2] path}`` of robot (x, y) positions in metres.
        path: where to write the PNG.
        order: optionally a visiting order of zone indices, drawn as dashed legs.
        title: defaults to ``draw_instance``'s "<task>, seed <seed>".
    """
    with _figure(TRAJECTORY_FIGSIZE) as (fig, ax):
        draw_instance(instance, ax, trajectories=dict(trajectories), order=order, title=title)
        return save_figure(fig, path, VECTOR_FORMATS)
