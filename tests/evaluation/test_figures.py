"""Tests of evaluation.figures: every figure is written, has about the intended size, and shows
its data series (found by their colours); the pure helpers are checked against hand-worked numbers.

Image size: ``envs.rendering.save_figure`` saves with ``bbox_inches="tight"``, which trims the
white margin and widens the canvas for a legend placed outside the axes, so a PNG is only
*about* ``figsize * DPI`` pixels. The size checks therefore accept a range around that nominal
size (see ``SIZE_TOLERANCE``) instead of an exact pixel count.
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors
import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest

from combrl import envs
from combrl.evaluation import figures
from combrl.evaluation.statistics import Interval, return_variance_vs_horizon

# (lowest, highest) allowed ratio of saved pixel size to figsize * DPI, per axis. The tight
# bbox crops ~10 % of margin and an outside legend can add up to ~half the width.
SIZE_TOLERANCE = {"width": (0.6, 1.7), "height": (0.6, 1.3)}


def load(path):
    """The saved PNG as an [H, W, C] float array in [0, 1]."""
    assert path.exists(), f"{path} was not written"
    return matplotlib.image.imread(path)


def distinct_colours(image) -> int:
    return len(np.unique(image[..., :3].reshape(-1, 3).round(2), axis=0))


def pixels_of(image, colour, tol=0.03) -> int:
    """How many pixels are within ``tol`` (per channel) of a matplotlib colour spec."""
    rgb = np.array(matplotlib.colors.to_rgb(colour))
    return int(np.all(np.abs(image[..., :3] - rgb) <= tol, axis=-1).sum())


def check_png(path, figsize, *, series_colours=()):
    """The file exists, has about the nominal size, is not blank, and shows each series colour."""
    image = load(path)
    height, width = image.shape[:2]
    nominal_w, nominal_h = figsize[0] * figures.DPI, figsize[1] * figures.DPI
    lo, hi = SIZE_TOLERANCE["width"]
    assert lo * nominal_w <= width <= hi * nominal_w, (width, nominal_w)
    lo, hi = SIZE_TOLERANCE["height"]
    assert lo * nominal_h <= height <= hi * nominal_h, (height, nominal_h)
    assert distinct_colours(image) > 5
    for colour in series_colours:
        # A legend handle alone has ~50 pixels of its colour; a drawn series has hundreds.
        assert pixels_of(image, colour) >= 200, f"series colour {colour} not drawn in the axes"
    return image


# ------------------------------------------------------------- normalised returns


def test_normalised_returns_bars(tmp_path):
    results = {
        "PPO": {
            "PointTSP": Interval(0.8, 0.7, 0.9, 0.95),
            "TimedTSP": Interval(0.6, 0.5, 0.75, 0.95),
            "ColourMatch": Interval(0.4, 0.3, 0.5, 0.95),
        },
        # Missing ColourMatch, and a percentile interval that excludes its point estimate:
        # neither may break the chart.
        "SAC": {"PointTSP": Interval(0.9, 0.95, 1.0, 0.95), "TimedTSP": Interval(0.3, 0.1, 0.4, 0.95)},
    }
    out = figures.plot_normalised_returns(results, tmp_path / "sub" / "returns.png", statistic="mean")
    assert out == tmp_path / "sub" / "returns.png"
    check_png(out, figures.BAR_FIGSIZE, series_colours=["C0", "C1"])
    assert plt.get_fignums() == []


def test_normalised_returns_bars_sit_side_by_side(tmp_path):
    # Equal bars for both methods: drawn on top of each other, the first would vanish.
    same = {"PointTSP": Interval(0.7, 0.6, 0.8, 0.9), "TimedTSP": Interval(0.5, 0.4, 0.6, 0.9)}
    out = figures.plot_normalised_returns({"A": same, "B": dict(same)}, tmp_path / "same.png")
    image = check_png(out, figures.BAR_FIGSIZE, series_colours=["C0", "C1"])
    assert 0.5 < pixels_of(image, "C0") / pixels_of(image, "C1") < 2.0


def test_normalised_returns_rejects_empty(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        figures.plot_normalised_returns({}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="no tasks"):
        figures.plot_normalised_returns({"PPO": {}}, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


# ----------------------------------------------------------------- learning curves


def write_csv(path, text):
    path.write_text(text)
    return path


def test_read_training_csv(tmp_path):
    log = write_csv(
        tmp_path / "train.csv",
        "frames,episode_return_mean,loss\n"
        "0,,0.5\n"  # no episode finished yet: skipped
        "1000,1.5,0.4\n"
        "2000,nan,0.3\n"  # skipped as well
        "3000,2.5,0.2\n",
    )
    x, y = figures.read_training_csv(log)
    np.testing.assert_array_equal(x, [1000.0, 3000.0])
    np.testing.assert_array_equal(y, [1.5, 2.5])
    x, y = figures.read_training_csv(log, y="loss")
    np.testing.assert_array_equal(x, [0.0, 1000.0, 2000.0, 3000.0])
    np.testing.assert_allclose(y, [0.5, 0.4, 0.3, 0.2])


def test_read_training_csv_missing_column_names_file_and_column(tmp_path):
    log = write_csv(tmp_path / "run7.csv", "frames,loss\n0,1\n")
    with pytest.raises(ValueError, match=r"run7\.csv.*'episode_return_mean'"):
        figures.read_training_csv(log)
    with pytest.raises(ValueError, match=r"run7\.csv.*'steps'"):
        figures.read_training_csv(log, x="steps", y="loss")


def test_read_training_csv_rejects_text_cells(tmp_path):
    log = write_csv(tmp_path / "bad.csv", "frames,episode_return_mean\n0,1\n10,oops\n")
    with pytest.raises(ValueError, match=r"bad\.csv, line 3"):
        figures.read_training_csv(log)


def test_mean_band_interpolates_onto_the_common_range():
    # Seed A runs over frames 0..20, seed B over 5..25: both have data on [5, 20], and the
    # grid is the union of their points there, {5, 10, 15, 20}.
    seed_a = (np.array([0.0, 10.0, 20.0]), np.array([0.0, 10.0, 20.0]))  # value == frames
    seed_b = (np.array([5.0, 15.0, 25.0]), np.array([1.0, 1.0, 1.0]))  # constant 1
    grid, mean, low, high = figures.mean_band([seed_a, seed_b])
    np.testing.assert_array_equal(grid, [5.0, 10.0, 15.0, 20.0])
    # A interpolated: 5, 10, 15, 20; B: 1 everywhere.
    np.testing.assert_allclose(mean, [3.0, 5.5, 8.0, 10.5])
    np.testing.assert_allclose(low, [1.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(high, [5.0, 10.0, 15.0, 20.0])


def test_mean_band_of_one_seed_is_its_curve():
    frames, values = np.array([0.0, 1.0, 3.0]), np.array([2.0, -1.0, 4.0])
    grid, mean, low, high = figures.mean_band([(frames, values)])
    for got in (mean, low, high):
        np.testing.assert_array_equal(got, values)
    np.testing.assert_array_equal(grid, frames)


@pytest.mark.parametrize(
    "seeds, message",
    [
        ([], "no seeds"),
        (
            [(np.array([0.0, 1.0]), np.array([0.0, 1.0])), (np.array([2.0, 3.0]), np.array([0.0, 1.0]))],
            "do not overlap",
        ),
        ([(np.array([0.0, 2.0, 1.0]), np.array([0.0, 1.0, 2.0]))], "strictly increasing"),
        ([(np.array([0.0, 1.0]), np.array([0.0]))], "equal 1-D shapes"),
        ([(np.array([0.0, 1.0]), np.array([0.0, np.nan]))], "finite"),
    ],
)
def test_mean_band_rejects_bad_seeds(seeds, message):
    with pytest.raises(ValueError, match=message):
        figures.mean_band(seeds)


def test_learning_curves_from_csv_logs(tmp_path):
    # Two seeds per method, logged on different frame grids, read back through the CSV reader.
    rng = np.random.default_rng(0)
    curves = {}
    for method, slope in (("PPO", 1.0), ("SAC", 0.5)):
        seeds = []
        for seed, step in enumerate((1000, 1500)):
            frames = np.arange(0, 30_001, step) + 100 * seed
            returns = slope * frames / 1000 + rng.normal(0, 1, frames.size)
            rows = "".join(f"{f},{r}\n" for f, r in zip(frames, returns, strict=True))
            log = write_csv(tmp_path / f"{method}_{seed}.csv", "frames,episode_return_mean\n" + rows)
            seeds.append(figures.read_training_csv(log))
        curves[method] = seeds
    out = figures.plot_learning_curves(curves, tmp_path / "curves.png", ylabel="episode return (sum of rewards)")
    check_png(out, figures.CURVE_FIGSIZE, series_colours=["C0", "C1"])
    assert plt.get_fignums() == []


def test_a_run_with_one_logged_point_is_drawn_as_a_point_with_its_band(tmp_path):
    one = {"PPO": [(np.array([64_000.0]), np.array([3.0])), (np.array([64_000.0]), np.array([5.0]))]}
    out = figures.plot_learning_curves(one, tmp_path / "one.png")
    check_png(out, figures.CURVE_FIGSIZE, series_colours=["C0"])  # before: a blank axes (a line of one point)


def test_learning_curves_name_the_bad_method(tmp_path):
    good = [(np.array([0.0, 1.0]), np.array([0.0, 1.0]))]
    with pytest.raises(ValueError, match="'broken'.*no seeds"):
        figures.plot_learning_curves({"ok": good, "broken": []}, tmp_path / "c.png")
    assert plt.get_fignums() == []


# ----------------------------------------------------------------- return variance


def variance_inputs():
    """Realistic variances: 20 rollouts of 200 steps, random rewards after a fixed first one."""
    rewards = np.random.default_rng(1).normal(0, 1, (20, 200))
    rewards[:, 0] = 1.0  # deterministic first reward: zero variance at horizon 1
    return return_variance_vs_horizon(rewards, [0.9, 0.99, 1.0])


@pytest.mark.parametrize(
    "case",
    ["with_zero_at_h1", "all_positive", "all_zero"],
)
def test_return_variance_figure(case, tmp_path):
    variances = variance_inputs()
    if case == "all_positive":
        variances = {g: v[1:] for g, v in variances.items()}
    elif case == "all_zero":
        variances = {g: np.zeros_like(v) for g, v in variances.items()}
    out = figures.plot_return_variance(variances, tmp_path / f"{case}.png")
    # All-zero lines overlap, so only the top one (drawn last) is sure to show.
    colours = ["C2"] if case == "all_zero" else ["C0", "C1", "C2"]
    check_png(out, figures.CURVE_FIGSIZE, series_colours=colours)


@pytest.mark.parametrize("bad", [np.array([1.0, -0.1]), np.array([1.0, np.inf]), np.zeros((2, 2))])
def test_return_variance_rejects_impossible_values(bad, tmp_path):
    with pytest.raises(ValueError, match="gamma 0.99"):
        figures.plot_return_variance({0.99: bad}, tmp_path / "v.png")


# ------------------------------------------------------------------- visit times


def test_mean_visit_times_skips_nans():
    times = np.array(
        [
            [10.0, 30.0, np.nan],
            [20.0, np.nan, np.nan],
            [30.0, 50.0, np.nan],
        ]
    )
    mean, reached = figures.mean_visit_times(times, 3)
    np.testing.assert_array_equal(reached, [3, 2, 0])
    np.testing.assert_allclose(mean[:2], [20.0, 40.0])
    assert np.isnan(mean[2])


def test_cumulative_visit_times_with_nans(tmp_path):
    rng = np.random.default_rng(2)
    n_zones = 6
    steps = np.cumsum(rng.integers(20, 60, (8, n_zones)), axis=1).astype(float)
    slow = steps * 1.5
    slow[3:, 4:] = np.nan  # most slow episodes run out of time after 4 zones
    slow[:, 5] = np.nan  # and none visits all six
    out = figures.plot_cumulative_visit_times({"planner": steps, "PPO": slow}, tmp_path / "visits.png", n_zones=n_zones)
    check_png(out, figures.CURVE_FIGSIZE, series_colours=["C0", "C1"])


def test_cumulative_visit_times_checks_width(tmp_path):
    with pytest.raises(ValueError, match=r"'PPO'.*\[episodes, 6\]"):
        figures.plot_cumulative_visit_times({"PPO": np.zeros((4, 5))}, tmp_path / "v.png", n_zones=6)


# -------------------------------------------------------------------- trajectories


def random_walk(start, steps, rng):
    return start + np.cumsum(rng.normal(0, 0.05, (steps, 2)), axis=0)


def test_trajectories(tmp_path):
    instance = envs.make_instance("PointTSP", 1_000_000)
    rng = np.random.default_rng(3)
    paths = {"PPO": random_walk(instance.robot_xy, 300, rng), "planner": random_walk(instance.robot_xy, 300, rng)}
    out = figures.plot_trajectories(instance, paths, tmp_path / "paths.png", order=range(15))
    image = check_png(out, figures.TRAJECTORY_FIGSIZE, series_colours=["C0", "C1"])
    assert 0.8 < image.shape[1] / image.shape[0] < 1.25  # the arena stays square
    assert plt.get_fignums() == []


def test_a_path_that_leaves_the_arena_is_drawn_whole():
    from combrl.envs.rendering import draw_instance

    instance = envs.make_instance("PointTSP", 1_000_000)
    path = np.array([instance.robot_xy, [2.9, 0.0], [4.5, -3.8]])  # out past the east wall
    ax = draw_instance(instance, trajectories={"flat": path})
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x1 >= 4.5 and y0 <= -3.8 and x1 - x0 == pytest.approx(y1 - y0)  # still square
    plt.close("all")
    ax = draw_instance(instance, trajectories={"flat": path[:2]})
    assert ax.get_xlim() == pytest.approx((-3.2, 3.2))  # inside the arena: the arena's view
    plt.close("all")


def test_trajectories_close_the_figure_on_error(tmp_path):
    instance = envs.make_instance("PointTSP", 1_000_000)
    with pytest.raises(IndexError):
        figures.plot_trajectories(instance, {"flat": np.zeros(10)}, tmp_path / "bad.png")
    assert plt.get_fignums() == []
    assert not (tmp_path / "bad.png").exists()


def test_every_figure_has_a_pdf_and_an_svg_beside_its_png(tmp_path):
    import xml.etree.ElementTree as ElementTree

    curves = {"PPO": [(np.array([0.0, 1e6, 2e6]), np.array([0.0, 2.0, 3.0]))]}
    png = figures.plot_learning_curves(curves, tmp_path / "curves.png")
    pdf, svg = png.with_suffix(".pdf").read_bytes(), png.with_suffix(".svg")
    assert pdf.startswith(b"%PDF-") and pdf.rstrip().endswith(b"%%EOF") and len(pdf) > 1000
    root = ElementTree.parse(svg).getroot()  # parses as XML
    assert root.tag.endswith("svg") and len(list(root.iter())) > 50  # drawn, not an empty canvas


def test_a_layout_draws_figures_at_a_papers_column_widths(tmp_path):
    profile = np.linspace(1.0, 0.0, len(figures.PROFILE_THRESHOLDS))
    profiles = {"a": (profile, profile - 0.05, profile + 0.05)}
    widths = {}
    for name in ("one-column", "two-column"):
        with figures.layout(name):
            path = figures.plot_performance_profile(profiles, tmp_path / f"{name}.png")
        widths[name] = matplotlib.image.imread(path).shape[1]
    own = matplotlib.image.imread(figures.plot_performance_profile(profiles, tmp_path / "own.png")).shape[1]
    # The tight bounding box adds the outside legend, so compare the widths with each other.
    assert widths["one-column"] < 0.7 * widths["two-column"] and widths["one-column"] < own
    with pytest.raises(ValueError, match="unknown layout"):
        with figures.layout("poster"):
            pass
