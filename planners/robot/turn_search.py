"""Local search that improves a zone order under the turn-aware calibrated model (the "+turns" of
a plan method such as ``exact+turns``; "refine" in this toolkit means retiming an episode,
``combrl refine``).

The exact programmes optimise additive leg costs; the controller's real leg time also grows with
the turn it makes at a zone (about 20 steps per radian, see ``CalibratedModel``), which no
per-arc matrix can express. Starting from the exact order, this tries every 2-opt reversal and
every single-zone move, all evaluated at once with numpy, and takes the best until none helps.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from combrl.envs import Instance
from combrl.envs.rules import counted_entries

from .travel import TurnAwareModel

__all__ = ["turn_search_order", "score_orders"]


def score_orders(instance: Instance, orders: np.ndarray, model: TurnAwareModel) -> np.ndarray:
    """[K] score of each full order [K, N] (lower is better).

    PointTSP: predicted step of the last entry. TimedTSP: orders are played until a deadline ends
    them (SPEC section 3); the score ranks more zones entered first, then the earlier last entry.
    """
    times = model.arrival_times(instance, orders)
    if instance.deadlines is None:
        return times[:, -1]
    visits = counted_entries(times, np.asarray(instance.deadlines)[orders])  # [K]
    last = np.where(visits > 0, times[np.arange(len(orders)), np.maximum(visits - 1, 0)], 0.0)
    return -visits * 1e6 + last


def _neighbours(order: np.ndarray) -> np.ndarray:
    """[K, N] every 2-opt reversal and every move of one zone to another position."""
    n = len(order)
    out: list[np.ndarray] = []
    for i in range(n - 1):
        for j in range(i + 1, n):
            cand = order.copy()
            cand[i : j + 1] = cand[i : j + 1][::-1]
            out.append(cand)
    for i in range(n):
        rest = np.delete(order, i)
        for j in range(n):
            if j != i:
                out.append(np.insert(rest, j, order[i]))
    return np.array(out)


def turn_search_order(
    instance: Instance, order: npt.ArrayLike, model: TurnAwareModel, max_rounds: int = 100
) -> tuple[np.ndarray, float]:
    """(better order, its score): best-improvement local search from ``order`` (all N zones)."""
    current = np.asarray(order, dtype=np.int64)
    best = float(score_orders(instance, current[None], model)[0])
    for _ in range(max_rounds):
        candidates = _neighbours(current)
        scores = score_orders(instance, candidates, model)
        k = int(scores.argmin())
        if scores[k] >= best - 1e-9:
            break
        current, best = candidates[k], float(scores[k])
    return current, best
