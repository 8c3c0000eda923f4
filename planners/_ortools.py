"""OR-Tools routing backends (``pywrapcp``) for the TSP, the TSP with time windows and TimedTSP.

OR-Tools only knows integer arc costs and integer times: every value is multiplied by
``SolverOptions.cost_scale`` and rounded here, explicitly (a callback returning floats is
silently read as 0 by current OR-Tools). The plan's cost and arrival times are then recomputed
in floats from the problem, so the rounding never leaks into a ``Plan``.

Rounding of *times* is conservative: travel times and ready times round up, due times and
deadlines round down. Any schedule feasible in integers is then feasible in floats too (the
integer time of each visit is never earlier than the float one), at the price of possibly
missing a schedule that is feasible only with less than about ``1 / cost_scale`` per arc to
spare. Times given on a ``1 / cost_scale`` grid (e.g. whole env steps) are scaled exactly.

An open path is modelled with a dummy end node (index ``n``) that every node reaches at zero
cost and zero travel time, so the route's end is simply "after the last real visit".

Search: first solution ``PATH_CHEAPEST_ARC``, then guided local search for
``SolverOptions.time_limit_s`` (it always runs to the limit, even on tiny problems). Guided
local search never proves optimality: OR-Tools reports ``ROUTING_SUCCESS`` when the time runs
out; ``ROUTING_OPTIMAL`` only appears when the objective meets a trivial bound (e.g. all costs
0). Plans are marked optimal only where the status says so or where a single order exists.
"""

from __future__ import annotations

import time

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from envs.rules import counted_entries

from .problems import DeadlineTSPProblem, Plan, PlanError, SolverOptions, TSPProblem, TSPTWProblem, path_cost

__all__ = ["solve_deadline", "solve_tsp", "solve_tsptw"]

# Tolerance (in scaled units) for float noise before ceil/floor: 1.005 * 1000 is
# 1004.9999999999999, which must not round down to 1004 (nor 1.001 * 1000 round up).
_EPS = 1e-6


# --------------------------------------------------------------------------- helpers


def _round_matrix(m: np.ndarray, scale: float) -> list[list[int]]:
    """Nearest-integer scaled costs (for objectives only; times use `_ceil`)."""
    return np.rint(m * scale).astype(np.int64).tolist()


def _ceil(x, scale: float):
    return np.ceil(np.asarray(x, dtype=np.float64) * scale - _EPS).astype(np.int64)


def _floor(x, scale: float):
    return np.floor(np.asarray(x, dtype=np.float64) * scale + _EPS).astype(np.int64)


def _with_dummy_end(m: np.ndarray) -> np.ndarray:
    """Append a node reached from everywhere at 0 (and left at 0: never used)."""
    n = len(m)
    out = np.zeros((n + 1, n + 1), dtype=m.dtype)
    out[:n, :n] = m
    return out


def _model(n: int, start: int, closed: bool):
    """Manager and routing model for one vehicle from ``start``; open paths end at node ``n``."""
    if closed:
        manager = pywrapcp.RoutingIndexManager(n, 1, start)
    else:
        manager = pywrapcp.RoutingIndexManager(n + 1, 1, [start], [n])
    return manager, pywrapcp.RoutingModel(manager)


def _search_parameters(options: SolverOptions, time_limit_s: float | None = None):
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    # Without an explicit limit guided local search runs forever.
    limit = options.time_limit_s if time_limit_s is None else time_limit_s
    params.time_limit.FromMilliseconds(max(1, int(round(limit * 1000))))
    # Invalid parameters make SolveWithParameters log to stderr and return None, which would
    # read as "infeasible": check them explicitly.
    error = pywrapcp.FindErrorInRoutingSearchParameters(params)
    if error:
        raise PlanError(f"invalid OR-Tools search parameters: {error}")
    return params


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


def solve_tsp(problem: TSPProblem, options: SolverOptions) -> Plan:
    """Shortest open path from ``problem.start`` through all nodes (or closed tour)."""
    t0 = time.perf_counter()
    n, start = problem.n, problem.start
    if n <= 2:  # a single candidate order: nothing to search
        order = [i for i in range(n) if i != start]
        optimal = True
    else:
        manager, routing = _model(n, start, problem.closed)
        cost = problem.cost if problem.closed else _with_dummy_end(problem.cost)
        # A matrix transit is evaluated in C++ (no Python callback per arc); it is
        # indexed by node, the manager maps routing indices to nodes.
        arc = routing.RegisterTransitMatrix(_round_matrix(cost, options.cost_scale))
        routing.SetArcCostEvaluatorOfAllVehicles(arc)
        solution = routing.SolveWithParameters(_search_parameters(options))
        if solution is None:  # cannot happen for a complete graph; guard anyway
            raise PlanError(f"OR-Tools found no tour (status {routing.status()})")
        order = _route(manager, routing, solution, n)
        optimal = _proved_optimal(routing)
    return Plan(
        order=tuple(order),
        cost=path_cost(problem.cost, start, order, problem.closed),
        objective="length",
        optimal=optimal,
        method="ortools",
        runtime_s=time.perf_counter() - t0,
        start=start,
        closed=problem.closed,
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


def solve_tsptw(problem: TSPTWProblem, options: SolverOptions) -> Plan:
    """TSP with time windows; waiting is allowed, each service starts in ``[ready, due]``.

    The vehicle leaves ``start`` at ``ready[start]`` (leaving later is the same as waiting at
    the first node). A closed tour must be back by ``due[start]``, the usual benchmark rule (the
    depot's window is the planning horizon). Raises PlanError if no feasible tour is found.
    """
    t0 = time.perf_counter()
    n, start, s = problem.n, problem.start, options.cost_scale
    travel = problem.travel if problem.closed else _with_dummy_end(problem.travel)
    ready, due = _ceil(problem.ready, s), _floor(problem.due, s)
    horizon = int(max(due.max(), ready.max()))

    manager, routing = _model(n, start, problem.closed)
    time_cb = routing.RegisterTransitMatrix(_ceil(travel, s).tolist())
    # Slack = waiting, allowed up to the horizon; the start is pinned below, not at zero.
    routing.AddDimension(time_cb, horizon, horizon, False, "time")
    time_dim = routing.GetDimensionOrDie("time")
    for node in range(n):
        if node == start:
            continue
        lo, hi = int(ready[node]), int(due[node])
        if lo > hi:  # a window narrower than 1 / cost_scale cannot be hit in integers
            raise PlanError(f"no feasible tour: node {node}'s window is empty after scaling")
        time_dim.CumulVar(manager.NodeToIndex(node)).SetRange(lo, hi)
    time_dim.CumulVar(routing.Start(0)).SetValue(int(ready[start]))
    if problem.closed:
        time_dim.CumulVar(routing.End(0)).SetRange(int(ready[start]), int(due[start]))
    else:
        time_dim.CumulVar(routing.End(0)).SetRange(0, horizon)

    if problem.objective == "travel":
        arc_costs = _round_matrix(travel, s)
        routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(arc_costs))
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

    solution = routing.SolveWithParameters(_search_parameters(options))
    order = [] if solution is None else _route(manager, routing, solution, n)
    if len(order) != n - 1:
        raise PlanError(
            f"no feasible tour found by OR-Tools within {options.time_limit_s} s: "
            f"{n - 1 - len(order)} of {n - 1} nodes left out (status {routing.status()})"
        )
    arrivals, back = tsptw_schedule(problem, order)
    # Conservative rounding guarantees float feasibility; check it, a silent violation
    # would be far worse than an error.
    tol = 1e-9 * max(1.0, float(np.abs(problem.due).max()))
    late = [j for j, t in zip(order, arrivals) if t > problem.due[j] + tol]
    if late or (back is not None and back > problem.due[start] + tol):
        raise PlanError(f"OR-Tools' tour misses windows in floats at nodes {late}")

    if problem.objective == "travel":
        cost = path_cost(problem.travel, start, order, problem.closed)
    elif problem.closed:
        cost = back
    else:
        cost = arrivals[-1] if arrivals else float(problem.ready[start])
    return Plan(
        order=tuple(order),
        cost=float(cost),
        objective=problem.objective,
        optimal=n <= 2 or _proved_optimal(routing),
        method="ortools",
        runtime_s=time.perf_counter() - t0,
        start=start,
        closed=problem.closed,
        arrivals=tuple(arrivals),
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


def _deadline_route(problem: DeadlineTSPProblem, options: SolverOptions, cutoff, time_limit_s):
    """One OR-Tools model for TimedTSP: nodes with a deadline below ``cutoff`` are mandatory,
    the others optional, and the last entry must come by ``cutoff`` (None: no cutoff). Returns
    the visit order, or None if OR-Tools finds no feasible route."""
    n, s = problem.n, options.cost_scale
    manager, routing = _model(n, 0, closed=False)
    travel = _ceil(_with_dummy_end(problem.travel), s)
    deadline = _floor(problem.deadlines, s)
    horizon = int(travel.sum())  # no route is longer than all arcs together
    cb = routing.RegisterTransitMatrix(travel.tolist())
    # Without waiting, the route's end time is its total travel: arc cost = last entry time.
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    routing.AddDimension(cb, 0, horizon, True, "time")
    time_dim = routing.GetDimensionOrDie("time")
    if cutoff is not None:
        time_dim.CumulVar(routing.End(0)).SetMax(int(_floor(cutoff, s)))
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
    solution = routing.SolveWithParameters(_search_parameters(options, time_limit_s))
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
    if n > 1:
        cutoffs = sorted({float(d) for d in problem.deadlines[1:]}, reverse=True)
        # Half the time goes to the uncut model (all nodes, own deadlines only): it finds the
        # plans that enter every node, which need the longest search; the cutoffs share the rest.
        half = options.time_limit_s / 2
        shares = [half] + [half / len(cutoffs)] * len(cutoffs)
        for cutoff, share in zip([None, *cutoffs], shares):
            route = _deadline_route(problem, options, cutoff, share)
            if route is None:
                continue
            order, arrivals = deadline_prefix(problem, route)
            if _better(order, arrivals, *best):
                best = (order, arrivals)
            if len(best[0]) == n - 1 and cutoff is None:
                break  # every node entered: no cutoff can do better (its routes are a subset)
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
    )


def _better(order, arrivals, best_order, best_arrivals) -> bool:
    """More visits, then an earlier last entry."""
    if len(order) != len(best_order):
        return len(order) > len(best_order)
    return bool(arrivals) and arrivals[-1] < best_arrivals[-1]
