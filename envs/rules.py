"""The task rules (SPEC section 3) as pure functions over a batch of task states.

Nothing here knows about MuJoCo: a step takes the task state and the robot's post-physics position
and returns a new state plus the step's rewards and flags. The single env, the batched env, the
planners' tests and the evaluation's sanity checks all share this one definition.

Shapes: B = batch, N = zones. Positions are metres, times are env steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from .instances import HORIZON, TASKS, ZONE_RADIUS, Instance, TaskSpec, task_spec

__all__ = [
    "COOLDOWN_STEPS",
    "N_COLOURS",
    "TIME_BONUS",
    "bonus_bound",
    "StepOutcome",
    "TaskState",
    "counted_entries",
    "deadline_open",
    "entry_counts",
    "hamming_distance",
    "initial_state",
    "merge_rows",
    "nearest_wanted_zone",
    "next_colour",
    "step",
    "wanted_zones",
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


@overload
def next_colour(colour: int) -> int: ...
@overload
def next_colour(colour: np.ndarray) -> np.ndarray: ...
def next_colour(colour: int | np.ndarray) -> int | np.ndarray:
    """The colour a zone takes when entered: blue -> green -> red -> blue (any shape, int or array)."""
    return (colour + 1) % N_COLOURS


def _changes_to_each_colour(colours: np.ndarray) -> np.ndarray:
    """[..., N] colours -> [N_COLOURS, ...] changes (each one step forward) to make all colour k."""
    colours = np.asarray(colours)
    targets = np.arange(N_COLOURS).reshape((N_COLOURS,) + (1,) * colours.ndim)
    return ((targets - colours) % N_COLOURS).sum(axis=-1)


def hamming_distance(colours: np.ndarray) -> np.ndarray:
    """[..., N] colours -> [...] fewest colour changes (each one step forward) to make all equal."""
    return _changes_to_each_colour(colours).min(axis=0)


def bonus_bound(last_entry: float, horizon: int = HORIZON) -> float:
    """The largest time bonus of a success whose last entry is no earlier than ``last_entry``
    (a real-valued lower bound, in steps): entries happen on whole steps, and a finish after the
    horizon earns nothing."""
    last = math.ceil(last_entry - 1e-9)
    return TIME_BONUS * (horizon - last) if last <= horizon else 0.0


# --- TimedTSP's deadline rule -----------------------------------------------------------------
# The env checks deadlines after each step's rewards and ends the episode once a zone still
# unvisited has T_i <= t. So an entry at step t happens (and earns its reward) exactly while every
# zone unvisited before it, the entered one included, has T_i >= t, or t = 1: no check comes
# before the first step, so even a zone due at 0 ends the episode only after step 1's entry.
# Planners reason about predicted entry times, which may be real: an entry predicted at t happens
# on step max(1, ceil(t)), and with whole-step deadlines T >= t is T >= ceil(t), so the same
# predicate serves both.


def deadline_open(deadline: npt.ArrayLike, t: npt.ArrayLike) -> np.ndarray:
    """Whether a zone due at ``deadline`` still lets an entry at time ``t`` count.

    True where ``deadline >= t`` or ``t <= 1`` (the entry is on the first step). Broadcasts:
    ``deadline`` (whole steps) and ``t`` (steps, int or real) of any compatible shapes -> bool
    array. A zone still unvisited after step s >= 1 ends the episode exactly where
    ``deadline_open(T, s + 1)`` is False (T <= s).
    """
    return (np.asarray(deadline) >= t) | (np.asarray(t) <= 1)


def entry_counts(t: npt.ArrayLike, own_deadline: npt.ArrayLike, earliest_other_deadline: npt.ArrayLike) -> np.ndarray:
    """Whether entering a zone at time ``t`` counts (earns its reward) in TimedTSP.

    It counts iff the zone's own deadline is >= t and no other zone still unvisited has a deadline
    < t (those would have ended the episode first), each as :func:`deadline_open` has it (an entry
    on the first step always counts). A zone due exactly at t ends the episode right after this
    entry, which still counts. ``earliest_other_deadline`` is inf where no other zone is
    unvisited. All arguments broadcast (any compatible shapes) -> bool array.
    """
    return deadline_open(own_deadline, t) & deadline_open(earliest_other_deadline, t)


def counted_entries(
    times: npt.ArrayLike, deadlines: npt.ArrayLike, unlisted_deadline: npt.ArrayLike = np.inf
) -> np.ndarray:
    """How many entries of a visit order count before the deadline rule ends the episode.

    Args:
        times: [..., K] entry times (steps, int or real), in visit order.
        deadlines: [..., K] the entered zones' deadlines, in the same order.
        unlisted_deadline: [...] (or scalar) earliest deadline of the zones the order leaves out,
            which stay unvisited throughout; inf (the default) when the order lists every zone.
    Returns [...] int64: the length of the prefix that counts. The first entry that does not
    count means the episode has already ended, so no later one counts either.
    """
    times = np.asarray(times, dtype=np.float64)
    deadlines = np.asarray(deadlines, dtype=np.float64)
    unlisted = np.broadcast_to(np.asarray(unlisted_deadline, dtype=np.float64), deadlines.shape[:-1])
    # Earliest deadline among the zones after entry k (still unvisited when it happens).
    listed_later = np.minimum.accumulate(deadlines[..., ::-1], axis=-1)[..., ::-1]
    later = np.concatenate([listed_later, unlisted[..., None]], axis=-1)[..., 1:]
    others = np.minimum(later, unlisted[..., None])
    counts = entry_counts(times, deadlines, others)
    return np.logical_and.accumulate(counts, axis=-1).sum(axis=-1)


# --- the zone a simple policy heads for -----------------------------------------------------------


def wanted_zones(state: TaskState) -> np.ndarray:
    """[B, N] bool: zones whose entry still advances the task.

    TSP tasks: the unvisited zones. ColourMatch: while unsolved, the zones off the colour that
    needs the fewest changes (the lowest such colour on a tie), cooling down or not; none once
    solved.
    """
    if state.colours is None:
        return ~state.visited
    target = _changes_to_each_colour(state.colours).argmin(axis=0)  # [B]
    unsolved = hamming_distance(state.colours) > 0
    return (state.colours != target[:, None]) & unsolved[:, None]


def nearest_wanted_zone(state: TaskState, robot_xy: np.ndarray) -> np.ndarray:
    """[B] int64 index of the wanted zone (:func:`wanted_zones`) nearest to ``robot_xy`` [B, 2]
    (the lowest index on a tie), -1 where no zone is wanted."""
    distance = np.linalg.norm(state.zones - np.asarray(robot_xy)[:, None, :], axis=-1)
    distance = np.where(wanted_zones(state), distance, np.inf)
    nearest = distance.argmin(axis=1)
    return np.where(np.isfinite(distance[np.arange(len(nearest)), nearest]), nearest, -1)


def _present(per_zone: np.ndarray | None) -> np.ndarray:
    # Instance.__post_init__ refuses an instance of a task with deadlines (colours) without them.
    assert per_zone is not None
    return per_zone


def initial_state(instances: Sequence[Instance]) -> TaskState:
    """The state at t = 0 of a batch of instances of one task (all with the same zone count)."""
    if not instances:
        raise ValueError("initial_state needs at least one instance")
    task = instances[0].task
    n = instances[0].n_zones
    for i, inst in enumerate(instances):
        if inst.task != task or inst.n_zones != n:
            raise ValueError(f"instance {i} is {inst.task} with {inst.n_zones} zones; the batch is {task} with {n}")
    spec = task_spec(task)
    b = len(instances)
    return TaskState(
        task=task,
        t=np.zeros(b, dtype=np.int64),
        zones=np.stack([inst.zones for inst in instances]),
        visited=np.zeros((b, n), dtype=bool),
        deadlines=np.stack([_present(inst.deadlines) for inst in instances]) if spec.has_deadlines else None,
        colours=np.stack([_present(inst.colours) for inst in instances]) if spec.has_colours else None,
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
        # initial_state gives every ColourMatch state its colours and cooldowns.
        assert colours is not None and cooldown is not None
        cooldown = np.maximum(cooldown - 1, 0)  # at the start of the step
        entered = _first_entered(inside & (cooldown == 0))
        hit = entered >= 0
        before = hamming_distance(colours)
        colours = colours.copy()
        cooldown = cooldown.copy()
        colours[rows[hit], entered[hit]] = next_colour(colours[rows[hit], entered[hit]])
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
            assert state.deadlines is not None  # initial_state gives every TimedTSP state its deadlines
            # After the step's rewards: the episode ends where a zone still unvisited would no
            # longer let the next step's entry count (its deadline is <= t).
            missed = np.any(~visited & ~deadline_open(state.deadlines, t[:, None] + 1), axis=1)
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
    updates: dict[str, Any] = {}  # field name -> merged array, for dataclasses.replace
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
        # initial_state gives every ColourMatch state its colours and cooldowns.
        assert state.colours is not None and state.cooldown is not None
        out[..., 2:5] = state.colours[..., None] == np.arange(N_COLOURS)
        out[..., 5] = state.cooldown / COOLDOWN_STEPS
    else:
        out[..., 2] = state.visited
        if spec.has_deadlines:
            assert state.deadlines is not None  # initial_state gives every TimedTSP state its deadlines
            tau = (state.deadlines - state.t[:, None]) / horizon
            out[..., 3] = np.where(state.visited, 1.0, tau)
    return out
