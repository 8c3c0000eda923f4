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

from combrl import envs
from combrl.planners import SolverOptions
from combrl.planners.robot import OptimiserOptions, candidate_plans, optimise_episodes, plan_instance, run_plans
from combrl.planners.robot.bound import inertial_bound
from combrl.planners.robot.optimise import encode_actions
from combrl.planners.robot.tasks import CANDIDATE_SCALES, straight_line_bound
from combrl.planners.robot.travel import MEASURED_ENVELOPES

from .references import ensure_references
from .runner import distinct_maps
from .store import DEFAULT_STORE_PATH, BestKnownStore

__all__ = ["BASELINE_METHOD", "OPTIMISED_METHOD", "SoundnessError", "TaskScores", "best_known", "format_summary"]

BASELINE_METHOD = "scripted"
"""The method name of the training-free baseline (planner + scripted controller), the same
whether its scores come from ``combrl solve`` or ``combrl evaluate --policy scripted``; the plan's
own method (e.g. ``exact+turns``) is kept in each score's provenance."""

OPTIMISED_METHOD = BASELINE_METHOD + "+mpc"
"""The method name of an episode found by the trajectory optimiser (``planners.robot.optimise``)
around the scripted controller; its provenance holds the episode's actions."""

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
    """The best undiscounted return this run drove (the optimiser's, where it ran)."""
    scripted: np.ndarray
    """The scripted controller's return (equal to ``returns`` without the optimiser)."""
    bounds: np.ndarray
    """The certified upper bound on any return of the instance."""
    success: np.ndarray
    solver_s: np.ndarray
    """Planner runtime per instance, seconds."""
    new_best: int
    """Instances whose best-known score this run raised (0 without a store)."""
    seconds: float
    """Wall time of the whole task: planning, bounds, driving, optimising and recording."""
    optimiser: OptimiserOptions | None = None
    stored: np.ndarray | None = None
    """The store's best-known return per instance after this run (the shipped references and
    every earlier run included); None without a store."""
    straight_bounds: np.ndarray | None = None
    """The straight-line bound (``planners.robot.tasks.straight_line_bound``) that ``bounds`` tightens."""

    @property
    def fraction_of_bound(self) -> np.ndarray:
        """[I] return / certified upper bound, in [0, 1]."""
        return self.returns / self.bounds


def _open_store(store: BestKnownStore | str | Path | None) -> AbstractContextManager[BestKnownStore | None]:
    """A context giving an open store: one passed in stays open; a path is opened and closed."""
    if store is None or isinstance(store, BestKnownStore):
        return contextlib.nullcontext(store)
    return BestKnownStore(store)


def _certified_bound(instance: envs.Instance, db: BestKnownStore | None) -> tuple[float, float]:
    """The instance's certified upper bound (``planners.robot.upper_bound``'s value), and the
    straight-line bound it tightens.

    Its inertial half takes ~3 s a map, so a bound the store already holds that is tighter than
    the straight-line one (milliseconds) is taken as it is: it was certified when it was
    recorded (the shipped references' bounds are this same computation) and the store keeps the
    smallest bound ever given.
    """
    straight, _ = straight_line_bound(instance)
    if db is not None and instance.seed is not None:
        row = db.get(instance.task, instance.seed)
        if row is not None and row.upper_bound is not None and row.upper_bound < straight - 1e-9:
            return row.upper_bound, straight
    return min(straight, inertial_bound(instance).value), straight


def best_known(
    tasks: str | Iterable[str] = tuple(envs.TASKS),
    seeds: Sequence[int] = envs.EVALUATION_SEEDS,
    *,
    method: Literal["exact", "ortools"] = "exact",
    store: BestKnownStore | str | Path | None = DEFAULT_STORE_PATH,
    version: str = "unknown",
    progress: bool = False,
    optimiser: OptimiserOptions | None = None,
) -> list[TaskScores]:
    """Plan, bound and drive every instance of each task; record the scores in ``store``.

    ``tasks``: task names (any case, e.g. ``"pointtsp"``) or one name; ``seeds``: instance seeds
    (default: the 100 evaluation maps). ``method``: the TSP backend, ``exact`` or ``ortools``.
    ``store``: a :class:`BestKnownStore`, a path (opened and closed here) or None (record
    nothing). ``progress`` shows a bar on a terminal. ``optimiser``: also search for better
    episodes around the scripted one (``planners.robot.optimise_episodes``, with this budget); each is
    re-played from its actions before it is offered, as method ``scripted+mpc`` with its actions
    in the provenance. Raises ``SoundnessError`` if a return ever exceeds its bound, before
    anything of that task is recorded.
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
        if db is not None:
            ensure_references(db)  # a first use: the shipped references come in before any new score
        for task in names:
            began = time.perf_counter()
            colour = task == "ColourMatch"
            instances = [envs.make_instance(task, s) for s in seeds]
            plans, bounds, straight_bounds = [], [], []
            for inst in tqdm(
                instances,
                desc=f"{task}: planning",
                unit="map",
                leave=False,
                disable=not (progress and sys.stderr.isatty()),
            ):
                plans.append(plan_instance(inst, options=None if colour else options))
                bound, straight = _certified_bound(inst, db)
                bounds.append(bound)
                straight_bounds.append(straight)
            results = run_plans(instances, plans)
            scripted = np.array([r.episode_return for r in results])
            optimised = (
                optimise_episodes(
                    instances,
                    # The default plan, then the plans of faster models (planners.candidate_plans).
                    [
                        [p, *(c for c in candidate_plans(inst, CANDIDATE_SCALES[1:]) if c.order != p.order)]
                        for p, inst in zip(plans, instances, strict=True)
                    ],
                    optimiser,
                    progress=f"{task}: optimising" if progress else None,
                )
                if optimiser is not None
                else []
            )
            returns, success = scripted, np.array([r.success for r in results])
            if optimised:  # the better of the two episodes of each map
                better = np.array([e.episode_return for e in optimised]) > scripted
                returns = np.where(better, [e.episode_return for e in optimised], scripted)
                success = np.where(better, [e.success for e in optimised], success)
            bound_array = np.array(bounds)
            # The returns driven here, and those the store holds from before (a new bound must
            # hold for every episode that ever happened).
            known = returns if db is None else np.fmax(returns, db.best_returns(task, seeds))
            unsound = np.flatnonzero(known > bound_array + 1e-9)
            if unsound.size:
                k = unsound[0]
                raise SoundnessError(
                    f"{task} map {seeds[k]}: return {known[k]:.6f} exceeds its certified upper bound "
                    f"{bound_array[k]:.6f}; the bound is unsound (nothing of {task} was recorded)"
                )
            new_best, stored = 0, None
            if db is not None:
                # The instances were made from these seeds, in this order; a map counts once
                # as raised, whether its scripted or its optimised episode raised it.
                for i, (seed, plan, result, bound) in enumerate(zip(seeds, plans, results, bound_array, strict=True)):
                    db.set_upper_bound(task, seed, float(bound))
                    raised = False
                    if optimised:
                        # Offered first: of equal returns the store keeps the first, and this one
                        # carries the actions that re-play it.
                        episode = optimised[i]
                        provenance = {
                            **episode.plan.to_dict(),
                            "actions": encode_actions(episode.actions),
                            "optimiser": optimiser.to_dict() if optimiser else None,
                            "scripted_return": episode.scripted_return,
                        }
                        value = episode.episode_return
                        raised = db.offer(task, seed, value, method=OPTIMISED_METHOD, version=version, plan=provenance)
                    raised |= db.offer(
                        task, seed, result.episode_return, method=BASELINE_METHOD, version=version, plan=plan.to_dict()
                    )
                    new_best += raised
                stored = db.best_returns(task, seeds)
            summaries.append(
                TaskScores(
                    task=task,
                    planner="exact" if colour else method,
                    seeds=seeds,
                    returns=returns,
                    scripted=scripted,
                    bounds=bound_array,
                    straight_bounds=np.array(straight_bounds),
                    success=success,
                    solver_s=np.array([p.runtime_s for p in plans]),
                    new_best=int(new_best),
                    seconds=time.perf_counter() - began,
                    optimiser=optimiser,
                    stored=stored,
                )
            )
    return summaries


def format_summary(scores: TaskScores) -> str:
    """A Markdown table of one task's :class:`TaskScores` (what ``combrl solve`` prints); with the
    optimiser, the scripted controller's own figures beside the optimised ones; with a store,
    its best-known returns after this run (what normalised scores divide by) and their fraction
    of the bound."""
    ms = 1e3 * scores.solver_s
    fraction = scores.fraction_of_bound
    title = f"{scores.task} ({len(scores.seeds)} maps, planner {scores.planner}"
    if scores.optimiser is not None:
        title += f", optimiser budget {scores.optimiser.budget} steps per map"
    head = "| mean return | mean upper bound | mean return / bound | worst map / bound | success "
    cells = (
        f"| {scores.returns.mean():.3f} | {scores.bounds.mean():.3f} | {fraction.mean():.3f} | "
        f"{fraction.min():.3f} | {scores.success.mean():.2f} "
    )
    if scores.straight_bounds is not None:
        head += "| straight-line bound "
        cells += f"| {scores.straight_bounds.mean():.3f} "
    if scores.optimiser is not None:
        head += "| scripted return | scripted / bound "
        cells += f"| {scores.scripted.mean():.3f} | {(scores.scripted / scores.bounds).mean():.3f} "
    if scores.stored is not None:
        head += "| store's best-known | best-known / bound "
        cells += f"| {scores.stored.mean():.3f} | {(scores.stored / scores.bounds).mean():.3f} "
    head += "| solver ms (median, max) | new best | total s |"
    cells += f"| {np.median(ms):.1f}, {ms.max():.1f} | {scores.new_best} | {scores.seconds:.1f} |"
    return "\n".join([title + ")", head, "|" + "---|" * (head.count("|") - 1), cells, "", bound_ingredients()])


def bound_ingredients() -> str:
    """One line naming what the certified bound rests on that is measured, not derived, and the
    margin of each (``combrl solve`` prints it under its table)."""
    measured = ", ".join(
        f"{name} {value} {unit} ({100 * (value / seen - 1):.1f} % above the largest measured, {seen})"
        for name, value, unit, seen in MEASURED_ENVELOPES
    )
    return (
        f"upper bound: derived from the model's masses, damping and force limits except {measured} "
        "(planners.robot.travel; tests/planners/robot/test_bound.py measures them)"
    )
