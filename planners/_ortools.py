"""OR-Tools routing backends (``pywrapcp``) for the TSP, the TSP with time windows and TimedTSP.

**Integers.** OR-Tools only knows int64 arc costs and times: every value is multiplied by a scale
``s`` and rounded here, explicitly (a callback returning floats is silently read as 0 by current
OR-Tools). The plan's cost and arrival times are then recomputed in floats from the problem, so
the rounding never leaks into a ``Plan``'s numbers; it can only change which order is found.

The scale is chosen per problem from its own values (`_choose_scale`), never a fixed ×1000
(which turned weights of 1e-4 into all zeros, and coordinates of 4e15 into int64 overflow):

* *Grid data* — every value a multiple of some 10^-k (integers, or decimals as written in a
  file): the difference that matters is one grid unit, and only an exact scale (every scaled
  value an integer) proves the order, so a scale 10^j, j >= k, is used (the preferred
  ``SolverOptions.cost_scale``, 1000, where it is exact and fits). No exact scale fits: refused.
* *Float data* — anything else: a route of ``m`` arcs is off by less than ``m / (2 s)``, so two
  routes swap by less than ``m / s``. ``s`` is chosen so that ``m / s <= 1e-6 × L``, ``L`` a lower
  bound on any route's cost (the cheapest way into each node, or the smallest positive arc): the
  order OR-Tools sees is then within a factor 1 + 1e-6 of the true one. The preferred scale is
  kept where it already meets this; otherwise the next power of ten above the need.
* *Fit* — every scaled value must stay below 2^53 (float64 holds every integer below it, and the
  scaling is done in float64) — 2^48 for times, whose conservative rounding needs a tolerance of a
  few float ulps to stay below one unit — and the model's largest sum (a route, plus the node-skip
  penalties) below 2^60, leaving OR-Tools 8× of int64 for its own sums (guided local search adds
  penalties on top of arc costs). Checked before any model is built.
* No scale meets both: a PlanError says why (magnitude, or span of magnitudes) and suggests
  rescaling the input or ``method="exact"``. ``auto_scale=False`` uses ``cost_scale`` as given,
  refusing only overflow.

A plan is marked optimal only when OR-Tools proved it (``ROUTING_OPTIMAL``) on a model that is
exact for the input; a proof on a rounded model proves nothing about the true costs.

Rounding of *times* is conservative: travel times and ready times round up, due times and
deadlines round down. Any schedule feasible in integers is then feasible in floats too (the
integer time of each visit is never earlier than the float one), at the price of possibly
missing a schedule that is feasible only with less than about ``1 / s`` per arc to spare. Times
on the scale's grid (e.g. whole env steps) are scaled exactly. Due times and deadlines later than
any route can end are clipped to that bound first: the same constraints, no overflow.

An open path is modelled with a dummy end node (index ``n``) that every node reaches at zero
cost and zero travel time, so the route's end is simply "after the last real visit". The
diagonal of every matrix is zeroed: it is never an arc of a route.

**Search.** First solution ``PATH_CHEAPEST_ARC``, then guided local search, which never proves
optimality and would run to ``SolverOptions.time_limit_s`` even on 14 nodes. `_Watch` stops it
earlier: once the best objective has not improved for ``SolverOptions.stagnation_s`` (default
``max(1 s, n / 25 s)``: measured here on random Euclidean tours, 3 seeds each, guided local search
reaches its final tour within milliseconds up to 25 nodes, but improves again after plateaus of
up to 2 s at 50 nodes, 3 s at 100 and 5 s at 200), and at once on Ctrl-C. OR-Tools searches in
C++ and holds the GIL, so Python's SIGINT handler runs only when the search calls back into
Python; `_Watch` gives it a callback about every millisecond. An interrupted solve raises
``PlanInterrupted`` with the best plan so far (``Plan.interrupted``), or ``KeyboardInterrupt``
if it has none.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import math
import signal
import threading
import time

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from combrl.envs.rules import counted_entries

from .problems import (
    DeadlineTSPProblem,
    Plan,
    PlanError,
    PlanInterrupted,
    SolverOptions,
    TSPProblem,
    TSPTWProblem,
    path_cost,
)

__all__ = ["solve_deadline", "solve_tsp", "solve_tsptw"]

# Tolerance (in scaled units) for float noise before ceil/floor: 1.005 * 1000 is
# 1004.9999999999999, which must not round down to 1004 (nor 1.001 * 1000 round up).
_EPS = 1e-6
_PRECISION = 1e-6
"""Float data: rounding may move routes by at most this fraction of the cheapest route."""
_COST_MAX = 2.0**53
"""Largest scaled cost: float64 holds every integer up to 2^53, and the scaling is done in it."""
_TIME_MAX = 2.0**48
"""Largest scaled time: below it, 4 float ulps (the rounding tolerance) stay under 1/4 unit."""
_TOTAL_MAX = 2.0**60
"""Largest model sum (a route plus skip penalties): 8× headroom below int64 for OR-Tools' own."""
_GRID_EXPONENTS = range(-12, 13)
"""Decimal grids 10^-k tried for "grid data" (k = -12 … 12)."""


# --------------------------------------------------------------------------- scaling


@dataclasses.dataclass(frozen=True)
class _Scale:
    factor: float
    exact: bool
    """Every value scales to an integer (within float noise): the model is the input, exactly."""


def _exact_at(values: np.ndarray, scale: float) -> bool:
    """Whether every ``values * scale`` is an integer, to within float noise (4 ulps)."""
    x = values * scale
    if scale == 1.0:  # no product, no rounding: integral or not, exactly
        return bool(np.all(x == np.rint(x)))
    if x.size and float(np.abs(x).max()) > _TIME_MAX:
        return False  # 4 ulps would reach 1/4 unit: every value would look integral
    return bool(np.all(np.abs(x - np.rint(x)) <= 4 * np.spacing(np.abs(x))))


def _decimal_grid(values: np.ndarray) -> int | None:
    """The smallest j with every value a multiple of 10^-j, or None (float data)."""
    return next((j for j in _GRID_EXPONENTS if _exact_at(values, 10.0**j)), None)


def _choose_scale(
    values: np.ndarray,
    *,
    arcs: int,
    sum_per_unit: float,
    sum_constant: float,
    reference: float,
    value_cap: float,
    options: SolverOptions,
    what: str,
    peak: float = 0.0,
) -> _Scale:
    """The integer scale for one model (rules in the module docstring).

    ``values``: every non-negative quantity the model scales; ``arcs``: arcs per route (rounding
    error bound); the model's largest sum is ``sum_per_unit * s + sum_constant``; ``reference``: a
    lower bound on the cost of any route that costs anything (precision target); ``value_cap``:
    the largest scaled value allowed, for ``values`` and for ``peak`` (a quantity that must fit
    but need not be on the values' grid, e.g. a horizon summed in floats). ``what`` names the
    values in messages.
    """
    values = np.abs(np.asarray(values, dtype=np.float64).ravel())
    top = float(values.max()) if values.size else 0.0
    if top == 0.0:  # nothing but zeros: any scale is exact
        return _Scale(options.cost_scale, True)
    fit = value_cap / max(top, abs(peak))
    if sum_per_unit > 0:
        fit = min(fit, (_TOTAL_MAX - sum_constant) / sum_per_unit)
    limits = (
        f"keeping every scaled value below 2^{int(math.log2(value_cap))} and the model's sums "
        "below 2^60 (int64, with headroom)"
    )
    remedy = (
        "rescale the input (e.g. change its unit), or use method='exact' (our exact "
        f"programmes, up to {options.max_exact_nodes} nodes)"
    )
    if not options.auto_scale:
        s = options.cost_scale
        if s > fit:
            raise PlanError(
                f"cost_scale={s:g} is too large for these {what} (up to {top:.6g}): OR-Tools needs "
                f"{limits}, which allows a scale of at most {fit:.3g}; lower cost_scale, or leave "
                "auto_scale=True to have it chosen"
            )
        return _Scale(s, _exact_at(values, s))

    preferred = options.cost_scale
    grid = _decimal_grid(values)
    if grid is not None:
        if preferred <= fit and _exact_at(values, preferred):
            return _Scale(preferred, True)
        exact = [10.0**j for j in range(grid, 16) if 10.0**j <= fit and _exact_at(values, 10.0**j)]
        if not exact:
            raise PlanError(
                f"{what} are too large in magnitude for OR-Tools' integer arithmetic: they are "
                f"multiples of {10.0**-grid:g} up to {top:.6g}, so an exact integer model needs a "
                f"scale of at least {10.0**grid:g}, but {limits} allows at most {fit:.3g}; {remedy}"
            )
        above = [s for s in exact if s >= preferred]
        return _Scale(above[0] if above else exact[-1], True)

    positive = values[values > 0]
    reference = reference if reference > 0 else float(positive.min())
    need = arcs / (_PRECISION * reference)
    if need > fit:
        raise PlanError(
            f"{what} span too many orders of magnitude for OR-Tools' integer arithmetic "
            f"({float(positive.min()):.3g} … {top:.3g}): rounding every route to within "
            f"{_PRECISION:g} of the cheapest ({reference:.3g}) needs a scale of at least {need:.3g}, "
            f"but {limits} allows at most {fit:.3g}; {remedy}"
        )
    if need <= preferred <= fit:
        s = preferred
    elif preferred < need:
        s = 10.0 ** math.ceil(math.log10(need))
        s = s if s <= fit else need
    else:
        s = 10.0 ** math.floor(math.log10(fit))
        s = s if s >= need else fit
    return _Scale(s, _exact_at(values, s))


def _tolerance(x: np.ndarray) -> np.ndarray:
    return np.maximum(_EPS, 4 * np.spacing(np.abs(x)))


def _round_scaled(values, scale: float) -> np.ndarray:
    """Nearest-integer scaled costs (for objectives only; times use `_ceil_scaled`)."""
    return np.rint(np.asarray(values, dtype=np.float64) * scale).astype(np.int64)


def _ceil_scaled(values, scale: float) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64) * scale
    return np.ceil(x - _tolerance(x)).astype(np.int64)


def _floor_scaled(values, scale: float, lo: float, hi: float) -> np.ndarray:
    """Scaled and rounded down, clipped to [lo, hi] (scaled units) first: a deadline after any
    route's end (``hi``) constrains nothing, one before its start (``lo``) excludes the node
    either way, and clipping keeps huge ones from overflowing int64."""
    x = np.clip(np.asarray(values, dtype=np.float64) * scale, lo, hi)
    return np.floor(x + _tolerance(x)).astype(np.int64)


def _zero_diagonal(m: np.ndarray) -> np.ndarray:
    out = np.array(m, dtype=np.float64)
    np.fill_diagonal(out, 0.0)
    return out


def _off_diagonal(m: np.ndarray) -> np.ndarray:
    return m[~np.eye(len(m), dtype=bool)]


def _entry_bound(m: np.ndarray, entered) -> float:
    """A lower bound on any route entering every node of ``entered``: the cheapest way into each."""
    inward = np.where(np.eye(len(m), dtype=bool), np.inf, m).min(axis=0)
    return float(inward[list(entered)].sum()) if len(entered) else 0.0


def _reference(m: np.ndarray, bound: float) -> float:
    """The precision target's reference: any route that costs anything costs at least this."""
    positive = _off_diagonal(m)
    positive = positive[positive > 0]
    return max(bound, float(positive.min()) if positive.size else 0.0)


def _with_dummy_end(m: np.ndarray) -> np.ndarray:
    """Append a node reached from everywhere at 0 (and left at 0: never used)."""
    n = len(m)
    out = np.zeros((n + 1, n + 1), dtype=m.dtype)
    out[:n, :n] = m
    return out


# --------------------------------------------------------------------------- search


def _model(n: int, start: int, closed: bool):
    """Manager and routing model for one vehicle from ``start``; open paths end at node ``n``."""
    if closed:
        manager = pywrapcp.RoutingIndexManager(n, 1, start)
    else:
        manager = pywrapcp.RoutingIndexManager(n + 1, 1, [start], [n])
    return manager, pywrapcp.RoutingModel(manager)


_METAHEURISTICS = {
    "guided-local-search": routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH,
    "greedy-descent": routing_enums_pb2.LocalSearchMetaheuristic.GREEDY_DESCENT,
}


def _search_parameters(time_limit_s: float, search: str = "guided-local-search"):
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = _METAHEURISTICS[search]
    # Without an explicit limit guided local search runs forever. SolverOptions caps the limit
    # at 24 h, well inside the int64 milliseconds OR-Tools takes.
    params.time_limit.FromMilliseconds(max(1, int(round(time_limit_s * 1000))))
    # Invalid parameters make SolveWithParameters log to stderr and return None, which would
    # read as "infeasible": check them explicitly.
    error = pywrapcp.FindErrorInRoutingSearchParameters(params)
    if error:
        raise PlanError(f"invalid OR-Tools search parameters: {error}")
    return params


class _Interrupt:
    """Ctrl-C during one solve call: noted by our SIGINT handler, acted on once the search stops."""

    def __init__(self):
        self.requested = False
        self.previous = None

    def handler(self, signum, frame) -> None:
        self.requested = True

    def deliver(self, plan: Plan | None) -> Plan:
        """After an interrupted search: hand the interrupt on, with ``plan`` where there is one.

        Python's own handler (the usual case) becomes ``PlanInterrupted`` carrying ``plan``, or a
        bare ``KeyboardInterrupt`` without one. A handler of the caller's runs now, late; if it
        returns, so does ``plan``.
        """
        if self.previous is signal.default_int_handler:
            if plan is None:
                raise KeyboardInterrupt
            raise PlanInterrupted(plan)
        if callable(self.previous):
            self.previous(signal.SIGINT, None)
        if plan is None:
            raise KeyboardInterrupt
        return plan


@contextlib.contextmanager
def _catching_sigint():
    """Our SIGINT handler for the duration of a solve (main thread only: Python runs handlers
    there), so that Ctrl-C stops the search instead of being lost in OR-Tools' callback (an
    exception raised inside one is swallowed) or waiting for the time limit. SIG_IGN and SIG_DFL
    are left alone: the caller chose to ignore Ctrl-C, or to die of it."""
    state = _Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous in (signal.SIG_IGN, signal.SIG_DFL, None):
        yield state
        return
    state.previous = previous
    signal.signal(signal.SIGINT, state.handler)
    try:
        yield state
    finally:
        signal.signal(signal.SIGINT, previous)


class _Watch:
    """Stops one OR-Tools search on Ctrl-C or once its best objective has stalled.

    OR-Tools asks a custom search limit whether to stop about a million times a second; a Python
    function there made a 100-node search 22 % slower (CPU time, same 300 solutions). So the limit
    is a chain of C iterators (``next`` on it runs no Python) that calls `_decide` once per
    ``CHUNK`` questions, about every millisecond (9 % slower): Python's pending SIGINT handler runs
    there, and the clock is read there. Improvements are timed at each solution.
    """

    CHUNK = 1024

    def __init__(self, routing, stagnation_s: float, interrupt: _Interrupt):
        self.routing = routing
        self.stagnation_s = stagnation_s
        self.interrupt = interrupt
        self.best: int | None = None
        self.improved_at = time.monotonic()
        self.stop = False
        # Kept as attributes, alive for the whole search: whether OR-Tools' wrappers hold their
        # own references to the callables is not documented.
        self.on_solution = self._on_solution
        decisions = itertools.chain.from_iterable(map(self._decide, itertools.repeat(self.CHUNK)))
        self.ask = functools.partial(next, decisions)
        routing.AddAtSolutionCallback(self.on_solution)
        self.limit = routing.solver().CustomLimit(self.ask)
        routing.AddSearchMonitor(self.limit)

    def _on_solution(self) -> None:
        value = self.routing.CostVar().Value()
        if self.best is None or value < self.best:
            self.best, self.improved_at = value, time.monotonic()

    def _decide(self, k: int) -> tuple[bool, ...]:
        if not self.stop:
            if self.interrupt.requested:
                self.stop = True
            # Only once a solution exists: a first solution that takes long is no stall.
            elif self.best is not None and time.monotonic() - self.improved_at > self.stagnation_s:
                self.stop = True
        return (self.stop,) * k


def _stagnation_s(options: SolverOptions, n: int) -> float:
    """The stall that ends a search; the default grows with n (module docstring)."""
    return options.stagnation_s if options.stagnation_s is not None else max(1.0, n / 25)


def _solve(routing, options: SolverOptions, n: int, interrupt: _Interrupt, time_limit_s: float | None = None):
    """Run the search under `_Watch`; the best assignment, or None if none was found."""
    params = _search_parameters(options.time_limit_s if time_limit_s is None else time_limit_s, options.ortools_search)
    watch = _Watch(routing, _stagnation_s(options, n), interrupt)  # alive until the search ends
    solution = routing.SolveWithParameters(params)
    watch.stop = True  # the search is over; this model is not solved again
    return solution


def _route(manager, routing, solution, n: int) -> list[int]:
    """Real nodes visited by vehicle 0, start and (dummy or closing) end excluded."""
    order = []
    index = solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        node = manager.IndexToNode(index)
        if node < n:  # the dummy end is an end index, but be explicit
            order.append(node)
        index = solution.Value(routing.NextVar(index))
    return order


def _proved_optimal(routing) -> bool:
    return routing.status() == routing_enums_pb2.RoutingSearchStatus.ROUTING_OPTIMAL


# --------------------------------------------------------------------------- TSP


def tsp_scale(problem: TSPProblem, options: SolverOptions) -> _Scale:
    """The integer scale `solve_tsp` uses for ``problem`` (PlanError if none is safe)."""
    n, start = problem.n, problem.start
    cost = _zero_diagonal(problem.cost)
    arcs = n if problem.closed else n - 1
    off = _off_diagonal(cost)
    entered = [i for i in range(n) if problem.closed or i != start]
    return _choose_scale(
        off,
        arcs=arcs,
        sum_per_unit=arcs * float(off.max(initial=0.0)),  # no route costs more
        sum_constant=0.0,
        reference=_reference(cost, _entry_bound(cost, entered)),
        value_cap=_COST_MAX,
        options=options,
        what="arc costs",
    )


def solve_tsp(problem: TSPProblem, options: SolverOptions) -> Plan:
    """Shortest open path from ``problem.start`` through all nodes (or closed tour)."""
    t0 = time.perf_counter()
    n, start = problem.n, problem.start
    if n <= 2:  # a single candidate order: nothing to search
        order = [i for i in range(n) if i != start]
        return _tsp_plan(problem, order, True, t0)
    scale = tsp_scale(problem, options)  # refused before any model is built
    cost = _zero_diagonal(problem.cost)
    with _catching_sigint() as interrupt:
        manager, routing = _model(n, start, problem.closed)
        matrix = _round_scaled(cost if problem.closed else _with_dummy_end(cost), scale.factor)
        # A matrix transit is evaluated in C++ (no Python callback per arc); it is
        # indexed by node, the manager maps routing indices to nodes.
        routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(matrix.tolist()))
        solution = _solve(routing, options, n, interrupt)
    if interrupt.requested:
        plan = (
            None
            if solution is None
            else _tsp_plan(problem, _route(manager, routing, solution, n), False, t0, interrupted=True)
        )
        return interrupt.deliver(plan)
    if solution is None:  # cannot happen for a complete graph; guard anyway
        raise PlanError(f"OR-Tools found no tour (status {routing.status()})")
    optimal = _proved_optimal(routing) and scale.exact
    return _tsp_plan(problem, _route(manager, routing, solution, n), optimal, t0)


def _tsp_plan(problem: TSPProblem, order, optimal: bool, t0: float, interrupted: bool = False) -> Plan:
    return Plan(
        order=tuple(order),
        cost=path_cost(problem.cost, problem.start, order, problem.closed),
        objective="length",
        optimal=optimal,
        method="ortools",
        runtime_s=time.perf_counter() - t0,
        start=problem.start,
        closed=problem.closed,
        interrupted=interrupted,
    )


# --------------------------------------------------------------------------- TSPTW


def tsptw_schedule(problem: TSPTWProblem, order) -> tuple[list[float], float | None]:
    """Float service start times of ``order`` (earliest, waiting when early), and the return
    time for a closed tour (None for an open path). The start is left at ``ready[start]``."""
    t = float(problem.ready[problem.start])
    prev, arrivals = problem.start, []
    for j in order:
        t = max(float(problem.ready[j]), t + float(problem.travel[prev, j]))
        arrivals.append(t)
        prev = j
    back = t + float(problem.travel[prev, problem.start]) if problem.closed else None
    return arrivals, back


def _latest(ready: np.ndarray, travel: np.ndarray) -> float:
    """No service (or return) can start later: the latest ready time, then every node left once,
    each by its longest arc. Holds for float and for integer (scaled, rounded) data alike."""
    return float(ready.max()) + float(travel.max(axis=1).sum())


def tsptw_scale(problem: TSPTWProblem, options: SolverOptions) -> _Scale:
    """The integer scale `solve_tsptw` uses for ``problem`` (PlanError if none is safe)."""
    n = problem.n
    travel = _zero_diagonal(problem.travel)
    latest = _latest(problem.ready, travel)
    due = problem.due[problem.due < latest]  # later ones are clipped to `latest`: not scaled
    values = np.concatenate([_off_diagonal(travel), problem.ready, due])
    # The largest sum: the objective's bound plus n - 1 skip penalties of 10 * bound + 1 each.
    bound = float(travel.sum()) if problem.objective == "travel" else latest
    entered = [i for i in range(n) if problem.closed or i != problem.start]
    return _choose_scale(
        values,
        arcs=n if problem.closed else n - 1,
        sum_per_unit=bound * (1 + 10 * (n - 1)),
        # Rounding adds under 1 unit per summed value ((n + 1)^2 arcs at most), plus the "+ 1"s.
        sum_constant=(n + 1) ** 2 * (1 + 10 * (n - 1)) + n,
        reference=_reference(travel, _entry_bound(travel, entered)),
        value_cap=_TIME_MAX,
        options=options,
        what="travel and window times",
        peak=latest,
    )


def solve_tsptw(problem: TSPTWProblem, options: SolverOptions) -> Plan:
    """TSP with time windows; waiting is allowed, each service starts in ``[ready, due]``.

    The vehicle leaves ``start`` at ``ready[start]`` (leaving later is the same as waiting at
    the first node). A closed tour must be back by ``due[start]``, the usual benchmark rule (the
    depot's window is the planning horizon). Raises PlanError if no feasible tour is found.
    """
    t0 = time.perf_counter()
    n, start = problem.n, problem.start
    scale = tsptw_scale(problem, options)  # refused before any model is built
    s = scale.factor
    travel = _zero_diagonal(problem.travel)
    travel_int = _ceil_scaled(travel if problem.closed else _with_dummy_end(travel), s)
    ready = _ceil_scaled(problem.ready, s)
    latest = int(ready.max()) + int(travel_int.max(axis=1).sum())  # `_latest` in integers
    # Clipped to [just before the earliest time, the latest]: due times outside it are as
    # infeasible, or as unconstraining, as they were.
    due = _floor_scaled(problem.due, s, lo=float(ready.min()) - 1.0, hi=float(latest))
    horizon = int(max(due.max(), ready.max()))

    with _catching_sigint() as interrupt:
        manager, routing = _model(n, start, problem.closed)
        time_cb = routing.RegisterTransitMatrix(travel_int.tolist())
        # Slack = waiting, allowed up to the horizon; the start is pinned below, not at zero.
        routing.AddDimension(time_cb, horizon, horizon, False, "time")
        time_dim = routing.GetDimensionOrDie("time")
        for node in range(n):
            if node == start:
                continue
            lo, hi = int(ready[node]), int(due[node])
            if lo > hi:  # a window narrower than 1 / scale cannot be hit in integers
                raise PlanError(f"no feasible tour: node {node}'s window is empty after scaling")
            time_dim.CumulVar(manager.NodeToIndex(node)).SetRange(lo, hi)
        time_dim.CumulVar(routing.Start(0)).SetValue(int(ready[start]))
        if problem.closed:
            time_dim.CumulVar(routing.End(0)).SetRange(int(ready[start]), int(due[start]))
        else:
            time_dim.CumulVar(routing.End(0)).SetRange(0, horizon)

        if problem.objective == "travel":
            arc_costs = _round_scaled(travel if problem.closed else _with_dummy_end(travel), s)
            routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(arc_costs.tolist()))
            bound = int(np.sum(arc_costs))  # no route costs more
        else:
            # The start is pinned, so the span (end - start) is the makespan up to a constant.
            time_dim.SetSpanCostCoefficientForAllVehicles(1)
            bound = horizon
        # With windows, PATH_CHEAPEST_ARC alone often finds no complete first route (from about 20
        # nodes with moderately tight windows it fails outright). So every node is made optional
        # with a penalty above any route's objective: the first solution may skip nodes, local
        # search then inserts them, and a route that still skips one means "nothing feasible found".
        for node in range(n):
            if node != start:
                routing.AddDisjunction([manager.NodeToIndex(node)], 10 * bound + 1)
        solution = _solve(routing, options, n, interrupt)

    order = [] if solution is None else _route(manager, routing, solution, n)
    complete = len(order) == n - 1
    if interrupt.requested:
        plan = _tsptw_plan(problem, order, False, t0, interrupted=True) if complete else None
        return interrupt.deliver(plan)
    if not complete:
        raise PlanError(
            f"no feasible tour found by OR-Tools within {options.time_limit_s} s: "
            f"{n - 1 - len(order)} of {n - 1} nodes left out (status {routing.status()})"
        )
    return _tsptw_plan(problem, order, n <= 2 or (_proved_optimal(routing) and scale.exact), t0)


def _tsptw_plan(problem: TSPTWProblem, order, optimal: bool, t0: float, interrupted: bool = False) -> Plan:
    start = problem.start
    arrivals, back = tsptw_schedule(problem, order)
    # Conservative rounding guarantees float feasibility; check it, a silent violation
    # would be far worse than an error.
    tol = 1e-9 * max(1.0, float(np.abs(problem.due).max()))
    late = [j for j, t in zip(order, arrivals, strict=True) if t > problem.due[j] + tol]
    if late or (back is not None and back > problem.due[start] + tol):
        raise PlanError(f"OR-Tools' tour misses windows in floats at nodes {late}")
    if problem.objective == "travel":
        cost = path_cost(problem.travel, start, order, problem.closed)
    elif back is not None:  # a closed tour: its return time
        cost = back
    else:
        cost = arrivals[-1] if arrivals else float(problem.ready[start])
    return Plan(
        order=tuple(order),
        cost=float(cost),
        objective=problem.objective,
        optimal=optimal,
        method="ortools",
        runtime_s=time.perf_counter() - t0,
        start=start,
        closed=problem.closed,
        arrivals=tuple(arrivals),
        interrupted=interrupted,
    )


# --------------------------------------------------------------------------- TimedTSP


def deadline_prefix(problem: DeadlineTSPProblem, order) -> tuple[list[int], list[float]]:
    """The part of ``order`` the episode really plays, and its entry times.

    From node 0 at t = 0, without waiting; which entries count is ``envs.rules.counted_entries``,
    the nodes ``order`` leaves out staying unvisited throughout. The first entry that does not
    count ends the plan.
    """
    order = [int(j) for j in order]
    times = np.cumsum(problem.travel[[0, *order[:-1]], order]) if order else np.zeros(0)
    left_out = np.setdiff1d(np.arange(1, problem.n), order)
    unlisted = problem.deadlines[left_out].min() if len(left_out) else np.inf
    kept = counted_entries(times, problem.deadlines[order], unlisted)
    return order[:kept], times[:kept].tolist()


def deadline_scale(problem: DeadlineTSPProblem, options: SolverOptions) -> _Scale:
    """The integer scale `solve_deadline` uses for ``problem`` (PlanError if none is safe)."""
    n = problem.n
    travel = _zero_diagonal(problem.travel)
    total = float(travel.sum())  # no route is longer than all arcs together
    deadlines = problem.deadlines[1:]
    # Deadlines outside [0, total] are clipped (or end the model at once): not scaled.
    relevant = deadlines[(deadlines >= 0) & (deadlines <= total)]
    # The largest sum: the route (at most h, all arcs together) plus n - 1 skips at up to
    # 100 × (10 h + 1) each; h exceeds total × s by under 1 per ceiling, (n + 1)^2 of them.
    per_h = 1 + 1000 * (n - 1)
    return _choose_scale(
        np.concatenate([_off_diagonal(travel), relevant]),
        arcs=max(1, n - 1),
        sum_per_unit=total * per_h,
        sum_constant=(n + 1) ** 2 * per_h + 100 * (n - 1),
        # Any plan that enters a node takes at least the shortest first leg.
        reference=_reference(travel, float(travel[0, 1:].min()) if n > 1 else 0.0),
        value_cap=_TIME_MAX,
        options=options,
        what="travel times and deadlines",
        peak=total,
    )


def _deadline_route(
    problem: DeadlineTSPProblem, options: SolverOptions, s: float, cutoff, time_limit_s, interrupt: _Interrupt
):
    """One OR-Tools model for TimedTSP: nodes with a deadline below ``cutoff`` are mandatory,
    the others optional, and the last entry must come by ``cutoff`` (None: no cutoff). Returns
    the visit order, or None if OR-Tools finds no feasible route."""
    n = problem.n
    manager, routing = _model(n, 0, closed=False)
    travel = _ceil_scaled(_with_dummy_end(_zero_diagonal(problem.travel)), s)
    horizon = int(travel.sum())  # no route is longer than all arcs together
    deadline = _floor_scaled(problem.deadlines, s, lo=-1.0, hi=float(horizon))
    cb = routing.RegisterTransitMatrix(travel.tolist())
    # Without waiting, the route's end time is its total travel: arc cost = last entry time.
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    routing.AddDimension(cb, 0, horizon, True, "time")
    time_dim = routing.GetDimensionOrDie("time")
    if cutoff is not None:
        time_dim.CumulVar(routing.End(0)).SetMax(int(_floor_scaled(cutoff, s, lo=-1.0, hi=float(horizon))))
    # Skipping a node costs more than any route's travel: one more visit beats any saving.
    penalty = 10 * horizon + 1
    for node in range(1, n):
        index = manager.NodeToIndex(node)
        if deadline[node] < 0:
            return None  # cannot be entered, and it ends the episode at once
        time_dim.CumulVar(index).SetMax(int(deadline[node]))
        # Nodes below the cutoff are "mandatory" only through a far larger penalty: as hard
        # constraints they make PATH_CHEAPEST_ARC fail to find any first route on most
        # models beyond ~15 nodes. A route that still skips one is cut short by the replay.
        mandatory = cutoff is not None and problem.deadlines[node] < cutoff
        routing.AddDisjunction([index], 100 * penalty if mandatory else penalty)
    solution = _solve(routing, options, n, interrupt, time_limit_s)
    return None if solution is None else _route(manager, routing, solution, n)


def solve_deadline(problem: DeadlineTSPProblem, options: SolverOptions) -> Plan:
    """TimedTSP: enter as many of nodes 1 … n-1 as possible before deadlines end the episode,
    then as early as possible (minimise the last entry's time).

    A plan that skips some nodes must end by the earliest deadline D among them (else the
    episode ends first), and must visit every node whose deadline is below D. This is not a
    routing constraint OR-Tools' local search handles well (adding one node can need adding
    another at the same time), so each candidate D is solved as its own plain model: nodes with
    deadline < D as good as mandatory (100 times the penalty), the others optional, route end
    <= D, every entry by its own deadline. D runs over the distinct deadlines plus "no cutoff" (every node optional, own
    deadlines only), which gets half the time limit; the cutoffs share the other half. Each
    route is replayed under the exact episode rules (`deadline_prefix`), which also cuts short
    a route that skips a node it should not have, and the best replay wins.
    """
    t0 = time.perf_counter()
    n = problem.n
    best: tuple[list[int], list[float]] = ([], [])
    found = False
    if n > 1:
        s = deadline_scale(problem, options).factor  # refused before any model is built
        cutoffs = sorted({float(d) for d in problem.deadlines[1:]}, reverse=True)
        # Half the time goes to the uncut model (all nodes, own deadlines only): it finds the
        # plans that enter every node, which need the longest search; the cutoffs share the rest.
        half = options.time_limit_s / 2
        shares = [half] + [half / len(cutoffs)] * len(cutoffs)
        with _catching_sigint() as interrupt:
            for cutoff, share in zip([None, *cutoffs], shares, strict=True):
                route = _deadline_route(problem, options, s, cutoff, share, interrupt)
                if route is not None:
                    found = True
                    order, arrivals = deadline_prefix(problem, route)
                    if _better(order, arrivals, *best):
                        best = (order, arrivals)
                if interrupt.requested:
                    break
                if len(best[0]) == n - 1 and cutoff is None:
                    break  # every node entered: no cutoff can do better (its routes are a subset)
        if interrupt.requested:
            return interrupt.deliver(_deadline_plan(best, t0, interrupted=True) if found else None)
    return _deadline_plan(best, t0)


def _deadline_plan(best: tuple[list[int], list[float]], t0: float, interrupted: bool = False) -> Plan:
    order, arrivals = best
    return Plan(
        order=tuple(order),
        cost=arrivals[-1] if arrivals else 0.0,
        objective="last_entry",
        optimal=False,
        method="ortools",
        runtime_s=time.perf_counter() - t0,
        start=0,
        closed=False,
        arrivals=tuple(arrivals),
        visits=len(order),
        interrupted=interrupted,
    )


def _better(order, arrivals, best_order, best_arrivals) -> bool:
    """More visits, then an earlier last entry."""
    if len(order) != len(best_order):
        return len(order) > len(best_order)
    return bool(arrivals) and arrivals[-1] < best_arrivals[-1]
