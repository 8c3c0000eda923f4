"""The plan-guided envs (SPEC section 5) with the exact planner as their default.

``envs.variants`` holds the envs and takes the planner as an argument, so that ``envs`` imports
nothing above it; this module, one layer up, registers the ids ``combrl/<Task>-Ordered-v0`` and
``combrl/<Task>-Goal-v0`` with :func:`zone_order` as the default planner. ``import combrl.planners.robot`` runs it.
"""

from __future__ import annotations

import gymnasium
import numpy as np

from combrl.envs import HORIZON, TASKS, Instance
from combrl.envs.variants import VARIANTS, variant_id

from ..problems import SolverOptions, TSPProblem
from ..solve import solve
from .tasks import plan_instance

__all__ = ["ortools_zone_order", "register_guided_envs", "zone_order"]

REFERENCE_ORTOOLS = SolverOptions(method="ortools", ortools_search="greedy-descent")
"""The reference's OR-Tools settings: PATH_CHEAPEST_ARC, then its default local search."""


def ortools_zone_order(instance: Instance) -> list[int]:
    """The paper's TSP-solver order (its reference ``get_optim_route``): OR-Tools on the closed
    tour from the robot's start through every zone and back, on straight-line distances, with
    the reference's search (:data:`REFERENCE_ORTOOLS`). TSP tasks only; on TimedTSP the deadlines
    are ignored, as the reference's solver would ignore them."""
    if instance.colours is not None:
        raise ValueError("the OR-Tools zone order is a tour for the TSP tasks; ColourMatch has no tour to order")
    points = np.vstack([instance.robot_xy, instance.zones])
    distances = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    plan = solve(TSPProblem(distances, start=0, closed=True), REFERENCE_ORTOOLS)
    return list(plan.zone_order)


def zone_order(instance: Instance) -> list[int]:
    """The zone order of :func:`planners.robot.plan_instance` (exact solver, calibrated travel model):
    the default planner of the plan-guided envs."""
    return list(plan_instance(instance).zone_order)


def register_guided_envs() -> None:
    """Register ``combrl/<Task>-{Ordered,Goal}-v0`` for the three tasks (idempotent).

    ``gymnasium.make(id, planner=...)`` still takes any other planner."""
    for task in TASKS:
        for variant in VARIANTS:
            env_id = variant_id(task, variant)
            if env_id in gymnasium.registry:
                continue
            gymnasium.register(
                id=env_id,
                entry_point=f"combrl.envs.variants:{variant}Env",
                vector_entry_point=f"combrl.envs.variants:{variant}VectorEnv",
                max_episode_steps=HORIZON,
                kwargs={"task": task, "planner": zone_order},
            )
