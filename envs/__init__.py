"""combrl tasks: PointTSP, TimedTSP and ColourMatch as Gymnasium environments on MuJoCo.

Importing this package registers ``combrl/PointTSP-v0``, ``combrl/TimedTSP-v0`` and
``combrl/ColourMatch-v0`` for ``gymnasium.make`` and ``gymnasium.make_vec``, and their plan-guided
variants ``combrl/<Task>-Ordered-v0`` and ``combrl/<Task>-Goal-v0`` (SPEC section 5).
"""

import os

# Offscreen rendering without a display needs EGL; MuJoCo picks its GL backend at import.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import gymnasium  # noqa: E402

from . import rules  # noqa: E402
from .env import TaskEnv, TaskVectorEnv  # noqa: E402
from .instances import (  # noqa: E402
    EVALUATION_SEEDS,
    HORIZON,
    TASKS,
    TRAINING_SEEDS,
    ZONE_RADIUS,
    Instance,
    InstanceError,
    TaskSpec,
    canonical_task_name,
    evaluation_instances,
    make_instance,
    task_spec,
)
from .world import PointWorld  # noqa: E402

__all__ = [
    "ENV_IDS",
    "EVALUATION_SEEDS",
    "HORIZON",
    "TASKS",
    "TRAINING_SEEDS",
    "ZONE_RADIUS",
    "Instance",
    "InstanceError",
    "PointWorld",
    "TaskEnv",
    "TaskSpec",
    "TaskVectorEnv",
    "canonical_task_name",
    "evaluation_instances",
    "make_instance",
    "rules",
    "task_spec",
]

ENV_IDS = {name: spec.env_id for name, spec in TASKS.items()}


def _register() -> None:
    for name, env_id in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="envs.env:TaskEnv",
            vector_entry_point="envs.env:TaskVectorEnv",
            max_episode_steps=HORIZON,
            kwargs={"task": name},
        )


_register()


# --- plan-guided variants (SPEC section 5); ids as envs.variants.variant_id builds them ---------
def _register_variants() -> None:
    """``combrl/<Task>-Ordered-v0`` and ``combrl/<Task>-Goal-v0`` for the three tasks."""
    for name in TASKS:
        for variant in ("Ordered", "Goal"):
            env_id = f"combrl/{name}-{variant}-v0"
            if env_id in gymnasium.registry:
                continue
            gymnasium.register(
                id=env_id,
                entry_point=f"envs.variants:{variant}Env",
                vector_entry_point=f"envs.variants:{variant}VectorEnv",
                max_episode_steps=HORIZON,
                kwargs={"task": name},
            )


_register_variants()
# --- end of plan-guided variants --------------------------------------------------------------
