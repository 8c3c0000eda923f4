"""Plan-guided variants of the tasks (SPEC section 5): an ordered plan, or zone goals.

Both variants play exactly the base task (same physics, same rules, same true reward) and add
guidance on top:

* **Ordered** (the paper's "TSP-Solver"): a planner orders the zones at reset; the observation shows
  the remaining order as one extra zone feature 0.5^k.
* **Goal** (the "Zone-goals" interface): the env holds a goal zone per sub-env, set from outside
  through ``set_goals`` (or, by default, taken from the planner's order) and shown in the
  observation with a mask of the zones that may be goals.

Both offer the shaped low-level reward: the decrease of the distance from the robot to the current
target zone since the previous step. The bookkeeping lives in a :class:`~envs._batch.TaskBatch`
subclass, so that the base envs' autoreset (both modes) and the single env's batch-of-one drive it
unchanged: every reset, step and observation of a row passes through it.

The planner is an argument (``planner(instance) -> zone order``): this layer imports nothing of
``planners``. ``import combrl.planners.robot`` registers ``combrl/<Task>-Ordered-v0`` and
``combrl/<Task>-Goal-v0`` with the exact planner as their default (``planners.robot.zone_order``).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from ._batch import TaskBatch, check_rows
from .env import TaskEnv, TaskVectorEnv
from .instances import Instance
from .rules import StepOutcome, TaskState, nearest_wanted_zone

__all__ = [
    "REWARD_MODES",
    "VARIANTS",
    "GoalEnv",
    "GoalVectorEnv",
    "OrderedEnv",
    "OrderedVectorEnv",
    "Planner",
    "variant_id",
]

Planner = Callable[[Instance], Sequence[int]]
"""``planner(instance) -> zone indices in the order to enter them`` (ColourMatch: may repeat)."""

VARIANTS = ("Ordered", "Goal")
REWARD_MODES = ("task", "shaped")
_PLAN_CACHE_SIZE = 1024
"""Plans kept per env: evaluation replays each instance several times, and planning a 15-zone
instance costs tens of milliseconds, far more than an env step."""


def variant_id(task: str, variant: str) -> str:
    """The registered id, e.g. ``variant_id("PointTSP", "Ordered") == "combrl/PointTSP-Ordered-v0"``."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    return f"combrl/{task}-{variant}-v0"


# --- the engine: a TaskBatch that also tracks plans, targets and the shaped reward ----------------


class _GuidedBatch(TaskBatch):
    """B episodes plus, per row, the remaining plan, the current target zone and the shaped reward.

    Subclasses say how the target is chosen (:meth:`_start`, :meth:`_advance`) and what the
    observation adds (:meth:`observation`, :meth:`extend_space`).
    """

    def __init__(self, task: str, batch_size: int, *, planner: Planner | None, use_plans: bool, **kwargs: Any) -> None:
        if use_plans and planner is None:
            raise ValueError(
                "this plan-guided env needs a planner: pass planner=… (a callable instance -> zone "
                "order, e.g. combrl.planners.robot.zone_order), or import combrl.planners.robot and use the "
                f"registered id combrl/{task}-Ordered-v0 / -Goal-v0, whose default planner is the exact one"
            )
        super().__init__(task, batch_size, **kwargs)
        self._planner = planner
        self._use_plans = use_plans
        self._plan_cache: dict[Instance, tuple[int, ...]] = {}
        self.plans: list[list[int]] = [[] for _ in range(batch_size)]
        """Remaining plan of each row: zones still to enter, in order."""
        self.target = np.full(batch_size, -1, dtype=np.int64)
        """[B] zone the shaped reward pulls toward (-1: none)."""
        self.shaped = np.zeros(batch_size)
        """[B] the last step's shaped reward."""
        self.ended = np.zeros(batch_size, dtype=bool)
        """[B] the row's episode ended on the last step (it is reset before it plays again)."""
        self._distance = np.zeros(batch_size)

    def _current_state(self) -> TaskState:
        """The rules' state. Every caller runs after the first ``reset_rows``, which sets it (the
        envs refuse to step, observe or take goals before a reset)."""
        state = self.state
        assert state is not None
        return state

    def snapshot(self, rows: npt.ArrayLike | None = None) -> dict:
        """The base snapshot plus the remaining plans, targets and shaped-reward state (of
        ``rows`` only, in that order, if given)."""
        snap = super().snapshot(rows)
        take = np.arange(self.batch_size) if rows is None else check_rows(rows, self.batch_size)
        snap["guided"] = {
            "plans": [list(self.plans[r]) for r in take],
            "target": self.target[take],
            "shaped": self.shaped[take],
            "ended": self.ended[take],
            "distance": self._distance[take],
        }
        return snap

    def restore(self, snapshot: dict) -> None:
        super().restore(snapshot)
        guided = snapshot["guided"]
        self.plans = [list(int(z) for z in p) for p in guided["plans"]]
        self.target = np.array(guided["target"], dtype=np.int64)
        self.shaped = np.array(guided["shaped"], dtype=np.float64)
        self.ended = np.array(guided["ended"], dtype=bool)
        self._distance = np.array(guided["distance"], dtype=np.float64)

    # --- plans ------------------------------------------------------------------------------
    def _plan_for(self, instance: Instance) -> list[int]:
        if instance in self._plan_cache:
            return list(self._plan_cache[instance])
        planner = self._planner
        assert planner is not None  # checked in __init__ whenever plans are used
        order: list[int] = []
        for z in planner(instance):
            try:
                z = operator.index(z)  # integers only: a float index is a planner bug
            except TypeError:
                raise ValueError(f"the planner returned {z!r}: plans are sequences of zone indices") from None
            if not 0 <= z < instance.n_zones:
                raise ValueError(f"the planner returned zone {z}; the instance has zones 0 … {instance.n_zones - 1}")
            order.append(z)
        if not self.spec.has_colours and len(set(order)) != len(order):
            raise ValueError(f"the planner repeated a zone in a {self.spec.name} plan: {order}")
        if len(self._plan_cache) >= _PLAN_CACHE_SIZE:
            self._plan_cache.pop(next(iter(self._plan_cache)))  # oldest first
        self._plan_cache[instance] = tuple(order)
        return order

    def _plan_heads(self, rows: np.ndarray) -> np.ndarray:
        """[K] first zone of each row's remaining plan, -1 where the task needs nothing more.

        A plan that ran out while the task is unfinished (a TimedTSP plan that skips zones, a
        ColourMatch plan overtaken by colour changes off plan) gets the nearest zone still worth
        entering, so that a target exists as long as the episode can still score.
        """
        heads = np.full(len(rows), -1, dtype=np.int64)
        nearest = None
        for j, r in enumerate(rows):
            plan = self.plans[r]
            if not plan:
                if nearest is None:
                    nearest = nearest_wanted_zone(self._current_state(), self.world.robot_xy(self.physics))
                if nearest[r] >= 0:
                    plan.append(int(nearest[r]))
            if plan:
                heads[j] = plan[0]
        return heads

    def _distance_to(self, target: np.ndarray) -> np.ndarray:
        """[B] world-frame distance from each robot to zone ``target`` [B] (0 where target < 0)."""
        rows = np.arange(self.batch_size)
        centre = self._current_state().zones[rows, np.maximum(target, 0)]
        distance = np.linalg.norm(centre - self.world.robot_xy(self.physics), axis=1)
        return np.where(target >= 0, distance, 0.0)

    # --- the TaskBatch hooks ----------------------------------------------------------------
    def reset_rows(self, rows: np.ndarray, instances: Sequence[Instance]) -> None:
        super().reset_rows(rows, instances)
        rows = np.asarray(rows, dtype=np.intp)
        for r, inst in zip(rows, instances, strict=True):
            self.plans[r] = self._plan_for(inst) if self._use_plans else []
        self.ended[rows] = False
        self.shaped[rows] = 0.0
        self._start(rows)
        self._distance[rows] = self._distance_to(self.target)[rows]

    def step(self, actions: np.ndarray) -> StepOutcome:
        outcome = super().step(actions)
        entered, target = outcome.entered, self.target
        reached = (target >= 0) & (entered == target)
        now = self._distance_to(target)
        self.shaped = np.where((target >= 0) & ~reached, self._distance - now, 0.0)
        if self.spec.has_colours:
            # A colour change anywhere but at the target undoes planned work (ref: -1).
            self.shaped -= (entered >= 0) & (entered != target)
        for r in np.flatnonzero(entered >= 0):
            plan = self.plans[r]
            if entered[r] in plan:
                plan.remove(entered[r])  # the first occurrence: ColourMatch plans repeat zones
        self.ended = outcome.terminated | outcome.truncated
        self._advance(reached)
        self._distance = self._distance_to(self.target)
        return outcome

    def info(self, outcome: StepOutcome) -> dict[str, np.ndarray]:
        info = super().info(outcome)
        info["task_reward"] = outcome.reward
        info["shaped_reward"] = self.shaped.copy()
        info.update(self._extra_info())
        return info

    def reset_info(self) -> dict[str, np.ndarray]:
        info = super().reset_info()
        info["task_reward"] = np.zeros(self.batch_size)
        info["shaped_reward"] = np.zeros(self.batch_size)
        info.update(self._extra_info())
        return info

    # --- what subclasses decide -------------------------------------------------------------
    def _start(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _advance(self, reached: np.ndarray) -> None:
        raise NotImplementedError

    def _extra_info(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def extend_space(self, space: spaces.Dict) -> spaces.Dict:
        raise NotImplementedError


class _OrderedBatch(_GuidedBatch):
    """The target is always the head of the remaining plan; the plan is an extra zone feature."""

    def __init__(self, task: str, batch_size: int, *, planner: Planner | None, **kwargs: Any) -> None:
        super().__init__(task, batch_size, planner=planner, use_plans=True, **kwargs)

    def _start(self, rows: np.ndarray) -> None:
        self.target[rows] = self._plan_heads(rows)

    def _advance(self, reached: np.ndarray) -> None:
        # Entries off target only shorten the plan behind its head, so re-reading every head is
        # the same as advancing the rows that reached theirs (and keeps exhausted plans refilled).
        self.target[:] = self._plan_heads(np.arange(self.batch_size))

    def _extra_info(self) -> dict[str, np.ndarray]:
        return {"target": self.target.copy()}

    def plan_feature(self) -> np.ndarray:
        """[B, N] float32: 0.5^k for the zone at position k of the remaining plan (its first
        occurrence), 0 for zones not in it."""
        feature = np.zeros((self.batch_size, self.n_zones), dtype=np.float32)
        for r, plan in enumerate(self.plans):
            for k in range(len(plan) - 1, -1, -1):  # backwards, so that the first occurrence wins
                feature[r, plan[k]] = 0.5**k
        return feature

    def observation(self) -> dict[str, np.ndarray]:
        obs = super().observation()
        obs["zones"] = np.concatenate([obs["zones"], self.plan_feature()[..., None]], axis=2)
        return obs

    def extend_space(self, space: spaces.Dict) -> spaces.Dict:
        zones = space["zones"]
        assert isinstance(zones, spaces.Box)  # envs._batch.observation_space: zones is a Box
        n = zones.shape[0]
        low = np.concatenate([zones.low, np.zeros((n, 1), dtype=np.float32)], axis=1)
        high = np.concatenate([zones.high, np.ones((n, 1), dtype=np.float32)], axis=1)
        return spaces.Dict({**space.spaces, "zones": spaces.Box(low, high, dtype=np.float32)})


class _GoalBatch(_GuidedBatch):
    """The target is a goal zone set from outside, or (``auto_goals``) the head of the plan."""

    def __init__(self, task: str, batch_size: int, *, planner: Planner | None, auto_goals: bool, **kwargs: Any) -> None:
        # Without automatic goals the plan is never read: do not pay for planning.
        super().__init__(task, batch_size, planner=planner, use_plans=auto_goals, **kwargs)
        self.auto_goals = auto_goals

    def valid_goals(self) -> np.ndarray:
        """[B, N] bool: TSP tasks the unvisited zones, ColourMatch every zone."""
        if self.spec.has_colours:
            return np.ones((self.batch_size, self.n_zones), dtype=bool)
        return ~self._current_state().visited

    def needs_goal(self) -> np.ndarray:
        """[B] bool: no goal, and the episode goes on (an ended episode waits for its reset)."""
        return (self.target < 0) & ~self.ended

    def _start(self, rows: np.ndarray) -> None:
        self.target[rows] = self._plan_heads(rows) if self.auto_goals else -1

    def _advance(self, reached: np.ndarray) -> None:
        rows = np.flatnonzero(reached)
        self.target[rows] = self._plan_heads(rows) if self.auto_goals else -1

    def _extra_info(self) -> dict[str, np.ndarray]:
        return {"goal": self.target.copy(), "needs_goal": self.needs_goal()}

    def set_goals(self, goals: npt.ArrayLike, mask: npt.ArrayLike | None = None) -> None:
        if self.state is None:
            raise RuntimeError("reset the env before setting goals")
        b = self.batch_size
        goals = np.asarray(goals)
        mask = np.ones(b, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if goals.shape != (b,) or mask.shape != (b,):
            raise ValueError(f"goals (and mask) must have shape ({b},), one per env; got {goals.shape}")
        if goals.dtype == bool or not np.issubdtype(goals.dtype, np.integer):
            raise ValueError(f"goals must be integer zone indices, got dtype {goals.dtype}")
        valid = self.valid_goals()
        rows = np.flatnonzero(mask)
        # Check every row before changing any, so that a failed call changes nothing.
        for i in rows:
            g = int(goals[i])
            if not 0 <= g < self.n_zones:
                raise ValueError(f"goal {g} for env {i} is out of range: the zones are 0 … {self.n_zones - 1}")
            if not valid[i, g]:
                raise ValueError(f"goal {g} for env {i} is not a valid goal: zone {g} was already visited")
        self.target[rows] = goals[rows]
        # The shaped reward measures progress toward the new goal from where the robot is now.
        self._distance[rows] = self._distance_to(self.target)[rows]

    def require_goals(self, rows: np.ndarray) -> None:
        """Raise ``ValueError`` naming the first of ``rows`` [B] bool that has no valid goal."""
        valid = self.valid_goals()[np.arange(self.batch_size), np.maximum(self.target, 0)]
        missing = rows & ~((self.target >= 0) & valid)
        if missing.any():
            i = int(np.flatnonzero(missing)[0])
            raise ValueError(
                f"env {i} has no goal: set one with set_goals() before stepping "
                "(info['needs_goal'] says which envs need one)"
            )

    def observation(self) -> dict[str, np.ndarray]:
        obs = super().observation()
        rows = np.arange(self.batch_size)
        centre = self._current_state().zones[rows, np.maximum(self.target, 0)] / 3.0
        obs["goal"] = np.where((self.target >= 0)[:, None], centre, 0.0).astype(np.float32)
        obs["goal_mask"] = self.valid_goals().astype(np.int8)
        return obs

    def extend_space(self, space: spaces.Dict) -> spaces.Dict:
        return spaces.Dict(
            {
                **space.spaces,
                # Zone centres lie in the arena, so x/3 and y/3 are in [-1, 1].
                "goal": spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32),
                "goal_mask": spaces.MultiBinary(self.n_zones),
            }
        )


_Guided = TypeVar("_Guided", bound=_GuidedBatch)


def _rebuild(batch: TaskBatch, cls: type[_Guided], **extra: Any) -> _Guided:
    """A guided batch configured like ``batch``, which is closed.

    The base envs build a plain ``TaskBatch`` in their constructors; swapping it for the subclass
    afterwards reuses their argument handling instead of repeating it.
    """
    guided = cls(
        batch.spec.name,
        batch.batch_size,
        n_zones=batch.n_zones,
        integrator=batch.world.integrator,
        num_threads=batch.world.num_threads,
        time_limit=batch.time_limit,
        **extra,
    )
    batch.close()
    return guided


def _check_reward_mode(reward: str) -> str:
    if reward not in REWARD_MODES:
        raise ValueError(f"reward must be one of {', '.join(REWARD_MODES)}, got {reward!r}")
    return reward


# --- the envs ---------------------------------------------------------------------------------


class _GuidedEnv(TaskEnv):
    """A :class:`TaskEnv` whose batch of one is a guided batch."""

    _batch: _GuidedBatch

    def __init__(
        self,
        task: str,
        *,
        reward: str,
        batch_class: type[_GuidedBatch],
        batch_kwargs: dict[str, Any],
        **kwargs: Any,
    ) -> None:
        self.reward_mode = _check_reward_mode(reward)
        super().__init__(task, **kwargs)
        self._batch = _rebuild(self._batch, batch_class, **batch_kwargs)
        base_space = self.observation_space
        assert isinstance(base_space, spaces.Dict)  # envs._batch.observation_space is a Dict
        self.observation_space = self._batch.extend_space(base_space)

    def step(self, action: npt.ArrayLike) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        if self.reward_mode == "shaped":
            reward = float(info["shaped_reward"])
        return obs, reward, terminated, truncated, info


class _GuidedVectorEnv(TaskVectorEnv):
    """A :class:`TaskVectorEnv` whose batch is a guided batch."""

    _batch: _GuidedBatch

    def __init__(
        self,
        task: str,
        num_envs: int,
        *,
        reward: str,
        batch_class: type[_GuidedBatch],
        batch_kwargs: dict[str, Any],
        **kwargs: Any,
    ) -> None:
        self.reward_mode = _check_reward_mode(reward)
        super().__init__(task, num_envs, **kwargs)
        self._batch = _rebuild(self._batch, batch_class, **batch_kwargs)
        base_space = self.single_observation_space
        assert isinstance(base_space, spaces.Dict)  # envs._batch.observation_space is a Dict
        self.single_observation_space = self._batch.extend_space(base_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def _check_before_step(self, playing: np.ndarray) -> None:
        """Called with the [B] rows whose action will be played, before anything is stepped."""

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        # NEXT_STEP autoreset: these rows start a new episode this step and ignore their action.
        fresh = self._needs_reset.copy()
        if self._batch.state is not None:
            self._check_before_step(~fresh)
        obs, task_reward, terminated, truncated, infos = super().step(actions)
        shaped = self._batch.shaped.copy()  # 0 on rows reset this step: reset_rows clears it
        # The base env overwrites a freshly reset row's info with its reset info; the rewards of
        # this step, though, belong with the rewards returned, in both autoreset modes.
        infos["task_reward"] = task_reward.copy()
        infos["shaped_reward"] = shaped
        reward = shaped.copy() if self.reward_mode == "shaped" else task_reward
        return obs, reward, terminated, truncated, infos


_SHAPED_DOC = """
    The shaped reward (``reward="shaped"``) is the decrease of the world-frame distance from the
    robot to the current target zone since the previous step, 0 on the step the target is
    reached (and while there is no target); ColourMatch adds -1 when a zone other than the target
    changes colour (ref). ``info["shaped_reward"]`` always carries it and ``info["task_reward"]``
    the base task's reward (what evaluation counts), whichever one the env returns."""

_PLANNER_DOC = """
    ``planner``: a callable ``planner(instance) -> zone indices`` in the order to enter them
    (ColourMatch: a sequence of zone entries, zones may repeat), run at every reset (plans are
    cached per instance). Required wherever plans are used; the registered ids (``import planners``)
    default to ``planners.robot.zone_order``, the exact solver under the calibrated travel model.
    Entering any zone removes it (its first occurrence) from the remaining plan. When the plan runs
    out while the task is unfinished, the nearest zone still worth entering becomes a plan of one."""

_ORDERED_DOC = (
    """
    A plan-guided combrl task (SPEC section 5, the paper's "TSP-Solver"; reference ``PointTSP-v2``):
    a planner orders the zones at reset, and the observation shows what remains of that order.
    The task itself (physics, rules, termination) is the base task's.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: [thrust, yaw-rate command], as the base task.

    ## Observation Space
    The base ``Dict(agent=Box(8,), zones=Box(N, d + 1))`` with one more feature per zone row:
    0.5^k for the zone at position k (0-based) of the remaining plan (its first occurrence), 0 for
    zones not in the plan; in [0, 1].

    ## Rewards
    ``reward="task"`` (default): the base task's reward. ``reward="shaped"``: toward the target,
    the first zone of the remaining plan (``info["target"]``, -1 if none)."""
    + _SHAPED_DOC
    + """

    ## Episode End
    As the base task.

    ## Arguments
    ``task``, ``reward``, ``planner``; every other argument as the base env."""
    + _PLANNER_DOC
    + """

    ## Version History
    * v0: first release.
"""
)

_GOAL_DOC = (
    """
    A goal-conditioned combrl task (SPEC section 5, the Zone-goals interface): the env holds a
    goal zone per episode, which an outside decision-maker (a high-level policy, a planner, a
    script) sets with ``set_goals`` at reset and whenever the previous goal is reached. With
    ``auto_goals=True`` (default) the env takes the next goal from its planner's plan itself, so
    that it runs standalone; a goal set from outside overrides it until reached. The task itself
    (physics, rules, termination) is the base task's.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: [thrust, yaw-rate command], as the base task.

    ## Observation Space
    The base ``Dict(agent, zones)`` plus ``goal`` = ``Box(-1, 1, (2,))``, the goal zone's
    (x/3, y/3) ([0, 0] while there is none), and ``goal_mask`` = ``MultiBinary(N)``, the zones
    that may be goals: TSP tasks the unvisited zones, ColourMatch every zone.

    ## Rewards
    ``reward="shaped"`` (default), toward the goal; ``reward="task"``: the base task's reward."""
    + _SHAPED_DOC
    + """

    ## Goals
    ``set_goals(goals)`` (single env: ``set_goal(goal)``) sets them and returns the observation
    updated with them; an out-of-range or masked-out goal raises ``ValueError`` naming the env.
    ``info["goal"]`` is the goal (-1 if none) and ``info["needs_goal"]`` says where one must be set
    before the next step (``auto_goals=False``: after a reset and after a goal was reached);
    stepping an episode without a valid goal raises ``ValueError`` naming the env.

    ## Episode End
    As the base task.

    ## Arguments
    ``task``, ``reward``, ``auto_goals``, ``planner`` (read only with ``auto_goals``); every other
    argument as the base env."""
    + _PLANNER_DOC
    + """

    ## Version History
    * v0: first release.
"""
)


class OrderedEnv(_GuidedEnv):
    __doc__ = "One episode of a plan-ordered combrl task (a guided batch of one).\n" + _ORDERED_DOC

    _batch: _OrderedBatch

    def __init__(
        self, task: str = "PointTSP", *, reward: str = "task", planner: Planner | None = None, **kwargs: Any
    ) -> None:
        super().__init__(task, reward=reward, batch_class=_OrderedBatch, batch_kwargs={"planner": planner}, **kwargs)

    @property
    def plan(self) -> tuple[int, ...]:
        """The remaining plan: zones still to enter, in order."""
        return tuple(self._batch.plans[0])

    @property
    def target(self) -> int:
        """The current target zone (the plan's first), -1 if none."""
        return int(self._batch.target[0])


class OrderedVectorEnv(_GuidedVectorEnv):
    __doc__ = "B episodes of a plan-ordered combrl task stepped together.\n" + _ORDERED_DOC

    _batch: _OrderedBatch

    def __init__(
        self,
        task: str = "PointTSP",
        num_envs: int = 1,
        *,
        reward: str = "task",
        planner: Planner | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            task,
            num_envs,
            reward=reward,
            batch_class=_OrderedBatch,
            batch_kwargs={"planner": planner},
            **kwargs,
        )

    @property
    def plans(self) -> list[tuple[int, ...]]:
        """Each sub-env's remaining plan."""
        return [tuple(p) for p in self._batch.plans]

    @property
    def targets(self) -> np.ndarray:
        """[B] current target zones (-1: none)."""
        return self._batch.target.copy()


class GoalEnv(_GuidedEnv):
    __doc__ = "One episode of a goal-conditioned combrl task (a guided batch of one).\n" + _GOAL_DOC

    _batch: _GoalBatch

    def __init__(
        self,
        task: str = "PointTSP",
        *,
        reward: str = "shaped",
        auto_goals: bool = True,
        planner: Planner | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            task,
            reward=reward,
            batch_class=_GoalBatch,
            batch_kwargs={"planner": planner, "auto_goals": bool(auto_goals)},
            **kwargs,
        )

    @property
    def goal(self) -> int:
        """The current goal zone, -1 if none."""
        return int(self._batch.target[0])

    def set_goal(self, goal: int) -> dict[str, np.ndarray]:
        """Make zone ``goal`` the goal; returns the observation updated with it."""
        return self.set_goals([goal])

    def set_goals(self, goals: npt.ArrayLike) -> dict[str, np.ndarray]:
        """``set_goal`` with a batch of one, for code written against the vector env."""
        goals = np.asarray(goals)
        if goals.ndim == 0:
            goals = goals[None]
        self._batch.set_goals(goals)
        return {k: v[0] for k, v in self._batch.observation().items()}

    def step(self, action: npt.ArrayLike) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if not self._done:
            self._batch.require_goals(np.ones(1, dtype=bool))
        return super().step(action)


class GoalVectorEnv(_GuidedVectorEnv):
    __doc__ = "B episodes of a goal-conditioned combrl task stepped together.\n" + _GOAL_DOC

    _batch: _GoalBatch

    def __init__(
        self,
        task: str = "PointTSP",
        num_envs: int = 1,
        *,
        reward: str = "shaped",
        auto_goals: bool = True,
        planner: Planner | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            task,
            num_envs,
            reward=reward,
            batch_class=_GoalBatch,
            batch_kwargs={"planner": planner, "auto_goals": bool(auto_goals)},
            **kwargs,
        )

    @property
    def goals(self) -> np.ndarray:
        """[B] current goal zones (-1: none)."""
        return self._batch.target.copy()

    @property
    def needs_goal(self) -> np.ndarray:
        """[B] bool: where a goal must be set before the next step (no goal, episode going on);
        ``info["needs_goal"]`` of the last step or reset."""
        return self._batch.needs_goal()

    def set_goals(self, goals: npt.ArrayLike, mask: npt.ArrayLike | None = None) -> dict[str, np.ndarray]:
        """Set the goal zone of every env (``mask`` [B] bool: only where True).

        An out-of-range goal or a masked-out one (a visited TSP zone) raises ``ValueError`` naming
        the env, and then no goal changes. Returns the observation updated with the new goals.
        """
        self._batch.set_goals(goals, mask)
        return self._batch.observation()

    def _check_before_step(self, playing: np.ndarray) -> None:
        self._batch.require_goals(playing)
