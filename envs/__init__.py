"""combrl tasks: PointTSP, TimedTSP and ColourMatch as Gymnasium environments on MuJoCo.

Importing this package registers ``combrl/PointTSP-v0``, ``combrl/TimedTSP-v0`` and
``combrl/ColourMatch-v0`` for ``gymnasium.make`` and ``gymnasium.make_vec``. The plan-guided
variants (SPEC section 5) live in :mod:`envs.variants` and take their planner as an argument;
``import combrl.planners.robot`` registers them as ``combrl/<Task>-Ordered-v0`` and ``combrl/<Task>-Goal-v0``
with the exact planner as default, since this package imports nothing above it.

Importing changes nothing in the process environment. Rendering works without a display and
without ``MUJOCO_GL`` set: the renderer then picks an offscreen backend itself (EGL, then OSMesa).
"""

import gymnasium

from . import rules
from .env import TaskEnv, TaskVectorEnv
from .instances import (
    EVALUATION_SEEDS,
    HORIZON,
    MAX_INSTANCE_SEED,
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
from .play import EpisodeRecord, play_episodes
from .variants import GoalEnv, GoalVectorEnv, OrderedEnv, OrderedVectorEnv, variant_id
from .world import MAX_SPEED, PointWorld

__all__ = [
    "ENV_IDS",
    "EpisodeRecord",
    "GoalEnv",
    "GoalVectorEnv",
    "OrderedEnv",
    "OrderedVectorEnv",
    "EVALUATION_SEEDS",
    "HORIZON",
    "MAX_INSTANCE_SEED",
    "MAX_SPEED",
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
    "play_episodes",
    "rules",
    "task_spec",
    "variant_id",
]

ENV_IDS = {name: spec.env_id for name, spec in TASKS.items()}


def _register() -> None:
    for name, env_id in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="combrl.envs.env:TaskEnv",
            vector_entry_point="combrl.envs.env:TaskVectorEnv",
            max_episode_steps=HORIZON,
            kwargs={"task": name},
        )


_register()
