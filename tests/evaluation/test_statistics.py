"""Tests of evaluation.statistics against hand-computed answers, explicit loops and scipy.

Where the module calls scipy (trim_mean, mannwhitneyu, the single-level bootstrap) the tests
check it against hand computations; where it keeps hand code (the two-level bootstrap) the tests
check it against scipy on the case where the two meet.
"""

import numpy as np
import pytest
import scipy.stats

from combrl.evaluation.statistics import (
    Interval,
    _pairwise_wins,
    _poi_replicates,
    bootstrap_ci,
    discounted_return,
    fraction_of_bound,
    iqm,
    mean,
    median,
    normalise,
    optimality_gap,
    performance_profile,
    probability_of_improvement,
    probability_of_improvement_ci,
    return_variance_vs_horizon,
    success_rate,
)


def noisy_scores(seed=0, shape=(5, 100, 5), seed_offset=0.0):
    """[S, I, E] scores around 1.0; seed s is shifted by s * seed_offset."""
    rng = np.random.default_rng(seed)
    x = 1.0 + 0.1 * rng.standard_normal(shape)
    return x + seed_offset * np.arange(shape[0])[:, None, None]


# ------------------------------------------------------------- normalisation


def test_normalise_divides_by_the_best_known_of_each_instance():
    returns = np.array([[[2.0, 4.0], [3.0, 6.0], [-1.0, 0.0]]])  # S=1, I=3, E=2
    best = np.array([4.0, 3.0, 2.0])
    expected = np.array([[[0.5, 1.0], [1.0, 2.0], [-0.5, 0.0]]])
    np.testing.assert_allclose(normalise(returns, best), expected)


@pytest.mark.parametrize(
    "best, match",
    [
        ([4.0, 0.0], "instance 1"),
        ([-1.0, 3.0], "instance 0"),
        ([4.0, np.nan], "NaN"),
        ([np.inf, 3.0], "infinite"),
        ([4.0, 3.0, 2.0], "3 entries"),
        ([[4.0, 3.0]], "1 dimension"),
    ],
)
def test_normalise_rejects_bad_best_known(best, match):
    returns = np.ones((2, 2, 3))
    with pytest.raises(ValueError, match=match):
        normalise(returns, best)


@pytest.mark.parametrize(
    "returns, match",
    [
        (np.ones((2, 3)), "3 dimension"),
        (np.ones((0, 3, 1)), "empty"),
        (np.array([[[1.0, np.nan]] * 3]), "NaN"),
    ],
)
def test_normalise_rejects_bad_returns(returns, match):
    with pytest.raises(ValueError, match=match):
        normalise(returns, np.ones(3))


def test_fraction_of_bound_is_the_mean_ratio():
    returns = np.array([[[1.0, 2.0], [3.0, 3.0]]])
    bound = np.array([2.0, 6.0])
    # ratios 0.5, 1.0, 0.5, 0.5 -> 2.5 / 4
    assert fraction_of_bound(returns, bound) == pytest.approx(0.625)
    with pytest.raises(ValueError, match="upper_bound"):
        fraction_of_bound(returns, np.array([2.0, 0.0]))


# ------------------------------------------------------------- mean and IQM


def test_mean_and_iqm_of_one_to_eight():
    x = np.arange(1.0, 9.0).reshape(2, 2, 2)
    assert mean(x) == pytest.approx(4.5)
    # N = 8: drop 2 from each end -> mean(3, 4, 5, 6)
    assert iqm(x) == pytest.approx(4.5)


def test_iqm_ignores_the_extreme_quarters():
    x = np.array([[[-10.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 1000.0]]])
    assert iqm(x) == pytest.approx(3.5)  # mean(2, 3, 4, 5): the outliers do not matter
    assert mean(x) == pytest.approx(1011.0 / 8.0)


def test_iqm_rounds_a_fractional_cut_down():
    # N = 10: int(0.25 * 10) = 2 whole entries off each end, the middle 6 kept at
    # full weight. (Giving the 2.5th entries half weight would give 46.5/5 = 9.3.)
    values = np.array([64.0, -50.0, 8.0, 1000.0, 0.0, 2.0, 32.0, 1.0, 16.0, 4.0])
    expected = (1.0 + 2.0 + 4.0 + 8.0 + 16.0 + 32.0) / 6.0
    assert iqm(values.reshape(2, 5, 1)) == pytest.approx(expected)  # 10.5


@pytest.mark.parametrize(
    "values, expected",
    [
        ([0.0, 0.0, 9.0], 3.0),  # N = 3: nothing cut, plain mean
        ([5.0, 1.0, 4.0, 2.0, 100.0], (2.0 + 4.0 + 5.0) / 3.0),  # N = 5: one cut each end
        ([7.0, -3.0, 1.0, 1.0, 2.0, 40.0, 0.0], (0.0 + 1.0 + 1.0 + 2.0 + 7.0) / 5.0),  # N = 7
    ],
)
def test_iqm_small_sizes(values, expected):
    values = np.asarray(values)
    assert iqm(values) == pytest.approx(expected)


def test_iqm_is_the_rliable_cut_at_every_size():
    # rliable's IQM is trim_mean(x, 0.25): floor(N / 4) whole entries off each end. Written
    # out by sorting, independently of scipy's partition-based trim_mean, for N = 1 .. 41
    # (every residue of N mod 4, several times).
    rng = np.random.default_rng(3)
    for n in range(1, 42):
        values = rng.standard_exponential(n) ** 3  # heavy-tailed: the cut matters
        ordered = sorted(values.tolist())
        cut = n // 4
        kept = ordered[cut : n - cut]
        assert iqm(values) == pytest.approx(sum(kept) / len(kept), rel=1e-12), n


@pytest.mark.parametrize("bad, match", [([], "empty"), ([1.0, np.nan], "NaN")])
def test_mean_and_iqm_reject_bad_input(bad, match):
    for f in (mean, iqm):
        with pytest.raises(ValueError, match=match):
            f(np.asarray(bad))


# ---------------------------------------------------------------- bootstrap


def test_bootstrap_is_reproducible_and_brackets_the_point():
    x = noisy_scores()
    a = bootstrap_ci(x, mean, rng=123)
    b = bootstrap_ci(x, mean, rng=123)
    assert a == b
    assert isinstance(a, Interval) and a.level == 0.90
    assert a.point == pytest.approx(x.mean())
    assert a.low <= a.point <= a.high
    assert a.low < a.high

    c = bootstrap_ci(x, mean, rng=124)
    assert (c.low, c.high) != (a.low, a.high)
    # Monte Carlo error of the endpoints is a small fraction of the width.
    assert abs(c.low - a.low) < 0.25 * a.width
    assert abs(c.high - a.high) < 0.25 * a.width


def test_bootstrap_accepts_a_generator_and_advances_it():
    x = noisy_scores()
    gen = np.random.default_rng(7)
    first = bootstrap_ci(x, iqm, rng=gen)
    second = bootstrap_ci(x, iqm, rng=gen)
    assert first == bootstrap_ci(x, iqm, rng=np.random.default_rng(7))
    assert first != second


@pytest.mark.parametrize("level_of_resampling", ["seeds_and_instances", "seeds", "episodes"])
def test_vectorised_iqm_equals_the_per_replicate_callable(level_of_resampling):
    x = noisy_scores(shape=(3, 20, 2))
    fast = bootstrap_ci(x, iqm, n_boot=200, rng=5, level_of_resampling=level_of_resampling)
    slow = bootstrap_ci(x, lambda a: iqm(a), n_boot=200, rng=5, level_of_resampling=level_of_resampling)
    assert fast.low == pytest.approx(slow.low, abs=1e-12)
    assert fast.high == pytest.approx(slow.high, abs=1e-12)
    assert fast.point == pytest.approx(iqm(x))


def test_median_optimality_gap_and_profile_by_hand():
    x = np.array([[[0.2, 0.5], [1.0, 0.9], [1.2, 0.0]]])  # [1 seed, 3 maps, 2 episodes]
    assert median(x) == pytest.approx(0.7)  # of 0, 0.2, 0.5, 0.9, 1.0, 1.2
    assert optimality_gap(x) == pytest.approx((0.8 + 0.5 + 0.0 + 0.1 + 0.0 + 1.0) / 6)  # 1.2 counts as 0 short
    np.testing.assert_allclose(performance_profile(x, [0.0, 0.5, 0.95, 1.0]), [5 / 6, 3 / 6, 2 / 6, 1 / 6])


@pytest.mark.parametrize("statistic", [median, optimality_gap])
def test_vectorised_median_and_gap_equal_the_per_replicate_callable(statistic):
    x = noisy_scores(shape=(3, 20, 2))
    fast = bootstrap_ci(x, statistic, n_boot=200, rng=5)
    slow = bootstrap_ci(x, lambda a: statistic(a), n_boot=200, rng=5)
    assert (fast.low, fast.high) == pytest.approx((slow.low, slow.high), abs=1e-12)


def _coded(shape=(3, 4, 2)):
    """Scores that name their own cell: 100 * seed + 10 * instance + episode."""
    s, i, e = np.indices(shape)
    return (100 * s + 10 * i + e).astype(float)


def _record_samples(x, level_of_resampling, n_boot=50):
    seen = []

    def record(sample):
        seen.append(np.array(sample))
        return 0.0

    bootstrap_ci(x, record, n_boot=n_boot, rng=0, level_of_resampling=level_of_resampling)
    return seen[:-1]  # the last call is the point estimate on the original data


def test_seed_and_instance_resampling_keeps_seeds_and_episodes_together():
    x = _coded()
    samples = _record_samples(x, "seeds_and_instances")
    assert len(samples) == 50
    drew_mixed_instances = False
    rows_differ = False
    for sample in samples:
        assert sample.shape == x.shape
        seeds = sample // 100
        cells = sample[..., 0]
        # Every drawn row holds one original seed throughout ...
        assert (seeds == seeds[:, :1, :1]).all()
        # ... each (seed, instance) cell keeps its episodes in order ...
        np.testing.assert_array_equal(sample[..., 1] - cells, 1.0)
        # ... and the instances are drawn per row, not copied from the seed.
        inst = (cells % 100) // 10
        drew_mixed_instances |= not (inst == np.arange(x.shape[1])).all()
        # ... independently for each drawn seed, not one instance draw shared by all.
        rows_differ |= not (inst == inst[:1]).all()
    assert drew_mixed_instances
    assert rows_differ


def test_seed_resampling_copies_whole_seeds():
    x = _coded()
    for sample in _record_samples(x, "seeds"):
        for row in sample:
            s = int(row[0, 0] // 100)
            np.testing.assert_array_equal(row, x[s])


def test_episode_resampling_breaks_the_structure():
    x = _coded()
    samples = _record_samples(x, "episodes")
    # Some sample must pair an entry with a neighbour from another cell.
    assert any((np.diff(s, axis=-1) != 1).any() for s in samples)
    for s in samples:
        assert np.isin(s, x).all()


def test_seed_level_interval_is_wider_than_the_episode_level_one():
    # Seed s is shifted by s: a method whose result depends on the seed. Treating the
    # 2500 episodes as independent hides that; resampling seeds does not.
    x = noisy_scores(seed=1, seed_offset=1.0)
    hier = bootstrap_ci(x, mean, rng=0, level_of_resampling="seeds_and_instances")
    seeds = bootstrap_ci(x, mean, rng=0, level_of_resampling="seeds")
    flat = bootstrap_ci(x, mean, rng=0, level_of_resampling="episodes")
    assert hier.width / flat.width > 2.0
    assert seeds.width / flat.width > 2.0
    assert hier.point == flat.point == pytest.approx(x.mean())


def test_bootstrap_level_changes_the_width():
    x = noisy_scores()
    narrow = bootstrap_ci(x, mean, level=0.5, rng=3)
    wide = bootstrap_ci(x, mean, level=0.99, rng=3)
    assert wide.width > narrow.width


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"level": 1.0}, ValueError),
        ({"level": 0.0}, ValueError),
        ({"n_boot": 0}, ValueError),
        ({"level_of_resampling": "instances"}, ValueError),
        ({"rng": None}, TypeError),
        ({"rng": 1.5}, TypeError),
        ({"statistic": "mean"}, TypeError),
    ],
)
def test_bootstrap_rejects_bad_arguments(kwargs, error):
    args = {"rng": 0, **kwargs}
    with pytest.raises(error):
        bootstrap_ci(np.ones((2, 3, 1)), **args)


def test_bootstrap_rejects_bad_scores():
    with pytest.raises(ValueError, match="3 dimension"):
        bootstrap_ci(np.ones((2, 3)), rng=0)
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_ci(np.full((2, 3, 1), np.nan), rng=0)


def test_seed_resampling_needs_two_seeds():
    # One seed resampled is the seed itself: no interval, rather than a zero-width one.
    with pytest.raises(ValueError, match="at least 2 units"):
        bootstrap_ci(np.ones((1, 3, 2)), rng=0, level_of_resampling="seeds")
    # The hierarchical level still resamples the instances of that one seed.
    ci = bootstrap_ci(noisy_scores(shape=(1, 30, 2)), rng=0)
    assert ci.low < ci.point < ci.high


def test_episode_level_interval_matches_normal_theory():
    # The mean of 2500 i.i.d. normal scores: its bootstrap distribution is normal with the
    # plug-in standard error sd(ddof=0) / sqrt(n), so the 90 % percentile interval is
    # mean -/+ 1.645 se. Monte Carlo s.e. of an endpoint from B replicates:
    # sqrt(p (1 - p) / B) / phi(z_p) * se = 0.015 se at B = 20 000; allowed 5 of them.
    x = noisy_scores(seed=9)
    n_boot = 20_000
    ci = bootstrap_ci(x, mean, n_boot=n_boot, rng=4, level_of_resampling="episodes")
    se = x.std() / np.sqrt(x.size)
    z = scipy.stats.norm.ppf(0.95)
    mc = np.sqrt(0.05 * 0.95 / n_boot) / scipy.stats.norm.pdf(z) * se
    assert ci.low == pytest.approx(x.mean() - z * se, abs=5 * mc)
    assert ci.high == pytest.approx(x.mean() + z * se, abs=5 * mc)


def _scipy_instance_bootstrap(x0, statistic, n_boot, seed):
    """scipy.stats.bootstrap of ``statistic`` with the instances of ``x0`` [I, E] as units
    (their E episodes kept together): the instance indices are the resampled data."""

    def on_indices(idx, axis=-1):
        return statistic(x0[idx].reshape(idx.shape[0], -1))

    result = scipy.stats.bootstrap(
        (np.arange(x0.shape[0]),),
        on_indices,
        n_resamples=n_boot,
        vectorized=True,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return result.bootstrap_distribution


@pytest.mark.parametrize(
    "statistic, rowwise",
    [
        (mean, lambda a: a.mean(axis=1)),
        (iqm, lambda a: scipy.stats.trim_mean(a, 0.25, axis=1)),
    ],
    ids=["mean", "iqm"],
)
def test_hierarchical_bootstrap_with_one_seed_is_scipys_instance_bootstrap(statistic, rowwise):
    # With S = 1 the two-level resampling draws the one seed every time and resamples its
    # instances (episodes kept together): exactly scipy's bootstrap over instances. Skewed
    # instance means and 3 correlated episodes per instance make both the shape of the
    # distribution and the grouping of episodes matter.
    rng = np.random.default_rng(11)
    n_inst, n_ep, n_boot = 40, 3, 20_000
    means = rng.standard_exponential(n_inst)[:, None]
    x = (means + 0.3 * rng.standard_normal((n_inst, n_ep)))[None]
    reference = _scipy_instance_bootstrap(x[0], rowwise, n_boot, seed=5)
    # The naive alternative, the I*E entries as i.i.d. units, must be told apart by the
    # same test: it ignores that an instance's episodes move together.
    naive = scipy.stats.bootstrap(
        (x.ravel(),),
        lambda a, axis=-1: rowwise(a.reshape(-1, a.shape[-1])),
        n_resamples=n_boot,
        vectorized=True,
        method="percentile",
        rng=np.random.default_rng(5),
    ).bootstrap_distribution

    def z_score(p, value):
        # Two independent empirical p-quantiles of B replicates differ by
        # sqrt(2 p (1 - p) / B) / density; the density is read off the reference's quantiles.
        d = min(0.01, p / 2, (1 - p) / 2)
        spread = np.quantile(reference, p + d) - np.quantile(reference, p - d)
        se = np.sqrt(2 * p * (1 - p) / n_boot) * spread / (2 * d)
        return (value - np.quantile(reference, p)) / se

    for level in (0.5, 0.8, 0.9, 0.98):
        ci = bootstrap_ci(x, statistic, level=level, n_boot=n_boot, rng=6)
        for p, endpoint in (((1 - level) / 2, ci.low), ((1 + level) / 2, ci.high)):
            assert abs(z_score(p, endpoint)) < 4.0, (level, p)
            assert abs(z_score(p, np.quantile(naive, p))) > 10.0, (level, p)


# ----------------------------------------------------- probability of improvement


def test_poi_is_one_when_x_dominates_everywhere():
    y = noisy_scores(seed=2, shape=(3, 10, 2))
    x = y.max() + 1.0 + noisy_scores(seed=3, shape=(4, 10, 1))
    assert probability_of_improvement(x, y) == 1.0
    assert probability_of_improvement(y, x) == 0.0
    ci = probability_of_improvement_ci(x, y, n_boot=200, rng=0)
    assert (ci.point, ci.low, ci.high) == (1.0, 1.0, 1.0)


def test_poi_is_one_half_for_identical_scores():
    x = noisy_scores(seed=4, shape=(3, 10, 2))
    # Rounded so that ties occur too; every tie must count 1/2.
    x = np.round(x, 1)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)
    assert probability_of_improvement(x, x[::-1]) == pytest.approx(0.5)


def test_poi_hand_computed_with_a_tie():
    # One instance: X = [1, 2], Y = [2, 3]. Pairs: (1,2)=0, (1,3)=0, (2,2)=1/2, (2,3)=0.
    x = np.array([[[1.0]], [[2.0]]])  # S=2, I=1, E=1
    y = np.array([[[2.0, 3.0]]])  # S'=1, I=1, E'=2
    assert probability_of_improvement(x, y) == pytest.approx(0.125)
    assert probability_of_improvement(y, x) == pytest.approx(0.875)


def test_poi_averages_over_instances():
    # Instance 0 as above (0.125); instance 1: X = [5, 5], Y = [1, 9] -> 2 wins of 4 = 0.5.
    x = np.array([[[1.0], [5.0]], [[2.0], [5.0]]])  # S=2, I=2, E=1
    y = np.array([[[2.0, 3.0], [1.0, 9.0]]])  # S'=1, I=2, E'=2
    assert probability_of_improvement(x, y) == pytest.approx((0.125 + 0.5) / 2)


def _loop_u(a, b):
    """Mann-Whitney U of sample a over sample b by comparing every pair."""
    return sum(1.0 if u > v else 0.5 if u == v else 0.0 for u in a for v in b)


def test_poi_and_pairwise_wins_against_a_loop_over_pairs():
    # Rounded to one decimal so that ties are frequent; unequal seeds and episodes.
    x = np.round(noisy_scores(seed=10, shape=(3, 7, 2)), 1)
    y = np.round(noisy_scores(seed=11, shape=(4, 7, 3)), 1)
    wins = _pairwise_wins(x, y)
    assert wins.shape == (7, 3, 4)
    per_instance = []
    for i in range(7):
        for s in range(3):
            for t in range(4):
                assert wins[i, s, t] == _loop_u(x[s, i], y[t, i])
        per_instance.append(_loop_u(x[:, i].ravel(), y[:, i].ravel()) / (3 * 2 * 4 * 3))
    assert probability_of_improvement(x, y) == pytest.approx(np.mean(per_instance), abs=1e-15)
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1.0)


def test_poi_rejects_mismatched_instances():
    with pytest.raises(ValueError, match="same instances"):
        probability_of_improvement(np.ones((2, 3, 1)), np.ones((2, 4, 1)))


def test_poi_replicates_match_explicit_resampling():
    x = np.round(noisy_scores(seed=5, shape=(3, 6, 2)), 1)
    y = np.round(noisy_scores(seed=6, shape=(4, 6, 3)), 1)
    rng = np.random.default_rng(0)
    n = 25
    sx = rng.integers(0, 3, size=(n, 3))
    sy = rng.integers(0, 4, size=(n, 4))
    inst = rng.integers(0, 6, size=(n, 6))
    fast = _poi_replicates(_pairwise_wins(x, y), (2, 3), sx, sy, inst)
    explicit = [probability_of_improvement(x[sx[b]][:, inst[b]], y[sy[b]][:, inst[b]]) for b in range(n)]
    np.testing.assert_allclose(fast, explicit, rtol=0, atol=1e-12)


def test_poi_ci_is_reproducible_and_brackets_the_point():
    x = noisy_scores(seed=7, shape=(5, 50, 2))
    y = noisy_scores(seed=8, shape=(5, 50, 2)) - 0.02
    a = probability_of_improvement_ci(x, y, rng=11)
    assert a == probability_of_improvement_ci(x, y, rng=11)
    assert a.point == pytest.approx(probability_of_improvement(x, y))
    assert 0.0 <= a.low <= a.point <= a.high <= 1.0
    assert a.low < a.high
    b = probability_of_improvement_ci(x, y, rng=12)
    assert b != a
    assert abs(b.low - a.low) < 0.25 * a.width


# ----------------------------------------------------------- episode quantities


def test_success_rate():
    success = np.array([[[True, False], [False, False]], [[True, True], [False, False]]])
    assert success_rate(success) == pytest.approx(3 / 8)
    assert success_rate(success.astype(int)) == pytest.approx(3 / 8)
    with pytest.raises(ValueError, match="boolean"):
        success_rate(np.full((1, 2, 2), 2))
    with pytest.raises(ValueError, match="3 dimension"):
        success_rate(np.ones(4, dtype=bool))


def _loop_discounted(r, gamma):
    total = 0.0
    for t, reward in enumerate(r):
        total += gamma**t * reward
    return total


def test_discounted_return_against_a_loop():
    r = np.array([1.0, -2.0, 0.5, 3.0])
    assert discounted_return(r, 0.9) == pytest.approx(1.0 - 1.8 + 0.405 + 2.187)
    assert discounted_return(r, 0.0) == pytest.approx(1.0)
    assert discounted_return(r, 1.0) == pytest.approx(2.5)

    batch = np.random.default_rng(0).standard_normal((2, 3, 7))
    out = discounted_return(batch, 0.95)
    assert out.shape == (2, 3)
    for idx in np.ndindex(2, 3):
        assert out[idx] == pytest.approx(_loop_discounted(batch[idx], 0.95))

    for bad in (-0.1, 1.1, np.nan):
        with pytest.raises(ValueError, match="gamma"):
            discounted_return(r, bad)


def test_return_variance_vs_horizon_against_a_loop():
    rewards = np.random.default_rng(1).standard_normal((6, 5))
    out = return_variance_vs_horizon(rewards, [0.5, 1.0])
    assert set(out) == {0.5, 1.0}
    for gamma, curve in out.items():
        assert curve.shape == (5,)
        for h in range(1, 6):
            returns = [_loop_discounted(row[:h], gamma) for row in rewards]
            m = sum(returns) / len(returns)
            var = sum((g - m) ** 2 for g in returns) / (len(returns) - 1)
            assert curve[h - 1] == pytest.approx(var)


def test_return_variance_vs_horizon_hand_case():
    # Two rollouts, gamma 1: partial sums (1, 1) and (3, 5): variances 2 and 8.
    out = return_variance_vs_horizon(np.array([[1.0, 0.0], [3.0, 2.0]]), 1.0)
    np.testing.assert_allclose(out[1.0], [2.0, 8.0])
    with pytest.raises(ValueError, match="at least 2 rollouts"):
        return_variance_vs_horizon(np.ones((1, 3)), [0.9])
