"""Shared by the benchmark scripts: timing a step function, stepping an env with random actions,
writing the JSON reports."""

from __future__ import annotations

import itertools
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from combrl.envs._io import atomic_write  # the one atomic writer of the project (envs is the base layer)


def write_json(report: dict, out: str | Path) -> Path:
    """Write ``report`` to ``out`` atomically (a reader never sees half a file) and say where."""
    out = atomic_write(out, json.dumps(report, indent=1))
    print(f"wrote {out}")
    return out


def median_rate(fn: Callable[[], object], steps_per_call: int, calls: int, repeats: int) -> float:
    """Steps/s of ``calls`` calls of ``fn`` (each ``steps_per_call`` steps): median of ``repeats``
    timings after one warm-up call."""
    fn()
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        rates.append(steps_per_call * calls / (time.perf_counter() - start))
    return statistics.median(rates)


def random_stepper(env: Any, num_envs: int) -> Callable[[], object]:
    """A no-argument function stepping the vector ``env`` with the next of 64 fixed uniform random
    action batches (seed 0), so that every benchmark drives its env alike."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(64, num_envs, 2)).astype(np.float32)
    batches = itertools.cycle(actions)
    return lambda: env.step(next(batches))


def cycle_share(values: list[float], period: int = 8) -> float:
    """The share of the detrended series' variance explained by the update's phase mod ``period``:
    near 1 when a per-update statistic cycles with the phase of the horizon (PointTSP's 2 000 steps
    are 8 updates of 250 when every env resets together), about ``(period - 1) / (n - 2)`` by chance
    for ``n`` updates."""
    series = np.asarray(values, dtype=np.float64)
    x = np.arange(len(series))
    y = series - np.polyval(np.polyfit(x, series, 1), x)
    total = float(np.sum((y - y.mean()) ** 2))
    # A straight line leaves only rounding error, whose pattern means nothing.
    if total <= 1e-20 * max(1.0, float(np.sum(series**2))):
        return 0.0
    phase = x % period
    explained = sum(np.sum(phase == p) * (y[phase == p].mean() - y.mean()) ** 2 for p in np.unique(phase))
    return float(explained / total)
