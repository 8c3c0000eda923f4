"""``cycle_share``, the statistic behind the collection's phase-cycle table (docs/training.md): the
share of a detrended per-update series' variance that ``update mod 8`` explains, and the chance
level the table prints beside it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats


@pytest.fixture(scope="module")
def cycle_share(benchmark_script):
    return benchmark_script("_common").cycle_share


def test_a_pure_phase_cycle_on_a_trend_is_all_cycle(cycle_share):
    x = np.arange(32)
    # Sums to 0 and is orthogonal to the phase (sum of p * c_p is 0): it has no trend of its own, so
    # detrending leaves it whole.
    cycle = np.array([1.0, -1.0, -1.0, 1.0, 2.0, -2.0, -2.0, 2.0])
    assert cycle_share(0.1 * x + 5.0 + cycle[x % 8]) == pytest.approx(1.0)


def test_a_trend_alone_has_no_cycle(cycle_share):
    # What detrending leaves of a straight line is rounding error, not a series to explain.
    assert cycle_share(2.0 - 0.3 * np.arange(24)) == 0.0
    assert cycle_share(np.full(32, 1.001)) == 0.0  # sigma pinned at its cap


def test_it_is_the_projection_onto_the_phase_indicators(cycle_share):
    # Computed another way: detrend by least squares, then R^2 of the regression on 8 phase dummies.
    y = np.random.default_rng(1).normal(size=40) + np.sin(np.arange(40))
    x = np.arange(40)
    trend = np.column_stack([np.ones(40), x])
    residual = y - trend @ np.linalg.lstsq(trend, y, rcond=None)[0]
    dummies = np.eye(8)[x % 8]
    fitted = dummies @ np.linalg.lstsq(dummies, residual, rcond=None)[0]
    centred = residual - residual.mean()
    expected = np.sum((fitted - residual.mean()) ** 2) / np.sum(centred**2)
    assert cycle_share(y) == pytest.approx(expected)


def test_white_noise_gives_the_chance_level_the_table_prints(cycle_share):
    # The table's chance column: Beta(7/2, (n - 9)/2) for n updates.
    rng = np.random.default_rng(0)
    shares = np.array([cycle_share(rng.normal(size=32)) for _ in range(2000)])
    chance = scipy.stats.beta(7 / 2, (32 - 9) / 2)
    assert shares.mean() == pytest.approx(chance.mean(), abs=0.01)
    assert np.quantile(shares, 0.95) == pytest.approx(chance.ppf(0.95), abs=0.02)
