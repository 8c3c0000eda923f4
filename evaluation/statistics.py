"""Statistics for the normalised-return evaluation suite.

Every function here is pure: arrays in, numbers or arrays out, no files and no global
random state. The score arrays they take are shaped ``[S, I, E]``:

* ``S`` training seeds of one method (e.g. 5),
* ``I`` evaluation instances (e.g. 100 maps), the same instances for every seed and
  every method, so instance ``i`` of one array is instance ``i`` of another,
* ``E`` evaluation episodes per (seed, instance) (e.g. 1 or 5).

The aggregate statistics (mean, interquartile mean, probability of improvement) follow
the definitions of Agarwal et al., "Deep RL at the Edge of the Statistical Precipice"
(NeurIPS 2021, the ``rliable`` library). The confidence intervals come from a
hierarchical bootstrap: the seeds are the expensive, scarce units of a training run, so
an interval that resamples only episodes understates how much a result would move with
another set of seeds. ``bootstrap_ci`` offers the episode-level resampling too, as the
naive baseline to compare against.

scipy does what it has: the interquartile mean is ``scipy.stats.trim_mean(x, 0.25)`` (the
very call rliable makes), the per-instance win counts are ``scipy.stats.mannwhitneyu``'s U
statistic, and the single-level bootstrap intervals (resampling seeds alone, or episodes
alone) are ``scipy.stats.bootstrap``. The two-level resampling (seeds, then instances within
each drawn seed) and the paired two-method resampling of the probability-of-improvement
interval have no scipy equivalent and are written out here.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
import numpy.typing as npt
import scipy.stats

__all__ = [
    "Interval",
    "RESAMPLING_LEVELS",
    "bootstrap_ci",
    "discounted_return",
    "fraction_of_bound",
    "iqm",
    "mean",
    "median",
    "normalise",
    "optimality_gap",
    "performance_profile",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "return_variance_vs_horizon",
    "success_rate",
]

RESAMPLING_LEVELS = ("seeds_and_instances", "seeds", "episodes")

# Bootstrap replicates are materialised in chunks of at most this many scores, so that
# memory stays bounded (~32 MiB of float64) whatever n_boot and the data size are.
_CHUNK_ENTRIES = 1 << 22

_Rng: TypeAlias = np.random.Generator | int | np.integer
"""A numpy Generator (used as is, so it advances) or a non-negative integer seed."""


# --------------------------------------------------------------------- validation


def _finite_array(x: npt.ArrayLike, name: str, *, ndim: int | None = None) -> np.ndarray:
    """``x`` as a float64 array, checked to be non-empty, finite and of ``ndim`` dims."""
    arr = np.asarray(x, dtype=np.float64)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    if np.isnan(arr).any():
        raise ValueError(f"{name} contains NaN")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains infinite values")
    return arr


def _scores(x: npt.ArrayLike, name: str = "scores") -> np.ndarray:
    """A ``[S, I, E]`` score array, validated."""
    return _finite_array(x, name, ndim=3)


def _positive_per_instance(bound: npt.ArrayLike, n_instances: int, name: str) -> np.ndarray:
    """A ``[I]`` array of finite, strictly positive per-instance references."""
    arr = _finite_array(bound, name, ndim=1)
    if arr.shape[0] != n_instances:
        raise ValueError(f"{name} has {arr.shape[0]} entries but the scores have {n_instances} instances")
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        raise ValueError(
            f"{name} must be > 0 for every instance; instance {int(bad[0])} has {arr[bad[0]]!r}"
            f" ({bad.size} instance(s) in all)"
        )
    return arr


def _generator(rng: _Rng) -> np.random.Generator:
    """A numpy Generator from a Generator (used as is, so it advances) or an int seed."""
    if isinstance(rng, np.random.Generator):
        return rng
    # bool is an int subclass, but rng=True is surely a mistake, not seed 1.
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        if rng < 0:
            raise ValueError(f"rng seed must be >= 0, got {rng}")
        return np.random.default_rng(int(rng))
    raise TypeError(f"rng must be a numpy Generator or an int seed, got {type(rng).__name__}")


def _check_bootstrap_args(level: float, n_boot: int) -> None:
    if not (isinstance(level, numbers.Real) and 0.0 < float(level) < 1.0):
        raise ValueError(f"level must lie strictly between 0 and 1, got {level!r}")
    if not isinstance(n_boot, numbers.Integral) or isinstance(n_boot, bool) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot!r}")


# ------------------------------------------------------------ normalised scores


def normalise(returns: npt.ArrayLike, best_known: npt.ArrayLike) -> np.ndarray:
    """Divide every return by the best-known return of its instance.

    Args:
        returns: ``[S, I, E]`` raw episode returns.
        best_known: ``[I]`` best-known return per instance; must be finite and > 0
            (a ratio to a zero or negative reference has no meaning as a score).

    Returns:
        ``[S, I, E]`` float array, ``returns[s, i, e] / best_known[i]``.
    """
    r = _scores(returns, "returns")
    b = _positive_per_instance(best_known, r.shape[1], "best_known")
    return r / b[None, :, None]


def fraction_of_bound(returns: npt.ArrayLike, upper_bound: npt.ArrayLike) -> float:
    """Mean over all ``[S, I, E]`` entries of ``return / upper_bound`` of the instance.

    Args:
        returns: ``[S, I, E]`` raw episode returns.
        upper_bound: ``[I]`` certified upper bound on the return of each instance,
            finite and > 0.

    Returns:
        A float; 1.0 means every episode reached its instance's bound.
    """
    r = _scores(returns, "returns")
    u = _positive_per_instance(upper_bound, r.shape[1], "upper_bound")
    return float(np.mean(r / u[None, :, None]))


# ---------------------------------------------------------- aggregate statistics


def mean(x: npt.ArrayLike) -> float:
    """Mean over all entries of ``x`` (any shape, typically ``[S, I, E]``)."""
    return float(np.mean(_finite_array(x, "x")))


def iqm(x: npt.ArrayLike) -> float:
    """Interquartile mean over all entries of ``x`` (any shape, typically ``[S, I, E]``).

    The mean of the middle 50 % of the flattened scores, as rliable defines it:
    ``scipy.stats.trim_mean(x.ravel(), 0.25)``. With ``N`` entries that removes
    ``int(0.25 * N)`` (= ``N // 4``) entries from each end and averages the rest with
    equal weight; a fractional cut is rounded down and no entry gets a partial weight
    (N = 10 keeps the middle 6; N <= 3 is the plain mean).
    """
    flat = _finite_array(x, "x").ravel()
    return float(scipy.stats.trim_mean(flat, 0.25))


def median(x: npt.ArrayLike) -> float:
    """Median over all entries of ``x``."""
    return float(np.median(_finite_array(x, "x")))


def optimality_gap(x: npt.ArrayLike) -> float:
    """How far the normalised scores ``x`` fall short of the best-known (1.0) on average, a
    score above it counting as 0 short (rliable's optimality gap with γ = 1)."""
    return float(np.mean(np.maximum(1.0 - _finite_array(x, "x"), 0.0)))


def performance_profile(x: npt.ArrayLike, thresholds: npt.ArrayLike) -> np.ndarray:
    """For each threshold τ, the fraction of the scores ``x`` above τ (rliable's score
    distribution, over every episode of every seed and map)."""
    flat = _finite_array(x, "x").ravel()
    return (flat[None, :] > np.asarray(thresholds, dtype=np.float64)[:, None]).mean(axis=1)


# Batched forms of the built-in statistics, one value per leading row of a
# [n, S, I, E] stack of bootstrap samples; a user callable is applied row by row.
_BATCHED: dict[Callable[..., float], Callable[[np.ndarray], np.ndarray]] = {
    mean: lambda batch: batch.reshape(batch.shape[0], -1).mean(axis=1),
    iqm: lambda batch: scipy.stats.trim_mean(batch.reshape(batch.shape[0], -1), 0.25, axis=1),
    median: lambda batch: np.median(batch.reshape(batch.shape[0], -1), axis=1),
    optimality_gap: lambda batch: np.maximum(1.0 - batch.reshape(batch.shape[0], -1), 0.0).mean(axis=1),
}


# -------------------------------------------------------------------- bootstrap


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided confidence interval.

    Attributes:
        point: the statistic on the original (not resampled) data.
        low, high: the ``(1 - level) / 2`` and ``(1 + level) / 2`` percentiles of the
            bootstrap distribution.
        level: the nominal coverage, e.g. 0.90.
    """

    point: float
    low: float
    high: float
    level: float

    @property
    def width(self) -> float:
        return self.high - self.low


def _percentile_interval(point: float, replicates: np.ndarray, level: float) -> Interval:
    low, high = np.quantile(replicates, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return Interval(point=float(point), low=float(low), high=float(high), level=float(level))


def _hierarchical_resample(x: np.ndarray, n: int, gen: np.random.Generator) -> np.ndarray:
    """``n`` two-level bootstrap samples of ``x`` [S, I, E], stacked as ``[n, S, I, E]``.

    Draw S seeds with replacement; for each drawn seed, draw I instance indices with
    replacement, independently per drawn seed (the instances are shared by the seeds, so
    any seed can be paired with any instance). All E episodes of a chosen (seed,
    instance) are kept together. scipy's bootstrap resamples one axis of i.i.d. units
    and has no nested form, hence this hand code.
    """
    s, i, _ = x.shape
    seed_idx = gen.integers(0, s, size=(n, s))
    inst_idx = gen.integers(0, i, size=(n, s, i))
    # x[seed_idx[b, s], inst_idx[b, s, i], :] for every (b, s, i).
    return x[seed_idx[:, :, None], inst_idx]


def _hierarchical_replicates(
    data: np.ndarray,
    batched: Callable[[np.ndarray], np.ndarray],
    n_boot: int,
    gen: np.random.Generator,
    chunk: int,
) -> np.ndarray:
    """``[n_boot]`` values of the statistic on two-level resamples, ``chunk`` at a time."""
    replicates = np.empty(n_boot)
    for start in range(0, n_boot, chunk):
        n = min(chunk, n_boot - start)
        replicates[start : start + n] = batched(_hierarchical_resample(data, n, gen))
    return replicates


def _single_level_interval(
    data: np.ndarray,
    batched: Callable[[np.ndarray], np.ndarray],
    level: float,
    n_boot: int,
    gen: np.random.Generator,
    chunk: int,
    level_of_resampling: str,
) -> tuple[float, float]:
    """``scipy.stats.bootstrap`` (percentile) with whole seeds or single entries as units.

    scipy resamples scalar observations along one axis, while a seed is an [I, E] block.
    So scipy resamples the unit *indices* (``paired``-style), and the statistic gathers
    the blocks; the user statistic still sees [S, I, E] samples. scipy draws the same
    ``integers(0, units, (batch, units))`` per batch as a hand loop would, so the result
    is reproducible from ``gen``.
    """
    if level_of_resampling == "seeds":
        units = data.shape[0]

        def take(idx: np.ndarray) -> np.ndarray:
            return data[idx]  # [n, S, I, E]

    else:
        units = data.size
        flat = data.ravel()

        def take(idx: np.ndarray) -> np.ndarray:
            # Reshaped to [S, I, E] only so that a user statistic sees the usual shape.
            return flat[idx].reshape(idx.shape[:-1] + data.shape)

    if units < 2:
        # Every resample of one unit is the data itself: a zero-width interval would
        # claim a certainty that one seed (or one entry) cannot give.
        raise ValueError(
            f"level_of_resampling={level_of_resampling!r} needs at least 2 units to resample,"
            f" got {units} (data shape {data.shape})"
        )

    def statistic(idx: np.ndarray, axis: int = -1) -> np.ndarray:
        # The percentile method only ever evaluates [batch, units] index rows.
        return batched(take(idx))

    result = scipy.stats.bootstrap(
        (np.arange(units),),
        statistic,
        n_resamples=n_boot,
        batch=chunk,
        vectorized=True,
        confidence_level=level,
        method="percentile",
        rng=gen,
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def bootstrap_ci(
    x: npt.ArrayLike,
    statistic: Callable[[np.ndarray], float] = mean,
    *,
    level: float = 0.90,
    n_boot: int = 2000,
    rng: _Rng,
    level_of_resampling: str = "seeds_and_instances",
) -> Interval:
    """Percentile bootstrap confidence interval of ``statistic`` over ``[S, I, E]`` scores.

    Args:
        x: ``[S, I, E]`` scores (usually normalised returns) of one method.
        statistic: ``mean``, ``iqm`` (both vectorised over the replicates) or any
            callable mapping an ``[S, I, E]`` array to a float (called once per
            replicate).
        level: coverage of the two-sided interval, in (0, 1).
        n_boot: number of bootstrap replicates.
        rng: a ``numpy.random.Generator`` (advanced in place) or an int seed. The
            result is reproducible for a fixed seed, data shape and ``n_boot``.
        level_of_resampling:

            * ``"seeds_and_instances"`` (default): hierarchical, seeds with replacement,
              then instances with replacement within each drawn seed, episodes of a
              (seed, instance) kept together (``_hierarchical_resample``; hand code).
            * ``"seeds"``: whole seeds with replacement (``scipy.stats.bootstrap``;
              needs S >= 2).
            * ``"episodes"``: every entry independently, the naive i.i.d. baseline
              (``scipy.stats.bootstrap``).

            All three use the percentile interval, so that their widths differ only by
            what they resample.

    Returns:
        ``Interval(point=statistic(x), low, high, level)``.
    """
    data = _scores(x, "x")
    _check_bootstrap_args(level, n_boot)
    if level_of_resampling not in RESAMPLING_LEVELS:
        raise ValueError(f"level_of_resampling must be one of {RESAMPLING_LEVELS}, got {level_of_resampling!r}")
    if not callable(statistic):
        raise TypeError(f"statistic must be callable, got {type(statistic).__name__}")
    gen = _generator(rng)
    level = float(level)

    def one_sample_at_a_time(batch: np.ndarray) -> np.ndarray:
        # A user statistic sees one [S, I, E] sample at a time.
        return np.array([float(statistic(sample)) for sample in batch])

    batched = _BATCHED.get(statistic, one_sample_at_a_time)

    # The indices are drawn chunk by chunk in a fixed order, and the chunk size depends
    # only on the data shape, so the replicates do not depend on which statistic is used.
    chunk = max(1, _CHUNK_ENTRIES // data.size)
    if level_of_resampling == "seeds_and_instances":
        replicates = _hierarchical_replicates(data, batched, n_boot, gen, chunk)
        return _percentile_interval(float(statistic(data)), replicates, level)
    low, high = _single_level_interval(data, batched, level, n_boot, gen, chunk, level_of_resampling)
    return Interval(point=float(statistic(data)), low=low, high=high, level=level)


# ---------------------------------------------------- probability of improvement


def _matched_pair(x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    a = _scores(x, "x")
    b = _scores(y, "y")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must be scored on the same instances: x has {a.shape[1]}, y has {b.shape[1]}")
    return a, b


def _u_statistic(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mann-Whitney U of ``x`` over ``y`` along the last axis (other axes broadcast).

    U counts the pairs with x > y, plus 1/2 per tie (scipy computes it from midranks).
    Only the statistic is wanted: the asymptotic method skips the exact p-value
    distribution, which would cost more than the statistic on small samples.
    """
    return scipy.stats.mannwhitneyu(x, y, axis=-1, method="asymptotic").statistic


def _pairwise_wins(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``W[i, s, t]`` = Mann-Whitney U of seed s of x over seed t of y on instance i.

    That is the sum over episodes e of x, f of y of ``[x>y] + 0.5 [x==y]``. ``x`` is
    [S, I, E], ``y`` is [T, I, F]; the result is [I, S, T]. The counts are kept per seed
    pair (U is additive over a split of either sample) so that any resampling of seeds
    and instances can be evaluated from ``W`` alone (see ``_poi_replicates``).
    Instances are processed in chunks to bound the size of the [i, S, T, E + F] arrays
    that the ranking builds.
    """
    xs = np.moveaxis(x, 1, 0)  # [I, S, E]
    ys = np.moveaxis(y, 1, 0)  # [I, T, F]
    n_inst, s, e = xs.shape
    t, f = ys.shape[1:]
    step = max(1, _CHUNK_ENTRIES // (s * t * (e + f)))
    wins = np.empty((n_inst, s, t))
    for start in range(0, n_inst, step):
        a = xs[start : start + step, :, None, :]  # [i, S, 1, E]
        b = ys[start : start + step, None, :, :]  # [i, 1, T, F]
        wins[start : start + step] = _u_statistic(a, b)
    return wins


def probability_of_improvement(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """P(X > Y) of method X over method Y, averaged over instances (rliable's definition).

    For each instance i, every score of X on i (all seeds and episodes, ``n_x = S*E``
    values) is compared with every score of Y on i (``n_y = S'*E'`` values): the
    Mann-Whitney U statistic (``scipy.stats.mannwhitneyu``), counting a win as 1 and a
    tie as 1/2, divided by ``n_x * n_y``. The result is the mean of these per-instance
    probabilities.

    Args:
        x: ``[S, I, E]`` scores of method X.
        y: ``[S', I, E']`` scores of method Y on the same I instances (S' and E' may
            differ from S and E).

    Returns:
        A float in [0, 1]; 0.5 when the methods are indistinguishable, and
        ``probability_of_improvement(x, y) + probability_of_improvement(y, x) == 1``.
    """
    a, b = _matched_pair(x, y)
    n_inst = a.shape[1]
    pooled_x = np.moveaxis(a, 1, 0).reshape(n_inst, -1)  # [I, S*E]
    pooled_y = np.moveaxis(b, 1, 0).reshape(n_inst, -1)  # [I, S'*E']
    u = _u_statistic(pooled_x, pooled_y)
    return float(np.mean(u / (pooled_x.shape[1] * pooled_y.shape[1])))


def _counts(idx: np.ndarray, k: int) -> np.ndarray:
    """Per-row multiplicities: ``[n, m]`` indices in ``[0, k)`` -> ``[n, k]`` counts."""
    n = idx.shape[0]
    offset = (idx + k * np.arange(n)[:, None]).ravel()
    return np.bincount(offset, minlength=n * k).reshape(n, k).astype(np.float64)


def _poi_replicates(
    wins: np.ndarray,
    episodes: tuple[int, int],
    seed_idx_x: np.ndarray,
    seed_idx_y: np.ndarray,
    inst_idx: np.ndarray,
) -> np.ndarray:
    """Probability of improvement of each bootstrap replicate, without resampling scores.

    Replicate b takes X's seeds ``seed_idx_x[b]`` ([n, S]), Y's seeds ``seed_idx_y[b]``
    ([n, S']) and the instances ``inst_idx[b]`` ([n, I]), shared by both methods. A
    seed drawn c times contributes c copies of its scores, so the U count of instance
    i is ``cx^T W_i cy`` with cx, cy the seed multiplicities, and the instance average
    weights instance i by its multiplicity. This equals computing
    ``probability_of_improvement`` on the explicitly resampled arrays, at a fraction
    of the cost.
    """
    n_inst, s, t = wins.shape
    cx = _counts(seed_idx_x, s)  # [n, S]
    cy = _counts(seed_idx_y, t)  # [n, S']
    ci = _counts(inst_idx, n_inst)  # [n, I]
    n_pairs = s * episodes[0] * t * episodes[1]
    per_inst = np.einsum("bs,ist,bt->bi", cx, wins, cy, optimize=True) / n_pairs
    return (ci * per_inst).sum(axis=1) / n_inst


def probability_of_improvement_ci(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    *,
    level: float = 0.90,
    n_boot: int = 2000,
    rng: _Rng,
) -> Interval:
    """Bootstrap confidence interval of ``probability_of_improvement(x, y)``.

    Each replicate resamples, with replacement, the seeds of X and the seeds of Y
    independently (they are separate training runs) and the instances once, shared by
    both methods (the comparison is paired by instance). All episodes of a chosen
    (seed, instance) are kept.

    Args:
        x: ``[S, I, E]`` scores of method X.
        y: ``[S', I, E']`` scores of method Y on the same instances.
        level: coverage of the two-sided percentile interval, in (0, 1).
        n_boot: number of bootstrap replicates.
        rng: a ``numpy.random.Generator`` (advanced in place) or an int seed.

    Returns:
        ``Interval(point=probability_of_improvement(x, y), low, high, level)``.
    """
    a, b = _matched_pair(x, y)
    _check_bootstrap_args(level, n_boot)
    gen = _generator(rng)
    # Hand code: scipy's bootstrap resamples each sample on its own (or pairs them
    # entry by entry); here the seeds of X and of Y are drawn independently while the
    # instances are drawn once for both.
    s, n_inst, e = a.shape
    t, _, f = b.shape
    wins = _pairwise_wins(a, b)
    seed_idx_x = gen.integers(0, s, size=(n_boot, s))
    seed_idx_y = gen.integers(0, t, size=(n_boot, t))
    inst_idx = gen.integers(0, n_inst, size=(n_boot, n_inst))
    replicates = _poi_replicates(wins, (e, f), seed_idx_x, seed_idx_y, inst_idx)
    point = wins.sum(axis=(1, 2)).mean() / (s * e * t * f)
    return _percentile_interval(float(point), replicates, level)


# ------------------------------------------------------------- episode quantities


def success_rate(success: npt.ArrayLike) -> float:
    """Fraction of successful episodes over all ``[S, I, E]`` entries.

    Args:
        success: ``[S, I, E]`` booleans (0/1 integers or floats are accepted too).
    """
    arr = np.asarray(success)
    if arr.ndim != 3:
        raise ValueError(f"success must have 3 dimensions [S, I, E], got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"success is empty (shape {arr.shape})")
    if arr.dtype != np.bool_:
        # Catches NaN too: NaN is neither 0 nor 1.
        if not np.isin(arr, (0, 1)).all():
            raise ValueError("success must be boolean (or contain only 0 and 1)")
    return float(np.mean(arr.astype(bool)))


def _check_gamma(gamma: object) -> float:
    if not isinstance(gamma, numbers.Real) or not (0.0 <= float(gamma) <= 1.0):
        raise ValueError(f"gamma must be a real number in [0, 1], got {gamma!r}")
    return float(gamma)


def discounted_return(rewards: npt.ArrayLike, gamma: float) -> float | np.ndarray:
    """Discounted return ``sum_t gamma**t * r_t`` along the last (time) axis.

    Args:
        rewards: ``[T]`` or ``[..., T]`` per-step rewards, T >= 1.
        gamma: discount factor in [0, 1].

    Returns:
        A float for ``[T]`` input, else an array of the leading shape ``[...]``.
    """
    r = _finite_array(rewards, "rewards")
    if r.ndim < 1:
        raise ValueError("rewards must have a time axis (at least 1 dimension)")
    g = _check_gamma(gamma)
    weights = g ** np.arange(r.shape[-1])  # 0**0 == 1, so gamma = 0 keeps r_0
    out = r @ weights
    return float(out) if r.ndim == 1 else out


def return_variance_vs_horizon(rewards: npt.ArrayLike, gammas: float | Iterable[float]) -> dict[float, np.ndarray]:
    """Variance across rollouts of the truncated discounted return, per horizon.

    For each gamma and each horizon h = 1..T, the sample variance (``ddof=1``) over
    the R rollouts of ``sum_{t<h} gamma**t * r_t``. This is the quantity plotted in
    the paper's Fig. 3: how the spread of the return target grows with the horizon.

    Args:
        rewards: ``[R, T]`` rewards of R >= 2 rollouts of length T.
        gammas: a discount factor or an iterable of them, each in [0, 1].

    Returns:
        ``{gamma: [T] array}``; entry ``h - 1`` is the variance at horizon h.
    """
    r = _finite_array(rewards, "rewards", ndim=2)
    if r.shape[0] < 2:
        raise ValueError(f"need at least 2 rollouts for a sample variance, got {r.shape[0]}")
    given: Iterable[object]
    if isinstance(gammas, numbers.Real):
        given = [gammas]
    elif not isinstance(gammas, Iterable):
        raise ValueError(f"gammas must be a number or an iterable of numbers, got {gammas!r}")
    else:
        given = gammas
    checked = [_check_gamma(g) for g in given]
    if not checked:
        raise ValueError("gammas is empty")
    steps = np.arange(r.shape[1])
    out: dict[float, np.ndarray] = {}
    for g in checked:
        partial = np.cumsum(r * g**steps, axis=1)  # [R, T]: return truncated at h = t + 1
        out[g] = np.var(partial, axis=0, ddof=1)
    return out
