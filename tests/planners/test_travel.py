"""The travel models' speed envelope: the closed-form inverse against the forward map, an explicit
Euler loop and a bracketing root finder; the lower-bound numbers pinned to their values under the
bisection inverse it replaced."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import envs
from envs.world import MAX_SPEED
from planners.tasks import straight_line_bound
from planners.travel import (
    ENV_DT,
    SPEED_MARGIN,
    SUBSTEP_DT,
    TERMINAL_SPEED,
    TIME_CONSTANT,
    LowerBoundModel,
    max_distance_from_rest,
    steps_from_rest,
)


def test_terminal_speed_is_the_envs_max_speed():
    assert TERMINAL_SPEED == MAX_SPEED == 1.5


def test_steps_round_trip_through_the_forward_map():
    # Dense near 0, where the Lambert W argument is closest to its branch point (worst
    # conditioning), then out to 6 s, beyond any first leg on a 6 m map.
    steps = np.concatenate([[0.0, 1e-9, 1e-6, 1e-3, 0.05], np.linspace(0.0, 300.0, 30_001)])
    back = steps_from_rest(max_distance_from_rest(steps))
    # Measured worst case 3e-12 steps (near 0.002 steps); 1e-11 leaves room for libm
    # differences but not for any method error (the bisection it replaced was ~1e-13).
    np.testing.assert_allclose(back, steps, rtol=0, atol=1e-11)


def test_distance_round_trip_through_the_inverse():
    distance = np.concatenate([[0.0], np.geomspace(1e-3, 10.0, 2001)])
    again = max_distance_from_rest(steps_from_rest(distance))
    np.testing.assert_allclose(again, distance, rtol=1e-12, atol=1e-14)


def test_inverse_matches_an_explicit_euler_loop_and_a_root_finder():
    # Independent of the closed forms: integrate the speed bound substep by substep as
    # MuJoCo's Euler step does (velocity first, then position), and invert the forward map
    # numerically with brentq at every whole env step.
    v_max = TERMINAL_SPEED * SPEED_MARGIN
    v, x, travelled = 0.0, 0.0, {}
    for substep in range(1, 1501):
        v += SUBSTEP_DT / TIME_CONSTANT * (v_max - v)
        x += SUBSTEP_DT * v
        if substep % 10 == 0:
            travelled[substep // 10] = x
    for step, dist in travelled.items():
        assert max_distance_from_rest(step) == pytest.approx(dist, rel=1e-12)
        assert steps_from_rest(dist) == pytest.approx(step, abs=1e-9)
        root = brentq(lambda s, d=dist: max_distance_from_rest(s) - d, 0.0, 1000.0, xtol=1e-14)
        assert steps_from_rest(dist) == pytest.approx(root, abs=1e-10)


def test_inverse_is_zero_at_rest_monotone_and_linear_at_speed():
    assert steps_from_rest(0.0) == pytest.approx(0.0, abs=1e-11)
    assert steps_from_rest(-1.0) == pytest.approx(0.0, abs=1e-11)  # no negative times
    d = np.linspace(0.0, 8.0, 10_001)
    assert np.all(np.diff(steps_from_rest(d)) > 0)
    # Far from rest each metre costs 1 / (V dt) steps, after a lag of b = a / (1 - a) =
    # τ / dt - 1 substeps spent accelerating; the rest of the lag, b a^k, is 1e-10 substeps
    # after 20 m (7 s).
    lag = (TIME_CONSTANT / SUBSTEP_DT - 1.0) * SUBSTEP_DT / ENV_DT
    far = steps_from_rest(20.0)
    assert far == pytest.approx(20.0 / (TERMINAL_SPEED * SPEED_MARGIN * ENV_DT) + lag, abs=1e-9)


def test_euler_envelope_is_faster_than_the_continuous_one():
    # The continuous envelope d(t) = V (t - τ (1 - e^(-t/τ))) lags the Euler one, so its
    # inverse would overstate the time and the "lower bound" would not be one. Keeping the
    # discrete form is what makes the bound sound under MuJoCo's integrator.
    v_max = TERMINAL_SPEED * SPEED_MARGIN
    for dist in (0.05, 0.5, 2.0, 5.0):
        t = brentq(
            lambda t, d=dist: v_max * (t - TIME_CONSTANT * (1 - math.exp(-t / TIME_CONSTANT))) - d,
            0.0,
            100.0,
            xtol=1e-14,
        )
        assert steps_from_rest(dist) < t / ENV_DT


# Computed with the bisection inverse this module used before the closed form (same forward map).
PINNED_FIRST_ROW = {
    "PointTSP": [114.67205215227152, 63.74565892244431, 99.4776356512039, 120.98347952293402],
    "ColourMatch": [114.89676120564742, 160.44524800531744, 153.1425328974453, 121.01335205070758],
}
PINNED_BOUNDS = {
    "PointTSP": [30.29, 30.31, 29.63, 29.8, 30.26, 29.96],
    "TimedTSP": [30.29, 30.22, 29.63, 29.8, 30.26, 29.96],
    "ColourMatch": [21.71, 22.05, 20.68, 21.58, 21.1, 22.62],
}


@pytest.mark.parametrize("task", list(PINNED_BOUNDS))
def test_lower_bound_numbers_are_unchanged(task):
    instances = envs.evaluation_instances(task)
    if task in PINNED_FIRST_ROW:
        row = LowerBoundModel().matrix(instances[0])[0, 1:5]
        np.testing.assert_allclose(row, PINNED_FIRST_ROW[task], rtol=0, atol=1e-9)
    bounds = [straight_line_bound(inst)[0] for inst in instances[: len(PINNED_BOUNDS[task])]]
    np.testing.assert_allclose(bounds, PINNED_BOUNDS[task], rtol=0, atol=1e-9)
