"""From an env instance to its planning problem, its plan and its certified upper bound."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from combrl.envs import HORIZON, Instance
from combrl.envs.rules import COOLDOWN_STEPS, bonus_bound, counted_entries, hamming_distance

from ..problems import ColourProblem, DeadlineTSPProblem, Plan, SolverOptions, TSPProblem
from ..solve import solve
from .bound import inertial_bound
from .travel import CalibratedModel, LowerBoundModel, TravelModel, TurnAwareModel
from .turn_search import turn_search_order

__all__ = [
    "CANDIDATE_SCALES",
    "candidate_plans",
    "plan_instance",
    "problem_for",
    "straight_line_bound",
    "upper_bound",
]

CANDIDATE_SCALES = (1.0, 0.85, 0.7, 0.55, 0.4)
""":func:`candidate_plans`: factors on the calibrated model's per-leg and per-radian costs."""
DEADLINE_SCALES = (1.6, 1.7, 1.75, 1.8, 1.85, 1.9, 2.0)
""":func:`candidate_plans`, TimedTSP only: factors on the straight-line model. Driven episodes take
1.6-2x its times, so its deadline programme under these factors picks orders that keep the
deadlines at about the real pace; on maps 1000001 and 1000097, where the calibrated model's
orders all end early, they enter every zone (scripted returns 24.4 and 24.5, against 7 and 14)."""


@dataclasses.dataclass(frozen=True)
class ScaledModel:
    """A travel model with every leg ``factor`` times as long as ``base``'s."""

    base: TravelModel
    factor: float

    def matrix(self, instance: Instance) -> np.ndarray:
        return self.factor * self.base.matrix(instance)


def problem_for(
    instance: Instance, model: TravelModel | None = None
) -> TSPProblem | DeadlineTSPProblem | ColourProblem:
    """The instance's problem with travel times from ``model`` (default: calibrated).

    Node 0 is the robot's start and node i + 1 zone i.
    """
    model = model or CalibratedModel()
    travel = model.matrix(instance)
    name = f"{instance.task}-{instance.seed}"
    if instance.task == "PointTSP":
        return TSPProblem(travel, start=0, closed=False, name=name)
    if instance.task == "TimedTSP":
        assert instance.deadlines is not None  # Instance requires them of a TimedTSP instance
        deadlines = np.concatenate([[HORIZON], instance.deadlines])
        return DeadlineTSPProblem(travel, deadlines, name=name)
    assert instance.colours is not None  # Instance requires them of a ColourMatch instance
    return ColourProblem(travel, instance.colours, cooldown=COOLDOWN_STEPS, name=name)


def plan_instance(
    instance: Instance,
    model: TravelModel | None = None,
    options: SolverOptions | None = None,
    turn_search: bool = True,
) -> Plan:
    """A plan for ``instance``: its ``zone_order`` is the zones to enter, in order.

    TSP tasks: the solver's order under the model's additive leg times, then (``turn_search``, with a
    model that predicts turns) a local search under the turn-aware times; the plan's ``cost`` and
    ``arrivals`` are then the turn-aware predictions and ``optimal`` is False.
    """
    model = model or CalibratedModel()
    problem = problem_for(instance, model)
    if isinstance(problem, ColourProblem):
        return solve(problem, SolverOptions(method="exact") if options is None else options)
    plan = solve(problem, options)
    if not turn_search or not isinstance(model, TurnAwareModel):
        return plan
    began = time.perf_counter()
    first = list(plan.zone_order)
    rest = [z for z in range(instance.n_zones) if z not in first]
    order, _ = turn_search_order(instance, first + rest, model)
    times = model.arrival_times(instance, order[None])[0]
    visits = instance.n_zones
    if instance.deadlines is not None:
        visits = int(counted_entries(times, np.asarray(instance.deadlines)[order]))
    kept = order[:visits]
    return dataclasses.replace(
        plan,
        order=tuple(int(z) + 1 for z in kept),
        cost=float(times[visits - 1]) if visits else 0.0,
        optimal=False,
        method=f"{plan.method}+turns",
        runtime_s=plan.runtime_s + time.perf_counter() - began,
        arrivals=tuple(float(t) for t in times[:visits]),
        visits=visits if instance.deadlines is not None else plan.visits,
    )


def candidate_plans(instance: Instance, scales: tuple[float, ...] = CANDIDATE_SCALES) -> list[Plan]:
    """Plans worth driving in the env, for a search that keeps the best episode: the default
    plan (:func:`plan_instance`) and plans under calibrated models whose per-leg and per-turn
    costs are scaled by ``scales`` (below 1: a faster controller than the fitted one). Those
    orders differ where the default model's margins decide; on TimedTSP a plan that predicts a
    missed deadline under the default model may enter every zone when driven. TimedTSP also
    gets the plans of the straight-line model scaled by :data:`DEADLINE_SCALES`. Duplicates of
    an order are dropped."""
    base = CalibratedModel()
    models: list[TravelModel] = [
        dataclasses.replace(base, offset=base.offset * scale, per_radian=base.per_radian * scale) for scale in scales
    ]
    if instance.deadlines is not None:
        models += [ScaledModel(LowerBoundModel(), factor) for factor in DEADLINE_SCALES]
    plans: list[Plan] = []
    for model in models:
        plan = plan_instance(instance, model)
        if all(plan.order != p.order for p in plans):
            plans.append(plan)
    return plans


def straight_line_bound(instance: Instance) -> tuple[float, Plan]:
    """The exact optimum under :class:`LowerBoundModel` (SPEC section 6), and the plan that attains
    it: PointTSP 15 plus the bonus of the fastest possible finish; TimedTSP the most zones
    reachable before a deadline (plus the bonus if that is all of them); ColourMatch H(s0) plus
    the bonus of the fastest solution. Milliseconds; looser than :func:`upper_bound`."""
    plan = solve(problem_for(instance, LowerBoundModel()), SolverOptions(method="exact"))
    n = instance.n_zones
    if instance.task == "PointTSP":
        return n + bonus_bound(plan.cost), plan
    if instance.task == "TimedTSP":
        assert plan.visits is not None  # solve_deadline always counts the zones its plan enters
        return (n + bonus_bound(plan.cost) if plan.visits == n else float(plan.visits)), plan
    assert instance.colours is not None  # Instance requires them of a ColourMatch instance
    return float(hamming_distance(instance.colours)) + bonus_bound(plan.cost), plan


def upper_bound(instance: Instance) -> tuple[float, Plan]:
    """A return that no trajectory on ``instance`` can beat, and the plan of
    :func:`straight_line_bound`.

    The smaller of two proofs: :func:`straight_line_bound` and ``planners.robot.bound.inertial_bound``
    (the robot's inertia at turns; about 3 s per map). Both are sound, so their minimum is.
    """
    straight, plan = straight_line_bound(instance)
    return min(straight, inertial_bound(instance).value), plan
