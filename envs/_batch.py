"""The engine under both envs: B episodes of one task, physics and rules stepped together.

:class:`TaskBatch` owns the [B, nstate] physics array, the batched :class:`~envs.rules.TaskState`
and the instance each row plays. The single env is a ``TaskBatch`` of one; the vector env adds
autoreset around a ``TaskBatch`` of B. Neither steps anything the other does not.
"""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Sequence
from typing import Any, SupportsIndex, cast

import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from . import rules
from .instances import HORIZON, Instance, InstanceError, TaskSpec, make_instance, task_spec
from .world import INTEGRATORS, PointWorld

AGENT_FEATURES = 8


def check_integer(value: object, name: str, *, minimum: int, maximum: int | None = None) -> int:
    """``value`` as a Python int in [minimum, maximum], or a ``ValueError`` naming ``name``.

    Python and numpy integers pass, and so do floats with an integral value (2.0); bools do not
    (``True`` is an int to Python but never a count), nor do 2.5, strings or None. Checked here,
    at the argument, because the first use of a bad count is deep in numpy or MuJoCo, whose
    errors name neither the argument nor the fix.
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    try:
        number = operator.index(cast(SupportsIndex, value))  # anything else raises TypeError here
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if maximum is not None and not minimum <= number <= maximum:
        raise ValueError(f"{name} must be an integer in {minimum} … {maximum}, got {number}")
    if number < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {number}")
    return int(number)


def check_rows(rows: npt.ArrayLike, batch_size: int) -> np.ndarray:
    """``rows`` as a 1-D array of row indices in [0, batch_size); anything else (a boolean mask,
    floats, a negative index) is refused rather than read as something it is not."""
    array = np.asarray(rows)
    if array.ndim != 1 or not len(array) or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"rows must be a non-empty 1-D list of row indices, got {array.dtype} of shape {array.shape}")
    if array.min() < 0 or array.max() >= batch_size:
        raise ValueError(f"rows must lie in [0, {batch_size}), got {array.min()} … {array.max()}")
    return array.astype(np.intp)


def observation_space(spec: TaskSpec, n_zones: int | None = None) -> spaces.Dict:
    """The single-env ``Dict(agent=Box(8,), zones=Box(N, d))`` space (SPEC section 4)."""
    n = spec.n_zones if n_zones is None else n_zones
    # Finite bounds, from the dynamics (measured under bang-bang control): the speed stays below
    # 1.01 x the 1.5 m/s terminal speed and the yaw rate below 1.02 x 3 rad/s, so |v/1.5| and
    # |ω/3| < 2. There are no walls, but in 2000 steps (40 s) the robot gets at most
    # 2.6 + 40 x 1.52 ≈ 63 m from the centre, so |x/3| < 21 < 25.
    agent_low = np.array([0, -25, -25, -1, -1, -2, -2, -2], dtype=np.float32)
    agent_high = -agent_low
    agent_high[0] = 1.0
    # Zone centres lie in the 6 m arena (Instance checks it), so x/3 and y/3 are in [-1, 1].
    zone_low = np.zeros(spec.zone_features, dtype=np.float32)
    zone_high = np.ones(spec.zone_features, dtype=np.float32)
    zone_low[:2] = -1.0
    if spec.has_deadlines:
        zone_low[3] = -1.0  # τ = (T_i - t)/H reaches -1 at worst
    return spaces.Dict(
        {
            "agent": spaces.Box(agent_low, agent_high, dtype=np.float32),
            "zones": spaces.Box(
                np.broadcast_to(zone_low, (n, spec.zone_features)),
                np.broadcast_to(zone_high, (n, spec.zone_features)),
                dtype=np.float32,
            ),
        }
    )


def action_space() -> spaces.Box:
    """a[0] thrust along the heading, a[1] yaw-rate command, both in [-1, 1]."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def resolve_instance(task: str, choice: Instance | int, n_zones: int | None = None) -> Instance:
    """An ``Instance`` from an Instance or an instance seed, checked to belong to ``task``."""
    if isinstance(choice, Instance):
        if choice.task != task:
            raise ValueError(f"instance is {choice.task}, but this env plays {task}")
        if n_zones is not None and choice.n_zones != n_zones:
            raise ValueError(f"instance has {choice.n_zones} zones, this env expects {n_zones}")
        return choice
    if isinstance(choice, (int, np.integer)) and not isinstance(choice, bool):
        return make_instance(task, int(choice), n_zones)
    # A ValueError, like every other bad instance: callers (and the CLI) report those as input errors.
    raise InstanceError(f"an instance must be an Instance or an integer seed, got {type(choice).__name__} {choice!r}")


class TaskBatch:
    """B episodes of one task. ``reset_rows`` before the first ``step``."""

    def __init__(
        self,
        task: str,
        batch_size: int,
        *,
        n_zones: int | None = None,
        integrator: str = "Euler",
        num_threads: int | None = None,
        time_limit: int = HORIZON,
    ) -> None:
        self.spec = task_spec(task)
        # Every argument is checked before the world is built: both envs and the variants make
        # their batch here, so this is the one place a bad value is caught for all of them.
        batch_size = check_integer(batch_size, "batch_size", minimum=1)
        if n_zones is None:
            self.n_zones = self.spec.n_zones
        else:
            # One zone is a valid TSP; a ColourMatch zone alone is always one colour (solved at
            # the start). The upper limit depends on the instances: generated maps fail at
            # reset when their keepouts do not fit, hand-made ones may hold more zones.
            self.n_zones = check_integer(n_zones, "n_zones", minimum=1)
            if self.spec.has_colours and self.n_zones < 2:
                raise ValueError(
                    f"n_zones must be >= 2 for {self.spec.name} (one zone is always one colour, "
                    f"solved before it starts), got {self.n_zones}"
                )
        time_limit = check_integer(time_limit, "the time limit", minimum=1, maximum=HORIZON)
        if not isinstance(integrator, str) or integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {integrator!r}; choose one of {', '.join(map(repr, INTEGRATORS))}")
        if num_threads is not None:
            num_threads = check_integer(num_threads, "num_threads", minimum=0)
        self.batch_size = batch_size
        self.time_limit = time_limit
        self.world = PointWorld(batch_size, integrator=integrator, num_threads=num_threads)
        self.instances: list[Instance | None] = [None] * batch_size
        self.physics = np.zeros((batch_size, self.world.nstate))
        self.state: rules.TaskState | None = None
        self._instance_seeds = np.full(batch_size, -1, dtype=np.int64)

    def close(self) -> None:
        self.world.close()

    def _require_state(self, what: str) -> rules.TaskState:
        """The rules' state, or a ``RuntimeError`` saying ``what`` needs a reset first."""
        if self.state is None:
            raise RuntimeError(f"reset the env before {what}")
        return self.state

    def reset_rows(self, rows: np.ndarray, instances: Sequence[Instance]) -> None:
        """Start rows ``rows`` [K] afresh on ``instances`` (K of them)."""
        rows = np.asarray(rows, dtype=np.intp)
        if len(rows) != len(instances):  # numpy would broadcast one instance over every row
            raise ValueError(f"reset_rows got {len(rows)} rows but {len(instances)} instances; give one per row")
        fresh = rules.initial_state(list(instances))
        self.physics[rows] = self.world.initial_state(list(instances))
        if self.state is None:
            if len(rows) != self.batch_size:
                raise RuntimeError("the first reset must start every row")
            self.state = rules.merge_rows(fresh, rows, fresh)
        else:
            self.state = rules.merge_rows(self.state, rows, fresh)
        for row, inst in zip(rows, instances, strict=True):
            self.instances[row] = inst
            self._instance_seeds[row] = -1 if inst.seed is None else inst.seed

    def start_late(self, elapsed: np.ndarray) -> None:
        """Every row's episode has ``elapsed`` [B] steps of the horizon behind it already (a fresh
        reset's rows, before their first step): its clock, and so its time left, move on."""
        state = self._require_state("moving its clocks")
        self.state = dataclasses.replace(state, t=state.t + elapsed.astype(state.t.dtype))

    def check_actions(self, actions: npt.ArrayLike) -> np.ndarray:
        """[B, 2] actions as float64 clipped to [-1, 1]; a wrong shape or a non-finite value raises."""
        try:
            checked = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"actions must be numeric: {error}") from None
        if checked.shape != (self.batch_size, 2):
            raise ValueError(
                f"actions have shape {checked.shape}, expected ({self.batch_size}, 2) as [thrust, yaw-rate] per env"
            )
        finite = np.isfinite(checked).all(axis=1)
        if not finite.all():
            bad = int(np.flatnonzero(~finite)[0])
            raise ValueError(
                f"action for env {bad} is not finite: {checked[bad].tolist()}; "
                "actions must be finite numbers (values outside [-1, 1] are clipped)"
            )
        return np.clip(checked, -1.0, 1.0)

    def step(self, actions: np.ndarray) -> rules.StepOutcome:
        """One env step of every row under already checked [B, 2] actions."""
        state = self._require_state("stepping it")
        self.physics = self.world.step(self.physics, actions)
        self.state, outcome = rules.step(state, self.world.robot_xy(self.physics), time_limit=self.time_limit)
        return outcome

    def observation(self) -> dict[str, np.ndarray]:
        """{"agent": [B, 8], "zones": [B, N, d]} float32."""
        state = self._require_state("observing it")
        return {
            "agent": self.world.agent_observation(self.physics, state.t, HORIZON),
            "zones": rules.zone_observation(state, HORIZON),
        }

    def info(self, outcome: rules.StepOutcome) -> dict[str, np.ndarray]:
        """[B] arrays for ``info``: the reward's two terms, success, progress, the zone that changed
        state this step (``entered``, -1 if none), t and the instance seed."""
        state = self._require_state("reading its info")
        progress_key = "hamming" if self.spec.has_colours else "zones_visited"
        return {
            "reward_dense": outcome.reward_dense,
            "reward_sparse": outcome.reward_sparse,
            "is_success": outcome.is_success,
            progress_key: outcome.progress,
            "entered": outcome.entered,
            "t": state.t.copy(),
            "instance_seed": self.instance_seeds(),
        }

    def reset_info(self) -> dict[str, np.ndarray]:
        """[B] arrays for the ``info`` of a reset: t, the instance seed, ``entered`` (-1) and the
        progress (``hamming`` or ``zones_visited``)."""
        state = self._require_state("reading its info")
        info = {
            "t": state.t.copy(),
            "instance_seed": self.instance_seeds(),
            "entered": np.full(self.batch_size, -1, dtype=np.int64),
        }
        if self.spec.has_colours:
            # rules.initial_state gives every state of a task with colours its colours, merge_rows
            # keeps them, and restore loads them back from the snapshot() that saved them.
            assert state.colours is not None
            info["hamming"] = rules.hamming_distance(state.colours)
        else:
            info["zones_visited"] = state.visited.sum(axis=1)
        return info

    def snapshot(self, rows: npt.ArrayLike | None = None) -> dict[str, Any]:
        """Everything that determines the future of this batch, as plain lists and arrays.

        ``rows``: the snapshot of a batch made of these rows, in this order (repeats allowed),
        for :meth:`restore` into a batch of ``len(rows)``; default every row.
        """
        current = self._require_state("taking a snapshot")
        take = np.arange(self.batch_size) if rows is None else check_rows(rows, self.batch_size)
        # Every field but the task name is a per-row array (or None where the task has none).
        state = {k: (v[take] if isinstance(v, np.ndarray) else v) for k, v in dataclasses.asdict(current).items()}
        instances: list[dict[str, Any]] = []
        for row in take:
            inst = self.instances[row]
            # Every row has an instance once there is a state: the first reset_rows must start
            # every row (it refuses fewer), and restore sets every row.
            assert inst is not None
            instances.append(inst.to_dict())
        return {
            "physics": self.physics[take],
            "state": state,
            "instances": instances,
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Undo everything since :meth:`snapshot` (or load one from another process)."""
        instances = [Instance.from_dict(d) for d in snapshot["instances"]]
        if len(instances) != self.batch_size:
            raise ValueError(f"snapshot has {len(instances)} envs, this batch has {self.batch_size}")
        self.physics = np.array(snapshot["physics"], dtype=np.float64).reshape(self.physics.shape)
        # Field name -> array, or None for the optional fields a task does not use; TaskState's
        # constructor checks the names (t, zones and visited are never None in a snapshot).
        fields: dict[str, Any] = {
            k: (None if v is None else np.array(v)) for k, v in snapshot["state"].items() if k != "task"
        }
        self.state = rules.TaskState(task=snapshot["state"]["task"], **fields)
        self.instances = list(instances)  # as list[Instance | None], the attribute's type
        self._instance_seeds = np.array([-1 if i.seed is None else i.seed for i in instances], dtype=np.int64)

    def instance_seeds(self) -> np.ndarray:
        """[B] int64 instance seeds, -1 for hand-made instances."""
        return self._instance_seeds.copy()
