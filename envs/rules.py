"""The task rules (SPEC section 3) as pure functions over a batch of task states.

Nothing here knows about MuJoCo: a step takes the task state and the robot's post-physics position
and returns a new state plus the step's rewards and flags. The single env, the batched env, the
planners' tests and the evaluation's sanity checks all share this one definition.

Shapes: B = batch, N = zones. Positions are metres, times are env steps.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .instances import HORIZON, TASKS, ZONE_RADIUS, Instance, TaskSpec, task_spec

__all__ = [
    "COOLDOWN_STEPS",
    "N_COLOURS",
    "TIME_BONUS",
    "StepOutcome",
    "TaskState",
    "hamming_distance",
    "initial_state",
    "merge_rows",
    "step",
    "zone_observation",
]

TIME_BONUS = 0.01
"""λ: reward per step left in the horizon when the goal is reached."""
COOLDOWN_STEPS = 150
"""ColourMatch: steps a zone ignores the robot after its colour changed."""
N_COLOURS = 3


@dataclasses.dataclass(frozen=True)
class TaskState:
    """The combinatorial state of B episodes. Arrays are never modified in place by this module."""

    task: str
    t: np.ndarray
    """[B] int64: env steps completed."""
    zones: np.ndarray
    """[B, N, 2] float64: zone centres."""
    visited: np.ndarray
    """[B, N] bool: TSP tasks, zones entered so far (all False for ColourMatch)."""
    deadlines: np.ndarray | None = None
    """[B, N] int64: TimedTSP deadlines T_i."""
    colours: np.ndarray | None = None
    """[B, N] int64: ColourMatch colours in {0, 1, 2}."""
    cooldown: np.ndarray | None = None
    """[B, N] int64: ColourMatch steps until a zone reacts again."""

    @property
    def batch_size(self) -> int:
        return len(self.t)

    @property
    def spec(self) -> TaskSpec:
        return TASKS[self.task]


@dataclasses.dataclass(frozen=True)
class StepOutcome:
    """What one step of the rules produced, per episode ([B] arrays)."""

    reward_dense: np.ndarray
    """Zone rewards: +1 per new zone (TSP), H(before) - H(after) on a colour change (ColourMatch)."""
    reward_sparse: np.ndarray
    """The time-remaining bonus λ·(H - t) on the step the goal is reached, else 0."""
    terminated: np.ndarray
    truncated: np.ndarray
    is_success: np.ndarray
    entered: np.ndarray
    """Index of the zone that changed state this step, or -1."""
    progress: np.ndarray
    """Zones visited so far (TSP) or Hamming distance to a single colour (ColourMatch)."""

    @property
    def reward(self) -> np.ndarray:
        return self.reward_dense + self.reward_sparse


def hamming_distance(colours: np.ndarray) -> np.ndarray:
    """[..., N] colours -> [...] fewest colour changes (each one step forward) to make all equal."""
    colours = np.asarray(colours)
    targets = np.arange(N_COLOURS).reshape((N_COLOURS,) + (1,) * colours.ndim)
    return ((targets - colours) % N_COLOURS).sum(axis=-1).min(axis=0)


def initial_state(instances: Sequence[Instance]) -> TaskState:
    """The state at t = 0 of a batch of instances of one task (all with the same zone count)."""
    if not instances:
        raise ValueError("initial_state needs at least one instance")
    task = instances[0].task
    n = instances[0].n_zones
    for i, inst in enumerate(instances):
        if inst.task != task or inst.n_zones != n:
            raise ValueError(
                f"instance {i} is {inst.task} with {inst.n_zones} zones; the batch is {task} with {n}"
            )
    spec = task_spec(task)
    b = len(instances)
    return TaskState(
        task=task,
        t=np.zeros(b, dtype=np.int64),
        zones=np.stack([inst.zones for inst in instances]),
        visited=np.zeros((b, n), dtype=bool),
        deadlines=np.stack([inst.deadlines for inst in instances]) if spec.has_deadlines else None,
        colours=np.stack([inst.colours for inst in instances]) if spec.has_colours else None,
        cooldown=np.zeros((b, n), dtype=np.int64) if spec.has_colours else None,
    )


def _first_entered(inside: np.ndarray) -> np.ndarray:
    """[B, N] bool -> [B] index of the lowest True, -1 where none (one zone changes per step)."""
    first = np.argmax(inside, axis=1)
    return np.where(inside[np.arange(len(first)), first], first, -1)


def step(
    state: TaskState,
    robot_xy: np.ndarray,
    *,
    horizon: int = HORIZON,
    time_limit: int | None = None,
) -> tuple[TaskState, StepOutcome]:
    """Advance the rules by one env step, given the robot's [B, 2] position after the physics.

    ``horizon`` is H in the time bonus; ``time_limit`` (default H) is where episodes truncate.
    Episodes that already ended are stepped like any other: the caller resets them.
    """
    time_limit = horizon if time_limit is None else time_limit
    b = state.batch_size
    rows = np.arange(b)
    t = state.t + 1
    offset = state.zones - np.asarray(robot_xy)[:, None, :]
    inside = np.hypot(offset[..., 0], offset[..., 1]) <= ZONE_RADIUS
    visited, colours, cooldown = state.visited, state.colours, state.cooldown

    if state.spec.has_colours:
        cooldown = np.maximum(cooldown - 1, 0)  # at the start of the step
        entered = _first_entered(inside & (cooldown == 0))
        hit = entered >= 0
        before = hamming_distance(colours)
        colours = colours.copy()
        cooldown = cooldown.copy()
        colours[rows[hit], entered[hit]] = (colours[rows[hit], entered[hit]] + 1) % N_COLOURS
        cooldown[rows[hit], entered[hit]] = COOLDOWN_STEPS
        progress = hamming_distance(colours)
        reward_dense = (before - progress).astype(np.float64)
        success = progress == 0
        terminated = success
    else:
        entered = _first_entered(inside & ~visited)
        hit = entered >= 0
        visited = visited.copy()
        visited[rows[hit], entered[hit]] = True
        reward_dense = hit.astype(np.float64)
        success = visited.all(axis=1)
        progress = visited.sum(axis=1)
        terminated = success
        if state.spec.has_deadlines:
            # After the step's rewards: a zone still unvisited at its deadline ends the episode.
            missed = np.any(~visited & (state.deadlines <= t[:, None]), axis=1)
            terminated = success | missed

    reward_sparse = np.where(success, TIME_BONUS * (horizon - t), 0.0)
    truncated = (t >= time_limit) & ~terminated
    new_state = dataclasses.replace(state, t=t, visited=visited, colours=colours, cooldown=cooldown)
    return new_state, StepOutcome(
        reward_dense=reward_dense,
        reward_sparse=reward_sparse,
        terminated=terminated,
        truncated=truncated,
        is_success=success,
        entered=entered,
        progress=progress,
    )


def merge_rows(state: TaskState, rows: np.ndarray, fresh: TaskState) -> TaskState:
    """A state equal to ``state`` except that rows ``rows`` [K] are replaced by ``fresh`` (batch K)."""
    updates = {}
    for field in ("t", "zones", "visited", "deadlines", "colours", "cooldown"):
        old = getattr(state, field)
        if old is None:
            continue
        new = old.copy()
        new[rows] = getattr(fresh, field)
        updates[field] = new
    return dataclasses.replace(state, **updates)


def zone_observation(state: TaskState, horizon: int = HORIZON) -> np.ndarray:
    """[B, N, d] float32 zone rows (SPEC section 4), in zone index order.

    PointTSP [x/3, y/3, visited]; TimedTSP [x/3, y/3, visited, τ] with τ = (T_i - t)/H while
    unvisited and 1 once visited; ColourMatch [x/3, y/3, one-hot colour (3), cooldown/150].
    """
    spec = state.spec
    b, n = state.visited.shape
    out = np.empty((b, n, spec.zone_features), dtype=np.float32)
    out[..., 0:2] = state.zones / 3.0
    if spec.has_colours:
        out[..., 2:5] = state.colours[..., None] == np.arange(N_COLOURS)
        out[..., 5] = state.cooldown / COOLDOWN_STEPS
    else:
        out[..., 2] = state.visited
        if spec.has_deadlines:
            tau = (state.deadlines - state.t[:, None]) / horizon
            out[..., 3] = np.where(state.visited, 1.0, tau)
    return out
