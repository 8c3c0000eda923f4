"""Best-known scores, the toolkit's first use: plan every instance, bound it, drive the plan.

:func:`best_known` plans each instance (exact programme or OR-Tools under the calibrated travel
model), computes its certified upper bound (the exact optimum under a travel model no trajectory
can beat), drives the plan through the MuJoCo env with the scripted controller, checks that no
return exceeds its bound, and records returns and bounds in the best-known store, which only
ever raises a score. The ``combrl solve`` command calls it and prints :func:`format_summary`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from collections.abc import Iterable, Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

import envs
from planners import SolverOptions, plan_instance, run_plans, upper_bound

from .runner import distinct_maps
from .store import DEFAULT_STORE_PATH, BestKnownStore

__all__ = ["BASELINE_METHOD", "SoundnessError", "TaskScores", "best_known", "format_summary"]

BASELINE_METHOD = "scripted"
"""The method name of the training-free baseline (planner + scripted controller), the same
whether its scores come from ``combrl solve`` or ``combrl evaluate --policy scripted``; the plan's
own method (e.g. ``exact+turns``) is kept in each score's provenance."""

TSP_METHODS = ("exact", "ortools")
"""Backends for the TSP tasks; ColourMatch always uses its exact search."""


class SoundnessError(RuntimeError):
    """A driven return exceeded its certified upper bound: the bound (or the env) is wrong."""


@dataclasses.dataclass(frozen=True)
class TaskScores:
    """What :func:`best_known` found on one task. Arrays are [I], one entry per instance."""

    task: str
    planner: str
    """The backend that planned the TSP tasks (``exact`` for ColourMatch, always)."""
    seeds: tuple[int, ...]
    returns: np.ndarray
    """The driven episode's undiscounted return."""
    bounds: np.ndarray
    """The certified upper bound on any return of the instance."""
    success: np.ndarray
    solver_s: np.ndarray
    """Planner runtime per instance, seconds."""
    new_best: int
    """Instances whose best-known score this run raised (0 without a store)."""
    seconds: float
    """Wall time of the whole task: planning, bounds, driving and recording."""

    @property
    def fraction_of_bound(self) -> np.ndarray:
        """[I] return / certified upper bound, in [0, 1]."""
        return self.returns / self.bounds


def _open_store(store: BestKnownStore | str | Path | None) -> AbstractContextManager[BestKnownStore | None]:
    """A context giving an open store: one passed in stays open; a path is opened and closed."""
    if store is None or isinstance(store, BestKnownStore):
        return contextlib.nullcontext(store)
    return BestKnownStore(store)


def best_known(
    tasks: str | Iterable[str] = tuple(envs.TASKS),
    seeds: Sequence[int] = envs.EVALUATION_SEEDS,
    *,
    method: Literal["exact", "ortools"] = "exact",
    store: BestKnownStore | str | Path | None = DEFAULT_STORE_PATH,
    version: str = "unknown",
    progress: bool = False,
) -> list[TaskScores]:
    """Plan, bound and drive every instance of each task; record the scores in ``store``.

    ``tasks``: task names (any case, e.g. ``"pointtsp"``) or one name; ``seeds``: instance seeds
    (default: the 100 evaluation maps). ``method``: the TSP backend, ``exact`` or ``ortools``.
    ``store``: a :class:`BestKnownStore`, a path (opened and closed here) or None (record
    nothing). ``progress`` shows a bar on a terminal. Raises ``SoundnessError`` if a return ever
    exceeds its bound, before anything of that task is recorded.
    """
    names = [tasks] if isinstance(tasks, str) else list(tasks)
    names = [envs.canonical_task_name(t) for t in names]
    if not names:
        raise ValueError("no tasks given: name at least one of " + ", ".join(envs.TASKS))
    if method not in TSP_METHODS:
        raise ValueError(f"unknown planner method {method!r}; choose one of {', '.join(TSP_METHODS)}")
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("no instance seeds given")
    distinct_maps(seeds)
    options = SolverOptions(method=method)
    summaries = []
    with _open_store(store) as db:
        for task in names:
            began = time.perf_counter()
            colour = task == "ColourMatch"
            instances = [envs.make_instance(task, s) for s in seeds]
            plans, bounds = [], []
            for inst in tqdm(
                instances,
                desc=f"{task}: planning",
                unit="map",
                leave=False,
                disable=not (progress and sys.stderr.isatty()),
            ):
                plans.append(plan_instance(inst, options=None if colour else options))
                bounds.append(upper_bound(inst)[0])
            results = run_plans(instances, plans)
            returns = np.array([r.episode_return for r in results])
            bound_array = np.array(bounds)
            unsound = np.flatnonzero(returns > bound_array + 1e-9)
            if unsound.size:
                k = unsound[0]
                raise SoundnessError(
                    f"{task} map {seeds[k]}: return {returns[k]:.6f} exceeds its certified upper bound "
                    f"{bound_array[k]:.6f}; the bound is unsound (nothing of {task} was recorded)"
                )
            new_best = 0
            if db is not None:
                # The instances were made from these seeds, in this order.
                for seed, plan, result, bound in zip(seeds, plans, results, bound_array, strict=True):
                    db.set_upper_bound(task, seed, float(bound))
                    new_best += db.offer(
                        task, seed, result.episode_return, method=BASELINE_METHOD, version=version, plan=plan.to_dict()
                    )
            summaries.append(
                TaskScores(
                    task=task,
                    planner="exact" if colour else method,
                    seeds=seeds,
                    returns=returns,
                    bounds=bound_array,
                    success=np.array([r.success for r in results]),
                    solver_s=np.array([p.runtime_s for p in plans]),
                    new_best=int(new_best),
                    seconds=time.perf_counter() - began,
                )
            )
    return summaries


def format_summary(scores: TaskScores) -> str:
    """A Markdown table of one task's :class:`TaskScores` (what ``combrl solve`` prints)."""
    ms = 1e3 * scores.solver_s
    return "\n".join(
        [
            f"{scores.task} ({len(scores.seeds)} maps, planner {scores.planner})",
            "| mean return | mean upper bound | mean return / bound | success | solver ms (median, max) "
            "| new best | total s |",
            "|---|---|---|---|---|---|---|",
            f"| {scores.returns.mean():.3f} | {scores.bounds.mean():.3f} | "
            f"{scores.fraction_of_bound.mean():.3f} | {scores.success.mean():.2f} | "
            f"{np.median(ms):.1f}, {ms.max():.1f} | {scores.new_best} | {scores.seconds:.1f} |",
        ]
    )
