"""The plan-guided envs (SPEC section 5) with the exact planner as their default.

``envs.variants`` holds the envs and takes the planner as an argument, so that ``envs`` imports
nothing above it; this module, one layer up, registers the ids ``combrl/<Task>-Ordered-v0`` and
``combrl/<Task>-Goal-v0`` with :func:`zone_order` as the default planner. ``import planners`` runs it.
"""

from __future__ import annotations

import gymnasium

from envs import HORIZON, TASKS, Instance
from envs.variants import VARIANTS, variant_id

from .tasks import plan_instance

__all__ = ["register_guided_envs", "zone_order"]


def zone_order(instance: Instance) -> list[int]:
    """The zone order of :func:`planners.plan_instance` (exact solver, calibrated travel model):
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
                entry_point=f"envs.variants:{variant}Env",
                vector_entry_point=f"envs.variants:{variant}VectorEnv",
                max_episode_steps=HORIZON,
                kwargs={"task": task, "planner": zone_order},
            )
