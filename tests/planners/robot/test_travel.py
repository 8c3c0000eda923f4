"""The travel models' envelope: the closed-form inverse against the forward map, an explicit loop
of the relaxed centre-of-mass model and a bracketing root finder; the lower-bound numbers pinned."""

import numpy as np
import pytest
from scipy.optimize import brentq

from combrl import envs
from combrl.envs.world import MAX_SPEED
from combrl.planners.robot.tasks import straight_line_bound
from combrl.planners.robot.travel import (
    ACCEL,
    DECAY,
    ENV_DT,
    SPEED,
    SUBSTEP_DT,
    TERMINAL_SPEED,
    LowerBoundModel,
    max_distance_from_rest,
    steps_from_rest,
)


def test_terminal_speed_is_the_envs_max_speed():
    assert TERMINAL_SPEED == MAX_SPEED == 1.5


def test_steps_round_trip_through_the_forward_map():
    # Dense near 0, where the Lambert W argument is closest to its branch point (worst
    # conditioning), then out to 6 s, beyond any first leg on a 6 m map (the ramp ends at 88.1).
    steps = np.concatenate([[0.0, 1e-9, 1e-6, 1e-3, 0.05], np.linspace(0.0, 300.0, 30_001)])
    back = steps_from_rest(max_distance_from_rest(steps))
    np.testing.assert_allclose(back, steps, rtol=0, atol=1e-10)


def test_distance_round_trip_through_the_inverse():
    distance = np.concatenate([[0.0], np.geomspace(1e-3, 10.0, 2001)])
    again = max_distance_from_rest(steps_from_rest(distance))
    np.testing.assert_allclose(again, distance, rtol=1e-12, atol=1e-14)


def test_inverse_matches_an_explicit_loop_of_the_relaxed_model_and_a_root_finder():
    # Independent of the closed forms: from rest, the fastest the relaxed model allows is full
    # residual along the motion every substep, v <- min(SPEED, a v + h ACCEL), and the position
    # advances by h v (v is its difference quotient).
    v, x, travelled = 0.0, 0.0, {}
    for substep in range(1, 1501):
        v = min(SPEED, DECAY * v + SUBSTEP_DT * ACCEL)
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
    # Past the ramp each metre costs 1 / (SPEED dt) steps.
    assert steps_from_rest(20.0) - steps_from_rest(19.0) == pytest.approx(1.0 / (SPEED * ENV_DT), abs=1e-9)


# Pinned when the model moved to the centre of mass (issue 26; before: PointTSP's first row began
# 114.672 and its bounds 30.29, 30.31, ...: the origin's swing of 2 x COM_OFFSET per leg now
# counted, the first leg from rest at ACCEL).
PINNED_FIRST_ROW = {
    "PointTSP": [110.73254067785614, 60.9827259573319, 95.78427163947616, 116.97726401924895],
    "ColourMatch": [110.95458523439885, 156.25000973361182, 148.96444728703418, 117.0068579068647],
}
PINNED_BOUNDS = {
    "PointTSP": [30.49, 30.52, 29.83, 30.01, 30.47, 30.17],
    "TimedTSP": [30.49, 30.45, 29.83, 30.01, 30.47, 30.17],
    "ColourMatch": [21.79, 22.14, 20.75, 21.66, 21.17, 22.69],
}


@pytest.mark.parametrize("task", list(PINNED_BOUNDS))
def test_lower_bound_numbers_are_the_pinned_ones(task):
    instances = envs.evaluation_instances(task)
    if task in PINNED_FIRST_ROW:
        row = LowerBoundModel().matrix(instances[0])[0, 1:5]
        np.testing.assert_allclose(row, PINNED_FIRST_ROW[task], rtol=0, atol=1e-9)
    bounds = [straight_line_bound(inst)[0] for inst in instances[: len(PINNED_BOUNDS[task])]]
    np.testing.assert_allclose(bounds, PINNED_BOUNDS[task], rtol=0, atol=1e-9)
