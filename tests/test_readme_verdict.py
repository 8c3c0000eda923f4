"""The README's verdict on flat PPO's plateau (``readme_results._plateau``): judged only from the
points past 2 M frames, gone only when the return climbs by more than 10 % with intervals apart."""

from __future__ import annotations

import pytest

EARLIER = [(1_024_000, 1.68), (2_048_000, 4.27), (5_056_000, 4.276)]


def _point(frames: int, mean: float, low: float, high: float) -> dict[str, str]:
    return {"frames": str(frames), "eval_return_mean": str(mean), "ci_low": str(low), "ci_high": str(high)}


@pytest.fixture(scope="module")
def plateau(benchmark_script):
    return benchmark_script("readme_results")._plateau


def test_no_point_past_2m_frames_cannot_judge_it(plateau):
    text = plateau([_point(1_024_000, 0.6, 0.5, 0.7), _point(2_048_000, 1.2, 0.6, 1.8)], EARLIER)
    assert text.startswith("cannot be judged yet") and "4.27 → 4.28" in text


def test_a_climb_with_intervals_apart_is_gone_and_a_flat_curve_is_not(plateau):
    climb = [_point(2_048_000, 1.2, 0.6, 1.8), _point(5_056_000, 6.0, 5.0, 7.0)]
    assert plateau(climb, EARLIER).startswith("is gone: from 2.05 to 5.06 M frames the return goes 1.20 → 6.00")
    flat = [_point(2_048_000, 1.2, 0.6, 1.8), _point(5_056_000, 1.25, 0.7, 1.9)]
    assert plateau(flat, EARLIER).startswith("is not gone")
    overlapping = [_point(2_048_000, 1.2, 0.6, 1.8), _point(5_056_000, 1.5, 1.0, 2.0)]  # +25 %, intervals overlap
    assert plateau(overlapping, EARLIER).startswith("is not gone")
