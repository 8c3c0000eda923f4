"""Retiming a finished episode through a differentiable model of the robot: the same zones, sooner.

The sampling optimiser (:mod:`planners.robot.optimise`) searches near the scripted controller, and the
scripted controller slows down for every corner it cannot see past: best-known PointTSP episodes
average about 1.1 m/s against a terminal speed of 1.5. This module takes a finished episode (the
store's best, with its actions) and looks for a faster one along the same zone order:

1. **The incumbent's legs.** Re-playing its actions gives the order of the zones and the step at
   which each was entered.
2. **A model of the robot** (:class:`RobotModel`, its constants read from the MJCF): thrust along
   the heading, forward or back, up to the motor's force limit; the slides' linear damping,
   integrated exactly over each step; the heading turning at up to the yaw servo's rate. Given the
   controls, the whole trajectory is a few cumulative sums and products in torch, so one pass over
   1 000 steps costs a few tensor operations and autograd gives its gradient. The model leaves out
   the arrow's off-centre mass; steps 4 and 5 correct for what that and the yaw servo change.
3. **Shorten the legs.** Each leg's steps get a duration, the env's 0.02 s to begin with. The controls are fitted
   (L-BFGS on the squared distance by which each zone's entry misses the zone, less a margin) so that
   the model enters every zone at the end of its leg. Then every leg is shortened together, by 3 % and
   then 1 % at a time. After that, each leg alone is shortened by 8, 4 and 2 %. A step is kept only
   when the controls can be fitted again. Where the model cannot match the incumbent's own timing
   (an incumbent at the robot's limits), it starts up to 10 % slower. On TimedTSP a retiming can
   therefore enter a zone later than the incumbent did; a run that misses a deadline scores less
   and is not kept.
4. **Run it in MuJoCo.** The thrust is the model's; the yaw command is bang-bang (+1, 0 or -1:
   partial yaw commands chatter under Euler, SPEC section 1), chosen each step to follow the model's
   heading.
5. **Iterative learning control.** With the headings the robot really had, the thrust alone is fitted
   again. Given the headings, position is linear in thrust, so this fit is convex. Each zone's target is
   moved by the error the last run had at its entry, and the robot runs again with the same yaw
   commands. This repeats for ``rounds`` runs.

The best of those runs that ended (every zone entered, or a deadline missed) is re-played from its
recorded actions in a fresh env (:func:`planners.robot.optimise.replay_actions`) before it is returned;
the incumbent is returned unchanged where no run beats it. The model is only a guide: every return
offered anywhere is one that really happened in the env. ColourMatch is out of scope: its episodes
re-enter zones under cooldowns, which a retiming would have to respect.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
import torch
from tqdm import tqdm

from combrl.envs import ZONE_RADIUS, TaskEnv
from combrl.envs.instances import Instance
from combrl.envs.world import MAX_YAW_RATE, SUBSTEPS, load_model_xml

from .optimise import ReplayMismatch, replay_actions

__all__ = ["RETIMED_TASKS", "RefineOptions", "RefinedEpisode", "RobotModel", "refine_episode", "refine_episodes"]

RETIMED_TASKS = ("PointTSP", "TimedTSP")
"""The tasks whose episodes can be retimed (ColourMatch's re-enter zones under cooldowns)."""


@dataclasses.dataclass(frozen=True)
class RobotModel:
    """The Point robot's translation with thrust along its heading (the arrow's offset mass left out)."""

    tau: float
    """Velocity time constant of the damped slides (s): mass / damping."""
    terminal_speed: float
    """Speed under full thrust (m/s): the motor's largest force / damping."""
    full_thrust: float
    """The thrust command at which the motor's force saturates (commands above it change nothing)."""
    yaw_rate: float
    """Heading rate under a full yaw command (rad/s)."""
    env_dt: float
    """Seconds per env step (its physics substeps)."""

    @classmethod
    def from_mujoco(cls) -> RobotModel:
        model = mujoco.MjModel.from_xml_string(load_model_xml())
        robot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot")
        x = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "x")]
        thrust = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "thrust")
        mass, damping = float(model.body_subtreemass[robot]), float(model.dof_damping[x])
        force = float(model.actuator_forcerange[thrust, 1])
        gear, gain = float(model.actuator_gear[thrust, 0]), float(model.actuator_gainprm[thrust, 0])
        return cls(
            tau=mass / damping,
            terminal_speed=gear * force / damping,
            full_thrust=force / gain,
            yaw_rate=MAX_YAW_RATE,
            env_dt=float(model.opt.timestep) * SUBSTEPS,
        )

    def positions(
        self, thrust: torch.Tensor, heading: torch.Tensor, duration: torch.Tensor, start: torch.Tensor
    ) -> torch.Tensor:
        """[T, 2] positions at the end of each step, from rest at ``start``.

        ``thrust`` [T] in [-1, 1] (a fraction of full force), ``heading`` [T] (rad, held over the
        step), ``duration`` [T] (s). Over a step of length d with the force constant, the velocity
        relaxes exactly toward the terminal velocity u: v' = e v + (1 - e) u with e = exp(-d/tau),
        and the position gains tau (1 - e) v + (d - tau (1 - e)) u. The recursion is unrolled as
        cumulative sums scaled by the running product of e (its smallest value, exp(-40/tau) at
        the 2 000-step horizon, is far above float64's range limit).
        """
        decay = torch.exp(-duration / self.tau)
        target = self.terminal_speed * thrust[:, None] * torch.stack([torch.cos(heading), torch.sin(heading)], 1)
        product = torch.exp(torch.cumsum(torch.log(decay), 0))  # e_0 e_1 ... e_k
        velocity_after = product[:, None] * torch.cumsum((1 - decay)[:, None] * target / product[:, None], 0)
        velocity_before = torch.cat([torch.zeros_like(velocity_after[:1]), velocity_after[:-1]])
        gain = self.tau * (1 - decay)
        return start + torch.cumsum(gain[:, None] * velocity_before + (duration - gain)[:, None] * target, 0)


@dataclasses.dataclass(frozen=True)
class RefineOptions:
    """How hard to retime (the defaults took about 20 s per PointTSP map here)."""

    margin: float = 0.02
    """The model must enter each zone this far (m) inside its rim: room for the model's errors."""
    rounds: int = 4
    """MuJoCo runs per retiming: the first, then re-fits of the thrust to the last run's headings."""
    uniform_steps: tuple[float, ...] = (0.03, 0.01)
    """Fractions by which all legs are shortened together, each until the fit fails."""
    leg_steps: tuple[float, ...] = (0.08, 0.04, 0.02)
    """Then each leg alone, one pass per fraction."""
    fit_iterations: int = 200
    """L-BFGS iterations per fit."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.margin < ZONE_RADIUS:
            raise ValueError(f"margin must be in [0, {ZONE_RADIUS}) m (the zone radius), got {self.margin!r}")
        if isinstance(self.rounds, bool) or not isinstance(self.rounds, int) or self.rounds < 1:
            raise ValueError(f"rounds must be an integer >= 1, got {self.rounds!r}")
        for name in ("uniform_steps", "leg_steps"):
            if not all(0.0 < s < 1.0 for s in getattr(self, name)):
                raise ValueError(f"{name} must be fractions in (0, 1), got {getattr(self, name)!r}")
        if self.fit_iterations < 1:
            raise ValueError(f"fit_iterations must be >= 1, got {self.fit_iterations!r}")

    def to_dict(self) -> dict[str, object]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


@dataclasses.dataclass(frozen=True)
class RefinedEpisode:
    """The best episode of one map after retiming (the incumbent itself where nothing beat it)."""

    instance: Instance
    episode_return: float
    actions: np.ndarray
    """[steps, 2] float32, from reset to the episode's end; re-played to ``episode_return``."""
    success: bool
    incumbent_return: float
    order: tuple[int, ...]
    """The incumbent's zone order, which the retiming kept."""
    model_steps: float
    """The model's duration of the retimed trajectory, in env steps (the incumbent's where the
    model could not shorten it)."""

    @property
    def improved(self) -> bool:
        return self.episode_return > self.incumbent_return


@dataclasses.dataclass
class _Run:
    """One MuJoCo run of a command sequence."""

    episode_return: float
    ended: int | None
    """Steps until the episode ended, None if it had not by the last command."""
    success: bool
    positions: np.ndarray
    headings: np.ndarray
    yaw: np.ndarray
    """The yaw commands it used."""


def _run(
    instance: Instance, model: RobotModel, thrust: np.ndarray, yaw: np.ndarray | None, heading_ref: np.ndarray
) -> _Run:
    """Drive one env with ``thrust`` (fractions) and either the given yaw commands or, where
    ``yaw`` is None, bang-bang commands that follow ``heading_ref`` (the heading wanted at each
    step's end)."""
    env = TaskEnv(instance.task)
    env.reset(seed=0, options={"instance": instance})
    world = env.world
    steps = len(thrust)
    positions, headings, commands = np.zeros((steps, 2)), np.zeros(steps), np.zeros(steps)
    full_turn = model.yaw_rate * model.env_dt
    total, ended, success = 0.0, None, False
    for k in range(steps):
        if yaw is None:
            error = (heading_ref[k] - world.robot_yaw(env.physics_state[None])[0] + np.pi) % (2 * np.pi) - np.pi
            # -1, 0 or +1: whichever lands nearest the wanted heading after one step.
            commands[k] = float(np.round(np.clip(error / full_turn, -1.0, 1.0)))
        else:
            commands[k] = yaw[k]
        action = np.array([model.full_thrust * np.clip(thrust[k], -1.0, 1.0), commands[k]], dtype=np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        state = env.physics_state[None]
        positions[k], headings[k] = world.robot_xy(state)[0], world.robot_yaw(state)[0]
        if terminated or truncated:
            ended, success = k + 1, bool(info["is_success"])
            break
    env.close()
    return _Run(total, ended, success, positions, headings, commands)


def _visited(env: TaskEnv) -> np.ndarray:
    state = env.task_state
    if state is None:
        raise RuntimeError("the env has not been reset")
    return state.visited[0].copy()


def _incumbent_legs(instance: Instance, actions: np.ndarray) -> tuple[list[int], list[int], float, bool]:
    """Zone order, entry steps (1-based: the step after which the zone was entered), return and
    success of an episode's actions."""
    env = TaskEnv(instance.task)
    env.reset(seed=0, options={"instance": instance})
    order, entries, total, success = [], [], 0.0, False
    visited = _visited(env)
    for k, action in enumerate(actions):
        _, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        now = _visited(env)
        for zone in np.flatnonzero(now & ~visited):
            order.append(int(zone))
            entries.append(k + 1)
        visited = now
        if terminated or truncated:
            success = bool(info["is_success"])
            break
    env.close()
    return order, entries, total, success


def _entry_excess(entries: torch.Tensor, targets: torch.Tensor, margin: float) -> torch.Tensor:
    """How far (m) each entry position misses its target zone, less the margin (0 where inside)."""
    return torch.relu(torch.linalg.norm(entries - targets, dim=1) - (ZONE_RADIUS - margin))


def _minimise_excess(parameters: list[torch.Tensor], excess: Callable[[], torch.Tensor], iterations: int) -> None:
    """L-BFGS on the squared entry misses (scaled: they are mm^2 near a fit, hence the tolerances
    far below the defaults)."""
    optimiser = torch.optim.LBFGS(
        parameters, max_iter=iterations, line_search_fn="strong_wolfe", tolerance_grad=1e-12, tolerance_change=1e-14
    )

    def closure() -> torch.Tensor:
        optimiser.zero_grad()
        loss = 1e3 * (excess() ** 2).sum()
        loss.backward()
        return loss

    optimiser.step(closure)


class _Retimer:
    """The model, its controls and each leg's step duration for one map (step 3 of the module)."""

    def __init__(
        self,
        instance: Instance,
        actions: np.ndarray,
        legs: np.ndarray,
        zones: np.ndarray,
        model: RobotModel,
        options: RefineOptions,
    ):
        f64 = torch.float64
        steps = int(legs.sum())
        self.model, self.options, self.legs = model, options, legs
        self.start = torch.tensor(instance.robot_xy, dtype=f64)
        self.start_heading = float(instance.robot_yaw)
        self.zones = torch.tensor(zones, dtype=f64)
        self.entry = torch.tensor(np.cumsum(legs) - 1)
        self.leg_of_step = torch.repeat_interleave(torch.arange(len(legs)), torch.tensor(legs))
        # Controls through tanh, so any value is a feasible command; started from the incumbent's
        # (not at saturation, where tanh's gradient vanishes).
        thrust = np.clip(actions[:steps, 0] / model.full_thrust, -0.9, 0.9)
        yaw = np.clip(actions[:steps, 1], -0.9, 0.9)
        self.thrust_raw = torch.tensor(np.arctanh(thrust), dtype=f64, requires_grad=True)
        self.yaw_raw = torch.tensor(np.arctanh(yaw), dtype=f64, requires_grad=True)
        self.log_scale = torch.zeros(len(legs), dtype=f64)  # each leg's log(step duration / 0.02 s)

    def durations(self) -> torch.Tensor:
        return self.model.env_dt * torch.exp(self.log_scale)[self.leg_of_step]

    def trajectory(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(thrust, heading at each step's end, positions)."""
        thrust = torch.tanh(self.thrust_raw)
        rate = self.model.yaw_rate * torch.tanh(self.yaw_raw)
        duration = self.durations()
        end_heading = self.start_heading + torch.cumsum(rate * duration, 0)
        mid_heading = end_heading - 0.5 * rate * duration
        return thrust, end_heading, self.model.positions(thrust, mid_heading, duration, self.start)

    def excess(self) -> torch.Tensor:
        """How far (m) each entry misses its zone, less the margin (0 where it is inside)."""
        return _entry_excess(self.trajectory()[2][self.entry], self.zones, self.options.margin)

    def fit(self, iterations: int) -> bool:
        """Fit the controls to the current durations; on failure they are left as they were."""
        saved = (self.thrust_raw.detach().clone(), self.yaw_raw.detach().clone())
        _minimise_excess([self.thrust_raw, self.yaw_raw], self.excess, iterations)
        with torch.no_grad():
            # 0.1 mm: well inside the margin, which is what absorbs the model's errors.
            ok = bool(self.excess().max() <= 1e-4)
            if not ok:
                self.thrust_raw.copy_(saved[0])
                self.yaw_raw.copy_(saved[1])
        return ok

    def shorten(self) -> bool:
        """Step 3: fit, then shorten all legs and each leg while fits succeed. False when no
        timing up to 10 % slower than the incumbent's can be fitted."""
        iterations = self.options.fit_iterations
        # An incumbent at the robot's limits may be out of the model's reach at its own timing
        # (its saturated commands start the fit at 90 %): begin slower, then shorten from there.
        for slower in (0.0, 0.02, 0.05, 0.1):
            self.log_scale[:] = np.log1p(slower)
            if self.fit(iterations):
                break
        else:
            return False
        for step in self.options.uniform_steps:
            while float(self.log_scale.max()) + np.log1p(-step) > -3.0:  # at most 20x faster
                self.log_scale += np.log1p(-step)
                if not self.fit(iterations):
                    self.log_scale -= np.log1p(-step)
                    break
        for step in self.options.leg_steps:
            for leg in range(len(self.legs)):
                self.log_scale[leg] += np.log1p(-step)
                if not self.fit(iterations // 2):
                    self.log_scale[leg] -= np.log1p(-step)
        return True

    def model_steps(self) -> float:
        return float(self.durations().sum()) / self.model.env_dt


def _fit_thrust(
    retimer: _Retimer, thrust: np.ndarray, mid_heading: np.ndarray, entry: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: thrust alone, on the env's step grid with the headings the robot had, so that each
    zone's entry step reaches its (shifted) target. Returns (thrust, model positions)."""
    f64 = torch.float64
    model, options = retimer.model, retimer.options
    raw = torch.tensor(np.arctanh(np.clip(thrust, -0.95, 0.95)), dtype=f64, requires_grad=True)
    heading = torch.tensor(mid_heading, dtype=f64)
    duration = torch.full((len(thrust),), model.env_dt, dtype=f64)
    goal = torch.tensor(targets, dtype=f64)
    index = torch.tensor(entry)

    def excess() -> torch.Tensor:
        positions = model.positions(torch.tanh(raw), heading, duration, retimer.start)
        return _entry_excess(positions[index], goal, options.margin)

    _minimise_excess([raw], excess, options.fit_iterations)
    with torch.no_grad():
        return torch.tanh(raw).numpy(), model.positions(torch.tanh(raw), heading, duration, retimer.start).numpy()


def refine_episode(
    instance: Instance, actions: np.ndarray, options: RefineOptions | None = None, model: RobotModel | None = None
) -> RefinedEpisode:
    """Retime one map's finished episode (``actions``: [steps, 2], from reset to its end).

    Returns the best episode that really happened (re-played from its actions), the incumbent
    itself where no retimed run beat it. ``ReplayMismatch`` if a re-play disagrees with its run
    (the env would not be deterministic)."""
    if instance.task not in RETIMED_TASKS:
        raise ValueError(
            f"retiming covers {' and '.join(RETIMED_TASKS)}; {instance.task} episodes re-enter zones under "
            "cooldowns, which it does not model"
        )
    options = options or RefineOptions()
    model = model or RobotModel.from_mujoco()
    actions = np.asarray(actions, dtype=np.float32)
    order, entries, incumbent_return, success = _incumbent_legs(instance, actions)
    best = RefinedEpisode(
        instance, incumbent_return, actions, success, incumbent_return, tuple(order), float(len(actions))
    )
    if not order:
        return best
    legs = np.diff([0, *entries])  # >= 1: at most one zone is entered per step
    retimer = _Retimer(instance, actions, legs, instance.zones[order], model, options)
    if not retimer.shorten():
        return best
    with torch.no_grad():
        thrust_model, heading_model, _ = (t.numpy() for t in retimer.trajectory())
        times = np.cumsum(retimer.durations().numpy())
    # The model's controls on the env's grid: thrust at each env step's middle, the heading
    # wanted at its end; zone k is due at the env step nearest the model's entry time.
    dt = model.env_dt
    steps = int(np.ceil(times[-1] / dt)) + 1
    clock = (np.arange(steps) + 1) * dt
    thrust = thrust_model[np.minimum(np.searchsorted(times, clock - dt / 2), len(times) - 1)]
    heading_ref = heading_model[np.minimum(np.searchsorted(times, clock - 1e-9), len(times) - 1)]
    entry = np.clip(np.round(times[retimer.entry.numpy()] / dt).astype(int) - 1, 0, steps - 1)
    zones = instance.zones[order]
    run = _run(instance, model, thrust, None, heading_ref)
    yaw = run.yaw
    shift = np.zeros_like(zones)
    candidates = []
    for round_ in range(options.rounds):
        if run.ended is not None:
            commands = np.stack([model.full_thrust * np.clip(thrust, -1, 1), yaw], 1)
            candidates.append((run.episode_return, commands[: run.ended]))
        if round_ == options.rounds - 1:
            break
        # The headings the robot had, held over each step (their mean); after an early end the
        # commands that were not used stand still.
        reached = run.ended or steps
        headings = np.concatenate([[instance.robot_yaw], run.headings[:reached]])
        mid = np.concatenate([0.5 * (headings[1:] + headings[:-1]), np.full(steps - reached, headings[-1])])
        yaw = np.concatenate([yaw[:reached], np.zeros(steps - reached)])
        thrust, predicted = _fit_thrust(retimer, thrust, mid, entry, zones - shift)
        run = _run(instance, model, thrust, yaw, heading_ref)
        seen = entry < (run.ended or steps)  # the entries this run lived to reach
        shift[seen] = run.positions[entry[seen]] - predicted[entry[seen]]
    candidates = [c for c in candidates if c[0] > incumbent_return]
    if not candidates:
        return best
    value, chosen = max(candidates, key=lambda c: c[0])
    chosen = chosen.astype(np.float32)
    [(replayed, success)] = replay_actions([instance], [chosen])
    if replayed != value:
        raise ReplayMismatch(
            f"{instance.task} map {instance.seed}: a retimed run scored {value}, its replay {replayed}"
        )
    return RefinedEpisode(instance, replayed, chosen, success, incumbent_return, tuple(order), retimer.model_steps())


def refine_episodes(
    instances: Sequence[Instance],
    actions: Sequence[np.ndarray],
    options: RefineOptions | None = None,
    progress: str | None = None,
) -> list[RefinedEpisode]:
    """:func:`refine_episode` for each map (``progress``: a label for a bar, on a terminal)."""
    if len(instances) != len(actions):
        raise ValueError(f"{len(instances)} instances but {len(actions)} action sequences")
    model = RobotModel.from_mujoco()
    return [
        refine_episode(inst, acts, options, model)
        for inst, acts in tqdm(
            list(zip(instances, actions, strict=True)),
            desc=progress,
            unit="map",
            disable=progress is None or not sys.stderr.isatty(),
        )
    ]
