"""Planning problems and their results, as validated data (PyVRP style: problem in, Plan out).

Nodes are integers 0 … n-1 of a cost or travel-time matrix. Problems built from an env instance
use node 0 for the robot's start and node i + 1 for zone i; ``Plan.order`` then lists nodes, and
``Plan.zone_order`` the zone indices.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Literal

import numpy as np

__all__ = [
    "PlanInterrupted",
    "ColourProblem",
    "DeadlineTSPProblem",
    "Plan",
    "PlanError",
    "SolverOptions",
    "TSPProblem",
    "TSPTWProblem",
    "random_tsptw",
]


class PlanError(ValueError):
    """A problem or a solver option is invalid, or no feasible plan exists."""


class PlanInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a search early; ``plan`` is the best plan it had (``plan.interrupted``).

    A ``KeyboardInterrupt``, not a return value: a caller that solves many problems in a loop
    stops at Ctrl-C as it always did, and only a caller that wants the partial result (the CLI's
    ``plan`` command) catches this and reads ``plan``.
    """

    def __init__(self, plan: Plan):
        super().__init__(f"interrupted; the best plan found so far costs {plan.cost:g} ({plan.objective})")
        self.plan = plan


def _matrix(values, name: str) -> np.ndarray:
    m = np.array(values, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 1:
        raise PlanError(f"{name} must be a square [n, n] matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise PlanError(f"{name} must be finite and non-negative")
    m.setflags(write=False)
    return m


def _vector(values, n: int, name: str, dtype=np.float64) -> np.ndarray:
    v = np.array(values, dtype=dtype)
    if v.shape != (n,):
        raise PlanError(f"{name} must have shape ({n},), got {v.shape}")
    if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
        raise PlanError(f"{name} must be finite")
    v.setflags(write=False)
    return v


def path_cost(cost: np.ndarray, start: int, order, closed: bool) -> float:
    """Sum of ``cost`` along start → order (→ start, for a closed tour), in floats."""
    nodes = [start, *order] + ([start] if closed else [])
    return float(sum(cost[a, b] for a, b in zip(nodes[:-1], nodes[1:], strict=True)))


def _check_start(start: int, n: int) -> int:
    if not 0 <= int(start) < n:
        raise PlanError(f"start node {start} is not in 0 … {n - 1}")
    return int(start)


@dataclasses.dataclass(frozen=True, eq=False)
class TSPProblem:
    """Visit every node once, from ``start``; ``closed`` returns to it (a tour), else an open path."""

    cost: np.ndarray
    """[n, n] non-negative arc costs (need not be symmetric)."""
    start: int = 0
    closed: bool = False
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "cost", _matrix(self.cost, "cost"))
        object.__setattr__(self, "start", _check_start(self.start, self.n))

    @property
    def n(self) -> int:
        return len(self.cost)


@dataclasses.dataclass(frozen=True, eq=False)
class TSPTWProblem:
    """TSP with time windows: service at node j starts in [ready_j, due_j]; early arrivals wait.

    ``objective`` is ``"makespan"`` (time the last node is served, or the return time of a closed
    tour) or ``"travel"`` (sum of travel times, waiting not counted: the usual benchmark objective).
    """

    travel: np.ndarray
    """[n, n] travel times."""
    ready: np.ndarray
    due: np.ndarray
    start: int = 0
    closed: bool = False
    objective: Literal["makespan", "travel"] = "makespan"
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "travel", _matrix(self.travel, "travel"))
        n = self.n
        object.__setattr__(self, "ready", _vector(self.ready, n, "ready"))
        object.__setattr__(self, "due", _vector(self.due, n, "due"))
        object.__setattr__(self, "start", _check_start(self.start, n))
        if np.any(self.due < self.ready):
            bad = int(np.flatnonzero(self.due < self.ready)[0])
            raise PlanError(f"node {bad} has due {self.due[bad]} before ready {self.ready[bad]}")
        if self.objective not in ("makespan", "travel"):
            raise PlanError(f"objective must be 'makespan' or 'travel', got {self.objective!r}")

    @property
    def n(self) -> int:
        return len(self.travel)


@dataclasses.dataclass(frozen=True, eq=False)
class DeadlineTSPProblem:
    """TimedTSP's problem: from node 0, enter nodes 1 … n-1 before the first unvisited deadline.

    A visit order is played until an unvisited node's deadline passes (deadline <= t ends it; a
    node entered exactly at its deadline counts). Objective: most nodes entered, then the earliest
    time the last of them is entered.
    """

    travel: np.ndarray
    """[n, n] travel times in env steps; node 0 is the start."""
    deadlines: np.ndarray
    """[n] deadlines in steps (node 0's is ignored)."""
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "travel", _matrix(self.travel, "travel"))
        object.__setattr__(self, "deadlines", _vector(self.deadlines, self.n, "deadlines"))

    @property
    def n(self) -> int:
        return len(self.travel)


@dataclasses.dataclass(frozen=True, eq=False)
class ColourProblem:
    """ColourMatch's problem: enter zones (each entry advances its colour) until all match.

    Node 0 is the start, node i + 1 zone i. Re-entering the zone just entered takes at least
    ``cooldown`` steps (it must cool down); the fastest plan minimises the time of the last entry.
    """

    travel: np.ndarray
    """[N + 1, N + 1] travel times in steps between the start and the zones."""
    colours: np.ndarray
    """[N] initial colours in {0, 1, 2}."""
    cooldown: float
    """Steps a zone ignores the robot after its colour changed (ColourMatch's ``envs.rules.COOLDOWN_STEPS``)."""
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "travel", _matrix(self.travel, "travel"))
        object.__setattr__(self, "colours", _vector(self.colours, self.n - 1, "colours", np.int64))
        if np.any((self.colours < 0) | (self.colours > 2)):
            raise PlanError("colours must be in {0, 1, 2}")
        if not (np.isfinite(self.cooldown) and self.cooldown >= 0):
            raise PlanError(f"cooldown must be a finite number of steps >= 0, got {self.cooldown!r}")

    @property
    def n(self) -> int:
        return len(self.travel)


@dataclasses.dataclass(frozen=True)
class Plan:
    """A planner's result. Validates itself: the order is a sequence of distinct nodes other than
    the start (a ColourMatch plan, ``revisits=True``, may enter a zone again), one arrival time per
    visit, a finite cost, a runtime >= 0, and an interrupted search is never optimal."""

    order: tuple[int, ...]
    """Nodes in visiting order, the start excluded (and the return of a closed tour excluded)."""
    cost: float
    """The objective's value: tour cost, predicted steps, or -(nodes entered) ... see ``objective``."""
    objective: str
    """What ``cost`` measures, e.g. ``"length"``, ``"makespan"``, ``"travel"``, ``"last_entry"``."""
    optimal: bool
    """Proven optimal by the method (exact DP, or a solver that proved it)."""
    method: str
    runtime_s: float
    start: int = 0
    closed: bool = False
    arrivals: tuple[float, ...] | None = None
    """Predicted time of each visit in ``order`` (time problems only)."""
    visits: int | None = None
    """DeadlineTSP: how many nodes the plan enters before a deadline ends it."""
    interrupted: bool = False
    """The search was stopped by Ctrl-C (SIGINT): the best plan found by then, never optimal."""
    revisits: bool = False
    """The order may repeat nodes: ColourMatch plans enter a zone again to change its colour again."""

    def __post_init__(self):
        object.__setattr__(self, "order", tuple(int(i) for i in self.order))
        if any(i < 0 for i in self.order) or self.start in self.order:
            raise PlanError(f"a plan's order must name non-negative nodes other than the start {self.start}")
        if not self.revisits and len(set(self.order)) != len(self.order):
            raise PlanError(f"the plan visits a node twice: {list(self.order)} (only revisits=True plans may)")
        if self.interrupted and self.optimal:
            raise PlanError("an interrupted search proves nothing: its plan cannot be optimal")
        if self.arrivals is not None:
            object.__setattr__(self, "arrivals", tuple(float(a) for a in self.arrivals))
            if len(self.arrivals) != len(self.order):
                raise PlanError("a plan needs one arrival time per visit")
        if self.runtime_s < 0 or not np.isfinite(self.cost):
            raise PlanError("a plan's cost must be finite and its runtime >= 0")

    @property
    def tour(self) -> tuple[int, ...]:
        """The full node sequence, start first (and last, for a closed tour)."""
        return (self.start, *self.order) + ((self.start,) if self.closed else ())

    @property
    def zone_order(self) -> tuple[int, ...]:
        """For instance problems (node 0 = start): zone indices in visiting order."""
        return tuple(i - 1 for i in self.order)

    def to_dict(self) -> dict:
        return {
            "tour": list(self.tour),
            "order": list(self.order),
            "cost": self.cost,
            "objective": self.objective,
            "optimal": self.optimal,
            "method": self.method,
            "runtime_s": self.runtime_s,
            "arrivals": None if self.arrivals is None else list(self.arrivals),
            "visits": self.visits,
            "interrupted": self.interrupted,
        }


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """How to solve: which backend, and its limits."""

    method: Literal["exact", "ortools", "python-tsp", "python-tsp-heuristic"] = "exact"
    """``exact``: our dynamic programmes; ``ortools``: OR-Tools routing; ``python-tsp``: its exact
    DP; ``python-tsp-heuristic``: its local search."""
    time_limit_s: float = 2.0
    """Wall-clock limit for OR-Tools and the heuristics (the exact DP always finishes); finite, in
    (0, 24 h]."""
    max_exact_nodes: int = 18
    """The exact DP refuses larger problems (memory grows as 2^n · n). The TSPTW label-setting
    programme is bounded by ``max_labels`` instead: time windows, not n, limit its states."""
    max_labels: int = 3_000_000
    """The TSPTW label-setting programme stops with an error (naming OR-Tools) once it holds this
    many labels (about 150 bytes each) rather than exhaust memory."""
    seed: int = 0
    """Seed for randomised heuristics."""
    cost_scale: float = 1000.0
    """OR-Tools takes integer costs and times: they are multiplied by a scale and rounded. This is
    the preferred scale; with ``auto_scale`` it is kept only where it is exact or precise enough for
    the data and fits int64, and replaced by one chosen from the data otherwise (see
    ``planners._ortools``). With ``auto_scale=False`` it is used as given, and a problem it would
    overflow is refused."""
    auto_scale: bool = True
    """Choose OR-Tools' integer scale from the data (the default); False: use ``cost_scale`` as is."""
    ortools_search: Literal["guided-local-search", "greedy-descent"] = "guided-local-search"
    """OR-Tools' search after its first solution (PATH_CHEAPEST_ARC): guided local search until the
    time limit or a stall (the default), or greedy descent to the first local optimum, which ends
    by itself in milliseconds (the paper's reference code: OR-Tools' default search)."""
    stagnation_s: float | None = None
    """OR-Tools stops early once its best objective has not improved for this many seconds (it
    never runs past ``time_limit_s``). None: ``max(1 s, n / 25 s)`` for ``n`` nodes, the measured
    plateau length of guided local search (see ``planners._ortools``); ``math.inf``: always use
    the whole time limit."""

    MAX_TIME_LIMIT_S: ClassVar[float] = 24 * 3600.0
    """The longest ``time_limit_s`` accepted (24 h): a larger value is a typo (milliseconds for
    seconds) far more often than a real budget, and OR-Tools' limit is int64 milliseconds."""

    @staticmethod
    def _positive(value, name: str, upper: float, hint: str) -> float:
        """``value`` as a float in (0, ``upper``] (``upper`` may be inf), or a PlanError with ``hint``."""
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = float("nan")
        if isinstance(value, bool) or not 0 < number <= upper:
            raise PlanError(f"{name} must be {hint}, got {value!r}")
        return number

    def __post_init__(self):
        if self.method not in ("exact", "ortools", "python-tsp", "python-tsp-heuristic"):
            raise PlanError(
                f"unknown method {self.method!r}; choose exact, ortools, python-tsp or python-tsp-heuristic"
            )
        if self.ortools_search not in ("guided-local-search", "greedy-descent"):
            raise PlanError(
                f"unknown ortools_search {self.ortools_search!r}; choose guided-local-search or greedy-descent"
            )
        limit = self.MAX_TIME_LIMIT_S
        hint = (
            f"a finite number of seconds in (0, {limit:g}], i.e. at most {limit / 3600:g} h "
            "(e.g. time_limit_s=5; seconds, not milliseconds)"
        )
        object.__setattr__(self, "time_limit_s", self._positive(self.time_limit_s, "time_limit_s", limit, hint))
        if self.stagnation_s is not None:
            hint = "None (the default), a number of seconds > 0, or math.inf to always use time_limit_s"
            stall = self._positive(self.stagnation_s, "stagnation_s", float("inf"), hint)
            object.__setattr__(self, "stagnation_s", stall)
        if self.max_exact_nodes < 1 or self.max_exact_nodes > 24:
            raise PlanError("max_exact_nodes must be in 1 … 24")
        scale = self._positive(self.cost_scale, "cost_scale", float("inf"), "a finite number > 0, e.g. 1000")
        if scale == float("inf"):
            raise PlanError(f"cost_scale must be a finite number > 0, e.g. 1000, got {self.cost_scale!r}")
        object.__setattr__(self, "cost_scale", scale)
        if not isinstance(self.auto_scale, bool):
            raise PlanError(f"auto_scale must be True or False, got {self.auto_scale!r}")


def random_tsptw(customers: int, width: float, seed: int = 0) -> TSPTWProblem:
    """A TSPTW instance built the way Dumas et al. (1995) built their benchmark: a depot and
    ``customers`` points uniform in a 50 × 50 square (travel = Euclidean distance), a random tour
    through them, and around each customer's arrival time on that tour a window of width uniform
    in [0, ``width``]; the depot's window is the whole horizon. That tour meets every window, so
    the instance is feasible. A closed tour from node 0, objective ``"travel"``."""
    if customers < 1 or not width >= 0:
        raise PlanError(f"need customers >= 1 and width >= 0, got {customers} and {width}")
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 50.0, size=(customers + 1, 2))
    travel = np.linalg.norm(points[:, None] - points[None], axis=-1)
    tour = 1 + rng.permutation(customers)
    arrival = np.zeros(customers + 1)
    t, here = 0.0, 0
    for node in tour:
        t += travel[here, node]
        arrival[node], here = t, node
    half = rng.uniform(0.0, width, size=customers + 1) / 2
    ready = np.maximum(arrival - half, 0.0)
    due = arrival + half
    ready[0], due[0] = 0.0, t + travel[here, 0] + 10.0 * max(width, 1.0)
    return TSPTWProblem(
        travel, ready, due, closed=True, objective="travel", name=f"random-n{customers}w{width:g}-s{seed}"
    )
