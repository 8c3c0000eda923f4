"""Instances: the pure data behind every episode, and the generator of the reference maps.

An :class:`Instance` is what an env plays and what a planner plans on: the robot's start and the zone
centres, plus the task's per-zone data (deadlines or colours). The generator reproduces the paper's
reference maps bit for bit (SPEC section 2), so evaluation seed 1 000 000 here is map 1 000 000 there.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._io import atomic_write

__all__ = [
    "ARENA_HALF_SIZE",
    "EVALUATION_SEEDS",
    "HORIZON",
    "TASKS",
    "TRAINING_SEEDS",
    "ZONE_RADIUS",
    "Instance",
    "InstanceError",
    "TaskSpec",
    "canonical_task_name",
    "evaluation_instances",
    "make_instance",
    "task_spec",
]

HORIZON = 2000
"""Episode length H in env steps (SPEC section 3)."""
ZONE_RADIUS = 0.2
"""A zone is entered when the robot's centre is within this distance of the zone centre."""
ARENA_HALF_SIZE = 3.0
"""Objects are placed in [-3 + keepout, 3 - keepout]^2."""
ROBOT_KEEPOUT = 0.4
ZONE_KEEPOUT = 0.55
MAX_DRAWS_PER_OBJECT = 100
MAX_LAYOUTS = 10_000

MAX_INSTANCE_SEED = 2**32 - 2
"""The largest instance seed: the map stream of seed s is ``RandomState(s + 1)`` (SPEC section 2),
which takes seeds < 2**32."""
EVALUATION_SEEDS = range(1_000_000, 1_000_100)
"""The paper's 100 evaluation maps."""
TRAINING_SEEDS = range(1, 100_001)
"""Seeds that training episodes draw from (the reference's range)."""


class InstanceError(ValueError):
    """An instance cannot be generated or read: the message says which value is wrong."""


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """What distinguishes the three tasks, as data."""

    name: str
    """Canonical name: ``PointTSP``, ``TimedTSP`` or ``ColourMatch``."""
    n_zones: int
    """Zones per instance."""
    zone_features: int
    """Width d of one row of the ``zones`` observation."""
    has_deadlines: bool = False
    has_colours: bool = False

    @property
    def env_id(self) -> str:
        return f"combrl/{self.name}-v0"


TASKS: dict[str, TaskSpec] = {
    "PointTSP": TaskSpec("PointTSP", n_zones=15, zone_features=3),
    "TimedTSP": TaskSpec("TimedTSP", n_zones=15, zone_features=4, has_deadlines=True),
    "ColourMatch": TaskSpec("ColourMatch", n_zones=6, zone_features=6, has_colours=True),
}
_TASK_ALIASES = {name.lower(): name for name in TASKS}
_TASK_ALIASES["colormatch"] = "ColourMatch"
_TASK_ALIASES.update({spec.env_id.lower(): name for name, spec in TASKS.items()})  # combrl/pointtsp-v0


def canonical_task_name(task: str | TaskSpec) -> str:
    """``"pointtsp"``, ``"PointTSP"``, the Gymnasium id ``"combrl/PointTSP-v0"`` -> ``"PointTSP"``;
    an unknown name raises with the valid ones."""
    if isinstance(task, TaskSpec):
        return task.name
    try:
        return _TASK_ALIASES[str(task).lower()]
    except KeyError:
        raise InstanceError(
            f"unknown task {task!r}; choose one of {', '.join(TASKS)} (or their Gymnasium ids, e.g. "
            f"{TASKS['PointTSP'].env_id})"
        ) from None


def task_spec(task: str | TaskSpec) -> TaskSpec:
    return TASKS[canonical_task_name(task)]


def _frozen_array(values: Any, dtype: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=dtype)
    except (TypeError, ValueError) as error:
        raise InstanceError(f"{name} must be numeric: {error}") from None
    if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape, strict=True)):
        raise InstanceError(f"{name} has shape {array.shape}, expected {shape}")
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise InstanceError(f"{name} contains non-finite values")
    array.setflags(write=False)
    return array


@dataclasses.dataclass(frozen=True, eq=False)
class Instance:
    """One map of one task. Immutable; arrays are read-only.

    Shapes: ``zones`` [N, 2]; ``zone_rotations``, ``deadlines``, ``colours`` [N].
    """

    task: str
    """Canonical task name."""
    seed: int | None
    """The generator seed, or ``None`` for a hand-made instance."""
    robot_xy: np.ndarray
    """Robot start (x0, y0) in metres."""
    robot_yaw: float
    """Robot start heading θ0 in radians."""
    zones: np.ndarray
    """Zone centres [N, 2] in metres."""
    zone_rotations: np.ndarray | None = None
    """Cosmetic yaw of each zone cylinder (drawn to stay in step with the reference stream)."""
    deadlines: np.ndarray | None = None
    """TimedTSP: step T_i by which zone i must be entered; the episode ends once T_i <= t unvisited."""
    colours: np.ndarray | None = None
    """ColourMatch: initial colour of each zone, 0 = blue, 1 = green, 2 = red."""

    def __post_init__(self) -> None:
        spec = task_spec(self.task)
        object.__setattr__(self, "task", spec.name)
        set_ = lambda field, value: object.__setattr__(self, field, value)  # noqa: E731
        set_("robot_xy", _frozen_array(self.robot_xy, np.float64, (2,), "robot_xy"))
        set_("zones", _frozen_array(self.zones, np.float64, (None, 2), "zones"))
        n = len(self.zones)
        if n == 0:
            raise InstanceError("an instance needs at least one zone")
        for name, xy in (("robot_xy", self.robot_xy), ("zones", self.zones)):
            if np.any(np.abs(xy) > ARENA_HALF_SIZE):
                raise InstanceError(f"{name} must lie in the arena [-3, 3] m x [-3, 3] m")
        if not math.isfinite(float(self.robot_yaw)):
            raise InstanceError("robot_yaw must be finite")
        set_("robot_yaw", float(self.robot_yaw))
        if self.seed is not None:
            set_("seed", int(self.seed))
        if self.zone_rotations is None:
            set_("zone_rotations", np.zeros(n))
        set_("zone_rotations", _frozen_array(self.zone_rotations, np.float64, (n,), "zone_rotations"))
        if spec.has_deadlines:
            if self.deadlines is None:
                raise InstanceError("a TimedTSP instance needs deadlines")
            set_("deadlines", _frozen_array(self.deadlines, np.int64, (n,), "deadlines"))
            if np.any(self.deadlines < 0):
                raise InstanceError("deadlines must be >= 0 steps")
        elif self.deadlines is not None:
            raise InstanceError(f"{spec.name} instances have no deadlines")
        if spec.has_colours:
            if self.colours is None:
                raise InstanceError("a ColourMatch instance needs colours")
            set_("colours", _frozen_array(self.colours, np.int64, (n,), "colours"))
            if np.any((self.colours < 0) | (self.colours > 2)):
                raise InstanceError("colours must be 0 (blue), 1 (green) or 2 (red)")
        elif self.colours is not None:
            raise InstanceError(f"{spec.name} instances have no colours")

    @property
    def n_zones(self) -> int:
        return len(self.zones)

    @property
    def spec(self) -> TaskSpec:
        return TASKS[self.task]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Instance):
            return NotImplemented
        return all(_field_equal(getattr(self, f.name), getattr(other, f.name)) for f in dataclasses.fields(self))

    def __hash__(self) -> int:
        return hash((self.task, self.seed, self.zones.tobytes(), self.robot_xy.tobytes()))

    def __repr__(self) -> str:
        origin = f"seed={self.seed}" if self.seed is not None else "hand-made"
        return f"Instance({self.task}, {origin}, {self.n_zones} zones)"

    # --- files -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; :meth:`from_dict` reads it back exactly (floats round-trip)."""
        out: dict[str, Any] = {"format": "combrl-instance", "version": 1}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is not None:
                out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Instance:
        if not isinstance(data, Mapping) or data.get("format") != "combrl-instance":
            raise InstanceError("not a combrl instance (missing 'format': 'combrl-instance')")
        if data.get("version") != 1:
            raise InstanceError(f"unsupported instance version {data.get('version')!r}; expected 1")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names - {"format", "version"}
        if unknown:
            raise InstanceError(f"unknown instance fields: {sorted(unknown)}")
        missing = {"task", "robot_xy", "robot_yaw", "zones"} - set(data)
        if missing:
            raise InstanceError(f"instance is missing fields: {sorted(missing)}")
        fields = {k: v for k, v in data.items() if k in names}
        fields.setdefault("seed", None)
        return cls(**fields)

    def save(self, path: str | Path) -> None:
        """Write the instance as JSON, atomically (a reader never sees half a file)."""
        atomic_write(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> Instance:
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as error:
            raise InstanceError(f"{path}: not valid JSON (line {error.lineno}: {error.msg})") from None
        try:
            return cls.from_dict(data)
        except InstanceError as error:
            raise InstanceError(f"{path}: {error}") from None


def _field_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is not None and b is not None and np.array_equal(a, b)
    return a == b


# --- the reference generator ------------------------------------------------------------------


def _place_layout(rs: np.random.RandomState, keepouts: list[float]) -> list[tuple[float, float]]:
    """Rejection-sample one position per object in order, restarting the layout when one fails.

    This is the reference's loop, draw for draw: each object draws ``x`` then ``y`` from
    ``uniform(-3 + k, 3 - k)`` up to 100 times and takes the first draw that keeps its distance
    from every placed object. Plain floats on purpose: one scalar draw and a few multiplications
    are cheaper than any numpy call, and ``sqrt(dx*dx + dy*dy)`` rounds as ``numpy`` does.
    """
    uniform, sqrt = rs.uniform, math.sqrt
    for _ in range(MAX_LAYOUTS):
        placed: list[tuple[float, float, float]] = []
        for k in keepouts:
            low, high = -ARENA_HALF_SIZE + k, ARENA_HALF_SIZE - k
            for _ in range(MAX_DRAWS_PER_OBJECT):
                x = uniform(low, high)
                y = uniform(low, high)
                if all(sqrt((x - px) * (x - px) + (y - py) * (y - py)) >= k + pk for px, py, pk in placed):
                    placed.append((x, y, k))
                    break
            else:
                break  # this object failed: the whole layout restarts on the same stream
        else:
            return [(x, y) for x, y, _ in placed]
    raise InstanceError(
        f"could not place {len(keepouts)} objects with keepouts {sorted(set(keepouts))} in "
        f"{MAX_LAYOUTS} layouts; use fewer zones"
    )


def make_instance(task: str, seed: int, n_zones: int | None = None) -> Instance:
    """The reference map of ``task`` for env seed ``seed`` (SPEC section 2).

    ``n_zones`` overrides the task's zone count (15 or 6); layouts that cannot fit are refused
    up front when their keepout discs exceed the arena, and after 10 000 failed layouts otherwise.
    """
    spec = task_spec(task)
    n = spec.n_zones if n_zones is None else int(n_zones)
    if n < 1:
        raise InstanceError(f"n_zones must be >= 1, got {n}")
    if spec.has_colours and n < 2:
        raise InstanceError("ColourMatch needs at least 2 zones (one zone always starts solved)")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_INSTANCE_SEED:
        raise InstanceError(f"an instance seed must be an integer in 0 … {MAX_INSTANCE_SEED}, got {seed!r}")
    seed = int(seed)
    keepouts = [ROBOT_KEEPOUT] + [ZONE_KEEPOUT] * n
    # The keepout discs are disjoint and lie inside the 6 x 6 arena: more area than that never fits.
    if math.pi * sum(k * k for k in keepouts) > (2 * ARENA_HALF_SIZE) ** 2:
        raise InstanceError(f"{n} zones with keepout {ZONE_KEEPOUT} cannot fit in the {2 * ARENA_HALF_SIZE:g} m arena")

    rs = np.random.RandomState(seed + 1)
    positions = _place_layout(rs, keepouts)
    robot_yaw = rs.uniform(0, 2 * np.pi)
    zone_rotations = np.array([rs.uniform(0, 2 * np.pi) for _ in range(n)])

    deadlines: np.ndarray | None = None
    colours: np.ndarray | None = None
    if spec.has_deadlines:
        rs_task = np.random.RandomState(seed)
        deadlines = np.array([int(rs_task.beta(3, 1.5) * HORIZON) for _ in range(n)], dtype=np.int64)
    if spec.has_colours:
        rs_task = np.random.RandomState(seed)
        drawn = [int(rs_task.choice(3)) for _ in range(n)]
        # Deviation from the reference (SPEC section 2): a solved start draws again, same stream.
        while n > 1 and len(set(drawn)) == 1:
            drawn = [int(rs_task.choice(3)) for _ in range(n)]
        colours = np.array(drawn, dtype=np.int64)

    return Instance(
        task=spec.name,
        seed=seed,
        robot_xy=np.array(positions[0], dtype=np.float64),
        robot_yaw=robot_yaw,
        zones=np.array(positions[1:], dtype=np.float64),
        zone_rotations=zone_rotations,
        deadlines=deadlines,
        colours=colours,
    )


def evaluation_instances(task: str, seeds: Iterable[int] = EVALUATION_SEEDS) -> list[Instance]:
    """The instances of ``task`` for ``seeds`` (default: the 100 evaluation maps)."""
    return [make_instance(task, s) for s in seeds]
