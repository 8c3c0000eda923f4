"""The robust travel-model fit: exact on noise-free legs, unmoved by an outlier leg that drags plain
least squares, and the planners' stored coefficients untouched by it."""

import numpy as np
import pytest

from combrl import envs
from combrl.planners.robot.calibrate import HUBER_SCALE_STEPS, fit_calibrated_model, fit_leg_table
from combrl.planners.robot.travel import CalibratedModel

TRUTH = (13.7, 34.8, 13.5, 7.2)  # offset, per_metre, per_radian, start_offset


def synthetic_table(rng, n_legs=300, n_first=20, noise=3.7, truth=TRUTH):
    """Legs with known coefficients: rows (is_first, gap, turn, steps), Gaussian noise."""
    offset, per_metre, per_radian, start = truth
    first = np.arange(n_legs + n_first) < n_first
    gap = rng.uniform(0.0, 3.0, first.size)
    turn = rng.uniform(0.0, np.pi, first.size)
    steps = offset + per_metre * gap + per_radian * turn + start * first
    steps = steps + noise * rng.standard_normal(first.size)
    return np.column_stack([first, gap, turn, steps])


def coefficients(model):
    return np.array([model.offset, model.per_metre, model.per_radian, model.start_offset])


def lstsq_coefficients(table):
    """The plain least-squares fit the module used before (the foil)."""
    legs, first = table[table[:, 0] == 0], table[table[:, 0] == 1]
    design = np.column_stack([np.ones(len(legs)), legs[:, 1], legs[:, 2]])
    coef, *_ = np.linalg.lstsq(design, legs[:, 3], rcond=None)
    start = np.mean(first[:, 3] - np.column_stack([np.ones(len(first)), first[:, 1:3]]) @ coef)
    return np.append(coef, start)


def ols_standard_errors(table, noise):
    """Sampling s.d. of the least-squares coefficients, sigma^2 (X^T X)^-1, and of a mean of
    the first legs' residuals, sigma / sqrt(n); Huber at 1.345 sigma is within 5 % of them."""
    legs, first = table[table[:, 0] == 0], table[table[:, 0] == 1]
    design = np.column_stack([np.ones(len(legs)), legs[:, 1], legs[:, 2]])
    se = noise * np.sqrt(np.diag(np.linalg.inv(design.T @ design)))
    return np.append(se, noise / np.sqrt(len(first)))


def test_noise_free_legs_give_the_coefficients_back():
    table = synthetic_table(np.random.default_rng(0), noise=0.0)
    model, stats = fit_leg_table(table)
    np.testing.assert_allclose(coefficients(model), TRUTH, rtol=0, atol=1e-6)
    assert stats["legs"] == 300 and stats["residual_sd"] < 1e-6 and stats["beyond_scale"] == 0


def test_on_clean_legs_the_robust_fit_agrees_with_least_squares():
    # Gaussian residuals, no outliers: Huber tuned at ~1.35 sigma loses ~5 % efficiency, so
    # the two fits differ by a fraction of a standard error.
    table = synthetic_table(np.random.default_rng(1))
    robust = coefficients(fit_leg_table(table)[0])
    se = ols_standard_errors(table, 3.7)
    assert np.all(np.abs(robust - lstsq_coefficients(table)) < 0.5 * se)
    assert np.all(np.abs(robust - TRUTH) < 4 * se)


def test_an_outlier_leg_drags_least_squares_but_not_the_robust_fit():
    rng = np.random.default_rng(2)
    table = synthetic_table(rng)
    se = ols_standard_errors(table, 3.7)
    # One long leg where the controller got stuck (400 steps late), one first leg that
    # circled (300 late): each is one row among hundreds / tens.
    stuck = [0.0, 3.0, 0.2, TRUTH[0] + TRUTH[1] * 3.0 + TRUTH[2] * 0.2 + 400.0]
    circled = [1.0, 1.0, 1.0, TRUTH[0] + TRUTH[1] * 1.0 + TRUTH[2] * 1.0 + TRUTH[3] + 300.0]
    dirty = np.vstack([table, stuck, circled])

    plain = lstsq_coefficients(dirty)
    robust = coefficients(fit_leg_table(dirty)[0])
    clean = coefficients(fit_leg_table(table)[0])
    # Least squares moves by many standard errors (here 11 per metre, 10 per radian, 16 for
    # the start offset) ...
    dragged = np.abs(plain - lstsq_coefficients(table)) / se
    assert dragged[1] > 4 and dragged[2] > 4 and dragged[3] > 4, dragged
    # ... the robust fit by a fraction of one: a residual beyond f_scale pulls as if it were
    # f_scale (5 steps), so the stuck leg moves the slopes by ~5/400 of least squares' pull
    # (0.16 s.e. here), and the circled first leg, one of 21, moves the start offset by about
    # f_scale / 21 = 0.24 steps (0.3 s.e.).
    assert np.all(np.abs(robust - clean) < 0.5 * se), (robust - clean) / se
    assert np.all(np.abs(robust - TRUTH) < 4 * se)


def test_fit_rejects_bad_tables():
    with pytest.raises(ValueError, match="rows"):
        fit_leg_table(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="first leg"):
        fit_leg_table(synthetic_table(np.random.default_rng(3), n_first=0))
    with pytest.raises(ValueError, match="f_scale"):
        fit_leg_table(synthetic_table(np.random.default_rng(3)), f_scale=0.0)


def test_planners_coefficients_are_the_recorded_fit():
    # The planners read CalibratedModel's defaults, recorded from an offline fit; refitting
    # (with any loss) must be a deliberate change of these numbers, never a side effect.
    assert coefficients(CalibratedModel()).tolist() == [13.7, 34.8, 13.5, 7.2]
    assert HUBER_SCALE_STEPS == 5.0


def test_fit_on_driven_training_maps():
    # End to end on six training maps (84 legs): the controller's legs give coefficients
    # near the recorded ones, within what 84 legs can resolve.
    instances = [envs.make_instance("PointTSP", seed) for seed in range(1, 7)]
    model, stats = fit_calibrated_model(instances)
    assert stats["legs"] >= 5 * 14  # 14 later legs per map that succeeded
    assert stats["residual_sd"] < 6.0
    assert model.per_metre == pytest.approx(34.8, rel=0.05)
    assert model.offset == pytest.approx(13.7, abs=3.0)
    assert model.per_radian == pytest.approx(13.5, abs=3.0)
    assert model.start_offset == pytest.approx(7.2, abs=3.0)
