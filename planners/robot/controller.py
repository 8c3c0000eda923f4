"""The scripted plan-following controller: drives the MuJoCo env along a plan, no learning.

A steering law turns toward an aim point just inside the current target zone (shifted toward the
zone after it, to cut the corner) and thrusts in proportion to how well the robot faces it. The
target is the first planned zone not yet done; a zone entered out of turn is simply done.
ColourMatch plans may enter a zone again: the robot then holds inside it until it cools down, and
if a colour changes off plan, the rest is planned again from where the robot is.

Episodes run batched: all instances in one ``TaskVectorEnv``, one ``mujoco.rollout`` per step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from combrl.envs import MAX_SPEED, ZONE_RADIUS, Instance, TaskVectorEnv
from combrl.envs.play import EpisodeRecord, play_episodes
from combrl.envs.rules import COOLDOWN_STEPS, TaskState, nearest_wanted_zone
from combrl.envs.world import MAX_YAW_RATE

from ..problems import ColourProblem, Plan, SolverOptions

if TYPE_CHECKING:  # for annotations: at run time .travel is imported where a colour model is first needed
    from .travel import TravelModel

Replanner = Callable[[ColourProblem], Plan]
"""ColourMatch: ``replan(problem) -> plan`` for the rest of an episode whose colours went off plan."""

__all__ = ["ControllerParams", "PlanFollower", "bang_bang", "run_plans", "steer"]


def bang_bang(yaw_command: np.ndarray) -> np.ndarray:
    """Yaw commands clipped to [-1, 1] and rounded to the three the Euler yaw servo follows
    cleanly: -1, 0 and +1 (full turn either way, or none; SPEC section 1). Ties round to 0, and
    -0 is written as 0 (the same command, but recorded actions compare by their bytes)."""
    return np.round(np.clip(yaw_command, -1.0, 1.0)) + 0.0


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Gains of the steering law."""

    turn_gain: float = 100.0
    """Yaw command per radian of heading error, saturated at ±1 and then rounded to -1, 0 or +1
    (:func:`bang_bang`): the robot turns at full rate while the heading error exceeds
    ``0.5 / turn_gain`` rad. Partial yaw commands chatter under Euler (SPEC section 1) and turn a
    1e-12 difference of state into a different episode, so an episode that used them would not
    reproduce on another machine's arithmetic (a libm with or without FMA, say); under the three
    clean commands a perturbation stays the size it was. (100 against 40, eval maps, gain tried
    on PointTSP: scripted 25.477 against 25.445.)"""
    thrust_power: float = 2.0
    """The wanted speed is scaled by cos(heading error) ** thrust_power (0 when facing away)."""
    lookahead: float = 0.0
    """How far (m) past the zone centre, toward the next zone, the aim point lies (< 0.2)."""
    hold_gain: float = 6.0
    """Holding inside a zone: thrust per metre of distance to the centre ..."""
    hold_damping: float = 4.0
    """... minus this per m/s of forward speed."""
    corner_speed: float = 0.3
    """Speed (m/s) to enter a zone where the path turns back on itself; straight on: full speed."""
    braking: float = 4.0
    """Deceleration (m/s²) assumed when slowing down for a corner."""
    speed_gain: float = 4.0
    """Thrust per m/s of forward-speed error."""
    early_turn: bool = True
    """Start turning for the next zone once entering the current one is assured."""
    entry_margin: float = -0.06
    """How far (m) inside the zone rim the assured path must pass. Negative is still safe in
    practice: the bound assumes the worst turn, and the robot re-aims at the zone if it drifts
    (tuned on training maps 1-40: -0.06 gave 25.66 against 25.33 at 0)."""

    def __post_init__(self) -> None:
        if not 0 <= self.lookahead < ZONE_RADIUS:
            raise ValueError(f"lookahead must be in [0, {ZONE_RADIUS}) m, got {self.lookahead}")
        for name in ("turn_gain", "thrust_power", "hold_gain", "hold_damping", "corner_speed", "braking", "speed_gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


def steer(
    xy: np.ndarray,
    yaw: np.ndarray,
    velocity: np.ndarray,
    aim: np.ndarray,
    hold: np.ndarray | None = None,
    corner: np.ndarray | None = None,
    params: ControllerParams | None = None,
) -> np.ndarray:
    """The steering law: [B, 2] actions (thrust, yaw command) that drive each robot toward ``aim``.

    Args:
        xy: [B, 2] robot positions; yaw: [B] headings; velocity: [B, 2] world-frame velocities.
        aim: [B, 2] the points to drive at.
        hold: [B] bool, rows that brake to stay at their aim (default: none).
        corner: [B] cos of the turn the path makes at the aim (1 straight on, the default; -1
            back): the robot slows so that it can still brake to the corner speed by the time it
            reaches the zone.
        params: the gains (default :class:`ControllerParams`).
    """
    params = params or ControllerParams()
    if hold is None:
        hold = np.zeros(len(xy), dtype=bool)
    if corner is None:
        corner = np.ones(len(xy))
    delta = aim - xy
    distance = np.linalg.norm(delta, axis=1)
    error = (np.arctan2(delta[:, 1], delta[:, 0]) - yaw + np.pi) % (2 * np.pi) - np.pi
    turn = bang_bang(params.turn_gain * error)
    facing = np.cos(error)
    forward = velocity[:, 0] * np.cos(yaw) + velocity[:, 1] * np.sin(yaw)
    entry = params.corner_speed + (MAX_SPEED - params.corner_speed) * (1 + corner) / 2
    reach = np.sqrt(entry**2 + 2 * params.braking * np.maximum(0.0, distance - ZONE_RADIUS))
    wanted = np.minimum(MAX_SPEED, reach) * np.maximum(facing, 0.0) ** params.thrust_power
    thrust = np.clip(params.speed_gain * (wanted - forward), -1.0, 1.0)
    held = np.clip(params.hold_gain * distance * facing - params.hold_damping * forward, -1.0, 1.0)
    return np.stack([np.where(hold, held, thrust), turn], axis=1)


def _task_state(env: TaskVectorEnv) -> TaskState:
    """The env's rules' state; an env that was never reset has none to follow a plan in."""
    state = env.task_state
    if state is None:
        raise RuntimeError("reset the env before following plans in it")
    return state


class PlanFollower:
    """A policy for ``envs.play_episodes``: drives row i of a batched env along ``plans[i]``.

    Call it with the env's observation (unused: it reads the true state the env exposes, as a
    scripted controller may) and the env; ``observe`` advances the plans after each step.
    """

    def __init__(
        self,
        env: TaskVectorEnv,
        plans: Sequence[Plan],
        params: ControllerParams | None = None,
        *,
        replan: Replanner | None = None,
        colour_model: TravelModel | None = None,
    ) -> None:
        if len(plans) != env.num_envs:
            raise ValueError(f"got {len(plans)} plans for {env.num_envs} envs: one plan per env")
        self.params = params or ControllerParams()
        self.colours = _task_state(env).colours is not None
        self.queues = [list(p.zone_order) for p in plans]
        self.last_entered = np.full(env.num_envs, -1)
        self.rows = np.arange(env.num_envs)
        if self.colours:
            from ..exact import solve_colour
            from .travel import CalibratedModel

            self.replan: Replanner = replan or (lambda problem: solve_colour(problem, SolverOptions()))
            self.colour_model: TravelModel = colour_model or CalibratedModel()

    def next_zone(self, row: int) -> int | None:
        """The next zone row ``row``'s plan heads for (None once its plan is done): what a video's
        overlay shows."""
        queue = self.queues[row]
        return int(queue[0]) if queue else None

    def _targets(self, state: TaskState, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[B] current target zone (-1: none) and the zone after it (-1: none)."""
        b = len(self.queues)
        target, follow = np.full(b, -1), np.full(b, -1)
        nearest = None
        for i, queue in enumerate(self.queues):
            if not self.colours:
                while queue and state.visited[i, queue[0]]:
                    queue.pop(0)
                if not queue:  # plan exhausted (TimedTSP) or empty: the nearest unvisited zone
                    if nearest is None:
                        nearest = nearest_wanted_zone(state, xy)
                    if nearest[i] >= 0:
                        queue.append(int(nearest[i]))
            if queue:
                target[i] = queue[0]
                if len(queue) > 1 and queue[1] != queue[0]:
                    follow[i] = queue[1]
        return target, follow

    def __call__(self, obs: dict[str, np.ndarray], env: TaskVectorEnv) -> np.ndarray:
        params, rows = self.params, self.rows
        state, physics, world = _task_state(env), env.physics_state, env.world
        xy, yaw, velocity = world.robot_xy(physics), world.robot_yaw(physics), world.robot_velocity(physics)
        target, follow = self._targets(state, xy)
        active = target >= 0
        centre = state.zones[rows, np.maximum(target, 0)]
        nxt = state.zones[rows, np.maximum(follow, 0)]
        toward = nxt - centre
        norm = np.linalg.norm(toward, axis=1, keepdims=True)
        shift = np.where((follow >= 0)[:, None] & (norm > 0), toward / np.maximum(norm, 1e-9), 0.0)
        aim = centre + params.lookahead * shift
        hold = active & (target == self.last_entered) if self.colours else np.zeros(len(rows), dtype=bool)
        aim = np.where(hold[:, None], centre, aim)
        incoming = centre - xy
        incoming /= np.maximum(np.linalg.norm(incoming, axis=1, keepdims=True), 1e-9)
        corner = np.where(follow >= 0, np.sum(incoming * shift, axis=1), 1.0)
        if params.early_turn:
            # Turn for the next zone as soon as the current one will be entered anyway: turning at
            # the full 3 rad/s bends the path by at most s²/2R (R = speed/3) over the s metres to
            # the point of closest approach, so the robot still passes within the zone radius.
            speed = np.linalg.norm(velocity, axis=1)
            motion = velocity / np.maximum(speed, 1e-9)[:, None]
            rel = centre - xy
            along = np.sum(rel * motion, axis=1)
            offset = np.abs(rel[:, 0] * motion[:, 1] - rel[:, 1] * motion[:, 0])
            radius = np.maximum(speed, 0.05) / MAX_YAW_RATE
            sure = (along > 0) & (offset + along**2 / (2 * radius) <= ZONE_RADIUS - params.entry_margin)
            commit = active & (follow >= 0) & ~hold & sure
            aim = np.where(commit[:, None], nxt, aim)
            corner = np.where(commit, 1.0, corner)
        actions = steer(xy, yaw, velocity, aim, hold, corner, params)
        actions[~active] = 0.0
        return actions

    def observe(self, info: dict[str, Any], env: TaskVectorEnv, live: np.ndarray) -> None:
        """After a step: ColourMatch plans advance on the planned change, or are made anew."""
        if not self.colours:
            return  # TSP plans advance by the visited mask alone
        entered = info["entered"]
        ended = info["is_success"] | (info["t"] == 0)
        for i in np.flatnonzero(live & (entered >= 0)):
            queue = self.queues[i]
            if queue and queue[0] == entered[i]:
                queue.pop(0)
            elif not ended[i]:
                self.queues[i] = _replan_colours(env, i, self.colour_model, self.replan)
            self.last_entered[i] = entered[i]


def run_plans(
    instances: Sequence[Instance],
    plans: Sequence[Plan],
    params: ControllerParams | None = None,
    *,
    replan: Replanner | None = None,
    colour_model: TravelModel | None = None,
    record_trajectories: bool = False,
    integrator: str = "Euler",
) -> list[EpisodeRecord]:
    """Execute ``plans[i]`` (zone order in ``plan.zone_order``) on ``instances[i]``, all at once."""
    if len(instances) != len(plans) or not instances:
        raise ValueError("run_plans needs one plan per instance, and at least one instance")
    env = TaskVectorEnv(instances[0].task, len(instances), integrator=integrator, n_zones=instances[0].n_zones)
    obs, _ = env.reset(seed=0, options={"instances": list(instances)})
    follower = PlanFollower(env, plans, params, replan=replan, colour_model=colour_model)
    records = play_episodes(env, follower, obs, record_trajectories=record_trajectories)
    env.close()
    return records


def _replan_colours(env: TaskVectorEnv, row: int | np.integer, model: TravelModel, replan: Replanner) -> list[int]:
    """Plan the rest of a ColourMatch episode from the robot's position and today's colours."""
    state = _task_state(env)
    assert state.colours is not None  # only ColourMatch episodes are replanned
    xy = env.world.robot_xy(env.physics_state)[row]
    inst = env.instances[row]
    assert inst is not None  # a reset env has an instance in every row
    here = dataclasses.replace(inst, robot_xy=np.clip(xy, -3.0, 3.0), colours=state.colours[row])
    problem = ColourProblem(model.matrix(here), state.colours[row], cooldown=COOLDOWN_STEPS)
    return list(replan(problem).zone_order)
