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

import numpy as np

from envs import HORIZON, Instance, TaskVectorEnv, ZONE_RADIUS

from .problems import ColourProblem, Plan, SolverOptions

__all__ = ["ControllerParams", "EpisodeResult", "run_plans"]


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Gains of the steering law."""

    turn_gain: float = 40.0
    """Yaw command per radian of heading error (saturates at ±1): nearly bang-bang, because
    partial yaw commands chatter under Euler and turn far less than asked (SPEC section 1)."""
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

    def __post_init__(self):
        if not 0 <= self.lookahead < ZONE_RADIUS:
            raise ValueError(f"lookahead must be in [0, {ZONE_RADIUS}) m, got {self.lookahead}")
        for name in ("turn_gain", "thrust_power", "hold_gain", "hold_damping", "corner_speed",
                     "braking", "speed_gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """One executed episode."""

    instance_seed: int | None
    episode_return: float
    steps: int
    success: bool
    entries: tuple[int, ...]
    """Step at which each zone change happened, in order."""
    trajectory: np.ndarray | None = None
    """[T + 1, 2] robot positions, when recorded."""


def _steer(xy, yaw, velocity, aim, hold, corner, params: ControllerParams) -> np.ndarray:
    """[B, 2] actions toward ``aim`` [B, 2]; rows with ``hold`` brake to stay at their aim.

    ``corner`` [B] is cos of the turn the path makes at the target (1 straight on, -1 back): the
    robot slows so that it can still brake to the corner speed by the time it reaches the zone.
    """
    delta = aim - xy
    distance = np.linalg.norm(delta, axis=1)
    error = (np.arctan2(delta[:, 1], delta[:, 0]) - yaw + np.pi) % (2 * np.pi) - np.pi
    turn = np.clip(params.turn_gain * error, -1.0, 1.0)
    facing = np.cos(error)
    forward = velocity[:, 0] * np.cos(yaw) + velocity[:, 1] * np.sin(yaw)
    full = 1.5
    entry = params.corner_speed + (full - params.corner_speed) * (1 + corner) / 2
    reach = np.sqrt(entry**2 + 2 * params.braking * np.maximum(0.0, distance - ZONE_RADIUS))
    wanted = np.minimum(full, reach) * np.maximum(facing, 0.0) ** params.thrust_power
    thrust = np.clip(params.speed_gain * (wanted - forward), -1.0, 1.0)
    held = np.clip(params.hold_gain * distance * facing - params.hold_damping * forward, -1.0, 1.0)
    return np.stack([np.where(hold, held, thrust), turn], axis=1)


def run_plans(
    instances: Sequence[Instance],
    plans: Sequence[Plan],
    params: ControllerParams | None = None,
    *,
    replan: Callable[[ColourProblem], Plan] | None = None,
    colour_model=None,
    record_trajectories: bool = False,
    integrator: str = "Euler",
) -> list[EpisodeResult]:
    """Execute ``plans[i]`` (zone order in ``plan.zone_order``) on ``instances[i]``, all at once."""
    params = params or ControllerParams()
    if len(instances) != len(plans) or not instances:
        raise ValueError("run_plans needs one plan per instance, and at least one instance")
    task = instances[0].task
    b = len(instances)
    env = TaskVectorEnv(task, b, integrator=integrator, n_zones=instances[0].n_zones)
    env.reset(seed=0, options={"instances": list(instances)})
    world, zones = env.world, env.task_state.zones
    colours_task = env.task_state.colours is not None
    queues = [list(p.zone_order) for p in plans]
    returns = np.zeros(b)
    done = np.zeros(b, dtype=bool)
    steps = np.zeros(b, dtype=np.int64)
    success = np.zeros(b, dtype=bool)
    entries: list[list[int]] = [[] for _ in range(b)]
    last_entered = np.full(b, -1)
    paths = [[inst.robot_xy.copy()] for inst in instances] if record_trajectories else None
    rows = np.arange(b)
    if colours_task and replan is None:
        from .exact import solve_colour

        replan = lambda problem: solve_colour(problem, SolverOptions())  # noqa: E731
    if colours_task and colour_model is None:
        from .travel import CalibratedModel

        colour_model = CalibratedModel()

    for _ in range(HORIZON):
        state = env.task_state
        physics = env.physics_state
        xy, yaw = world.robot_xy(physics), world.robot_yaw(physics)
        velocity = world.robot_velocity(physics)
        target = np.full(b, -1)
        follow = np.full(b, -1)
        for i in rows[~done]:
            queue = queues[i]
            if not colours_task:
                while queue and state.visited[i, queue[0]]:
                    queue.pop(0)
                if not queue:  # plan exhausted (TimedTSP) or never given: nearest unvisited zone
                    left = np.flatnonzero(~state.visited[i])
                    if len(left):
                        queue.append(int(left[np.argmin(np.linalg.norm(zones[i, left] - xy[i], axis=1))]))
            if queue:
                target[i] = queue[0]
                if len(queue) > 1 and queue[1] != queue[0]:
                    follow[i] = queue[1]
        active = target >= 0
        centre = zones[rows, np.maximum(target, 0)]
        nxt = zones[rows, np.maximum(follow, 0)]
        toward = nxt - centre
        norm = np.linalg.norm(toward, axis=1, keepdims=True)
        shift = np.where((follow >= 0)[:, None] & (norm > 0), toward / np.maximum(norm, 1e-9), 0.0)
        aim = centre + params.lookahead * shift
        hold = active & (target == last_entered) if colours_task else np.zeros(b, dtype=bool)
        if colours_task:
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
            radius = np.maximum(speed, 0.05) / 3.0
            sure = (along > 0) & (offset + along**2 / (2 * radius) <= ZONE_RADIUS - params.entry_margin)
            commit = active & (follow >= 0) & ~hold & sure
            aim = np.where(commit[:, None], nxt, aim)
            corner = np.where(commit, 1.0, corner)
        actions = _steer(xy, yaw, velocity, aim, hold, corner, params)
        actions[~active | done] = 0.0
        _, reward, terminated, truncated, info = env.step(actions)
        new_xy = world.robot_xy(env.physics_state)
        entered = info["entered"]
        for i in rows[~done]:
            returns[i] += reward[i]
            steps[i] += 1
            if paths is not None:
                paths[i].append(new_xy[i].copy())
            if entered[i] >= 0:
                entries[i].append(int(steps[i]))
                if colours_task:
                    queue = queues[i]
                    if queue and queue[0] == entered[i]:
                        queue.pop(0)
                    elif not (terminated[i] or truncated[i]):
                        queues[i] = _replan_colours(env, i, new_xy[i], colour_model, replan)
                    last_entered[i] = entered[i]
            if terminated[i] or truncated[i]:
                done[i] = True
                success[i] = bool(info["is_success"][i])
        if done.all():
            break
    env.close()
    return [
        EpisodeResult(
            instance_seed=inst.seed,
            episode_return=float(returns[i]),
            steps=int(steps[i]),
            success=bool(success[i]),
            entries=tuple(entries[i]),
            trajectory=np.array(paths[i]) if paths is not None else None,
        )
        for i, inst in enumerate(instances)
    ]


def _replan_colours(env, row, xy, model, replan) -> list[int]:
    """Plan the rest of a ColourMatch episode from the robot's position and today's colours."""
    state = env.task_state
    inst = env.instances[row]
    here = dataclasses.replace(inst, robot_xy=np.clip(xy, -3.0, 3.0), colours=state.colours[row])
    problem = ColourProblem(model.matrix(here), state.colours[row], cooldown=150)
    return list(replan(problem).zone_order)
