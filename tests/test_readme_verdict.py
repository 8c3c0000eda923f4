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
    assert plateau(climb, EARLIER).startswith(
        "is gone: from 2.05 to 5.06 M frames the return goes 1.20 [0.60, 1.80] → 6.00 [5.00, 7.00]"
    )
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
    assert text.startswith("is not gone on seed 0 (the one both points have; intervals over its maps): from 2.05 to")
    assert "0.84 [0.70, 0.95] → 1.00 [0.90, 1.10]" in text
    restricted["5056000"] = _point(5_056_000, 3.0, 2.5, 3.5, "0")
    assert readme_results._plateau(points, EARLIER, restrict, task="TimedTSP").startswith("is gone on seed 0")
    assert asked[-1] == ("5056000", ["0"], "TimedTSP")  # each task's points come from its own store


def test_the_seeds_compared_are_those_both_points_have_in_any_order(readme_results):
    asked = []

    def restrict(row, seeds, task):
        asked.append(seeds)
        return {**row, "seeds": " ".join(seeds)}

    same = [_point(2_048_000, 1.2, 0.6, 1.8, "2 0 1"), _point(5_056_000, 6.0, 5.0, 7.0, "0 1 2")]
    assert readme_results._plateau(same, EARLIER, restrict).startswith("is gone: from") and not asked
    other = [_point(2_048_000, 1.2, 0.6, 1.8, "0 1 2"), _point(5_056_000, 6.0, 5.0, 7.0, "10 2 0")]
    assert readme_results._plateau(other, EARLIER, restrict).startswith("is gone on seeds 0 2 (those both points")
    assert asked == [["0", "2"], ["0", "2"]]
    apart = [_point(2_048_000, 1.2, 0.6, 1.8, "1 2"), _point(5_056_000, 6.0, 5.0, 7.0, "0")]
    assert readme_results._plateau(apart, EARLIER, restrict).startswith("cannot be judged yet: no seed has both")


def test_a_point_restricted_to_fewer_seeds_is_made_from_their_recorded_episodes(readme_results):
    """The committed study store's 2 M point over seed 1 alone has the mean the study recorded for
    seed 1's run (learning_study.csv), with an interval over its maps alone; over seeds 0 and 2,
    the mean of theirs (5 episodes on each of the same 100 maps per seed)."""
    with open(readme_results.RESULTS / "learning_study.csv", newline="") as handle:
        recorded = {
            r["seed"]: float(r["eval_return_mean"])
            for r in csv.DictReader(handle)
            if (r["method"], r["learner"], r["frames"]) == ("ppo-0.99", "reference", "2048000")
        }
    three = _point(2_048_000, 1.18, 0.6, 1.75)
    one = readme_results._restricted(three, ["1"], "PointTSP")
    assert one["seeds"] == "1" and float(one["eval_return_mean"]) == pytest.approx(recorded["1"])
    two = readme_results._restricted(three, ["0", "2"], "PointTSP")
    assert two["seeds"] == "0 2"
    assert float(two["eval_return_mean"]) == pytest.approx((recorded["0"] + recorded["2"]) / 2)
    # Its interval is over seed 1's maps alone: it holds seed 1's mean and neither other seed's.
    assert float(one["ci_low"]) < recorded["1"] < float(one["ci_high"])
    assert not any(float(one["ci_low"]) < recorded[seed] < float(one["ci_high"]) for seed in ("0", "2"))
    with pytest.raises(ValueError, match="lacks"):
        readme_results._restricted(three, ["7"], "PointTSP")
