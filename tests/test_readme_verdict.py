"""The README's verdict on flat PPO's plateau (``readme_results._plateau``): judged only from the
points past 2 M frames, on the seeds the last point has, gone only when the return climbs by more
than 10 % with intervals apart."""

from __future__ import annotations

import csv

import pytest

EARLIER = [(1_024_000, 1.68), (2_048_000, 4.27), (5_056_000, 4.276)]


def _point(frames: int, mean: float, low: float, high: float, seeds: str = "0 1 2") -> dict[str, str]:
    return {
        "method": "ppo-0.99",
        "frames": str(frames),
        "seeds": seeds,
        "eval_return_mean": str(mean),
        "ci_low": str(low),
        "ci_high": str(high),
    }


@pytest.fixture(scope="module")
def readme_results(benchmark_script):
    return benchmark_script("readme_results")


def test_no_point_past_2m_frames_cannot_judge_it(readme_results):
    text = readme_results._plateau([_point(1_024_000, 0.6, 0.5, 0.7), _point(2_048_000, 1.2, 0.6, 1.8)], EARLIER)
    assert text.startswith("cannot be judged yet") and "4.27 → 4.28" in text


def test_a_climb_with_intervals_apart_is_gone_and_a_flat_curve_is_not(readme_results):
    plateau = readme_results._plateau
    climb = [_point(2_048_000, 1.2, 0.6, 1.8), _point(5_056_000, 6.0, 5.0, 7.0)]
    assert plateau(climb, EARLIER).startswith("is gone: from 2.05 to 5.06 M frames the return goes 1.20 → 6.00")
    flat = [_point(2_048_000, 1.2, 0.6, 1.8), _point(5_056_000, 1.25, 0.7, 1.9)]
    assert plateau(flat, EARLIER).startswith("is not gone")
    overlapping = [_point(2_048_000, 1.2, 0.6, 1.8), _point(5_056_000, 1.5, 1.0, 2.0)]  # +25 %, intervals overlap
    assert plateau(overlapping, EARLIER).startswith("is not gone")


def test_a_run_on_with_fewer_seeds_is_judged_on_its_own_seeds(readme_results):
    """Seed 0 alone to 5 M against seeds 0-2 at 2 M would compare other runs: both points are made
    again over seed 0, and the verdict says which seed it read."""
    restricted = {"2048000": _point(2_048_000, 0.84, 0.7, 0.95, "0"), "5056000": _point(5_056_000, 1.0, 0.9, 1.1, "0")}
    asked = []

    def restrict(row, seeds, task):
        asked.append((row["frames"], seeds, task))
        return restricted[row["frames"]]

    # Over all three seeds 1.18 -> 1.0 reads as flat; over seed 0, 0.84 -> 1.0 is the comparison.
    points = [_point(2_048_000, 1.18, 0.6, 1.75), _point(5_056_000, 1.0, 0.9, 1.1, "0")]
    text = readme_results._plateau(points, EARLIER, restrict)
    assert asked == [("2048000", ["0"], "PointTSP"), ("5056000", ["0"], "PointTSP")]
    assert text.startswith("is not gone on seed 0 (the one run that far): from 2.05 to 5.06 M frames the return goes")
    assert "0.84 → 1.00" in text
    restricted["5056000"] = _point(5_056_000, 3.0, 2.5, 3.5, "0")
    assert readme_results._plateau(points, EARLIER, restrict, task="TimedTSP").startswith("is gone on seed 0")
    assert asked[-1] == ("5056000", ["0"], "TimedTSP")  # each task's points come from its own store


def test_a_point_restricted_to_one_seed_is_that_seeds_row(readme_results):
    """The committed study store's 2 M point over seed 1 alone has the mean the study recorded for
    seed 1's run (learning_study.csv), inside the interval made from the same episodes."""
    with open(readme_results.RESULTS / "learning_study.csv", newline="") as handle:
        recorded = next(
            float(r["eval_return_mean"])
            for r in csv.DictReader(handle)
            if (r["method"], r["learner"], r["seed"], r["frames"]) == ("ppo-0.99", "reference", "1", "2048000")
        )
    row = readme_results._restricted(_point(2_048_000, 1.18, 0.6, 1.75), ["1"], "PointTSP")
    assert row["seeds"] == "1"
    assert float(row["eval_return_mean"]) == pytest.approx(recorded)
    assert float(row["ci_low"]) < recorded < float(row["ci_high"])
    with pytest.raises(ValueError, match="lacks"):
        readme_results._restricted(_point(2_048_000, 1.18, 0.6, 1.75), ["7"], "PointTSP")
