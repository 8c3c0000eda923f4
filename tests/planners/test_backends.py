"""OR-Tools and python-tsp backends against brute force written here, on small random instances.

The brute forces enumerate permutations with ``itertools`` and share no code with the planners.
OR-Tools runs a time-limited heuristic, so it must never beat brute force and must match it on
almost every small instance; python-tsp's exact DP must match it on every instance.
"""

from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from combrl.planners import _ortools, _pythontsp
from combrl.planners.problems import (
    DeadlineTSPProblem,
    PlanError,
    SolverOptions,
    TSPProblem,
    TSPTWProblem,
)

# Short limits: guided local search always runs to its limit, and n <= 8 needs milliseconds.
ORTOOLS = SolverOptions(method="ortools", time_limit_s=0.1)
TOL = 1e-9


# --------------------------------------------------------------------------- instances


def euclidean(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.uniform(0.0, 100.0, size=(n, 2))
    return np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)


def asymmetric(rng: np.random.Generator, n: int) -> np.ndarray:
    m = rng.uniform(1.0, 100.0, size=(n, n))
    np.fill_diagonal(m, 0.0)
    return m


def random_tsp(rng: np.random.Generator) -> TSPProblem:
    n = int(rng.integers(1, 9))
    cost = euclidean(rng, n) if rng.random() < 0.5 else asymmetric(rng, n)
    if rng.random() < 0.5:
        cost = cost / 100.0  # costs below 1: lost entirely if not scaled before rounding
    return TSPProblem(cost, start=int(rng.integers(n)), closed=bool(rng.random() < 0.5))


# --------------------------------------------------------------------------- brute forces


def tour_length(cost, start, order, closed) -> float:
    seq = [start, *order] + ([start] if closed else [])
    return float(sum(cost[seq[k], seq[k + 1]] for k in range(len(seq) - 1)))


def brute_tsp(p: TSPProblem) -> float:
    others = [i for i in range(p.n) if i != p.start]
    tours = itertools.permutations(others)
    return min(tour_length(p.cost, p.start, perm, p.closed) for perm in tours)


def tw_value(p: TSPTWProblem, order):
    """Objective of ``order`` with waiting, or None if it misses a window.

    The vehicle leaves at ready[start]; a closed tour must be back by due[start]."""
    clock = p.ready[p.start]
    at = p.start
    for j in order:
        clock = max(p.ready[j], clock + p.travel[at, j])
        if clock > p.due[j]:
            return None
        at = j
    if p.closed:
        clock = clock + p.travel[at, p.start]
        if clock > p.due[p.start]:
            return None
    if p.objective == "travel":
        return tour_length(p.travel, p.start, order, p.closed)
    return float(clock)


def brute_tsptw(p: TSPTWProblem):
    others = [i for i in range(p.n) if i != p.start]
    values = [v for perm in itertools.permutations(others) if (v := tw_value(p, perm)) is not None]
    return min(values) if values else None


def played(p: DeadlineTSPProblem, order):
    """How the episode plays ``order``: (entries that count, their times).

    Written as the episode runs: at each entry, the episode is still alive if the node is
    entered by its own deadline and every other node not entered yet has a deadline of at
    least now (a deadline equal to now ends it only after this entry), or if the entry falls
    on the first step (t <= 1), which no deadline check precedes."""
    entered: list[int] = []
    times: list[float] = []
    now, here = 0.0, 0
    for j in order:
        now = now + p.travel[here, j]
        pending = [k for k in range(1, p.n) if k != j and k not in entered]
        alive = now <= 1 or (now <= p.deadlines[j] and all(now <= p.deadlines[k] for k in pending))
        if not alive:
            break
        entered.append(j)
        times.append(float(now))
        here = j
    return entered, times


def brute_deadline(p: DeadlineTSPProblem):
    """Best (visits, last entry time) over all orders. Every valid order is a prefix of some
    full permutation, and playing a permutation keeps its longest valid prefix, so full
    permutations suffice."""
    best = (0, 0.0)
    for perm in itertools.permutations(range(1, p.n)):
        entered, times = played(p, perm)
        key = (len(entered), times[-1] if times else 0.0)
        if key[0] > best[0] or (key[0] == best[0] and key[1] < best[1]):
            best = key
    return best


# --------------------------------------------------------------------------- TSP


def check_tsp_plan(p: TSPProblem, plan, method: str):
    assert sorted(plan.order) == sorted(i for i in range(p.n) if i != p.start)
    assert plan.start == p.start and plan.closed == p.closed and plan.method == method
    assert plan.objective == "length"
    assert plan.cost == pytest.approx(tour_length(p.cost, p.start, plan.order, p.closed), abs=1e-9)


def test_brute_force_helpers_on_a_known_instance():
    # Four corners of a unit square, start at a corner: open path 3, closed tour 4.
    xy = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    cost = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    assert brute_tsp(TSPProblem(cost, closed=False)) == pytest.approx(3.0)
    assert brute_tsp(TSPProblem(cost, closed=True)) == pytest.approx(4.0)


def test_ortools_tsp_matches_brute_force():
    rng = np.random.default_rng(1234)
    equal, total = 0, 30
    for _ in range(total):
        p = random_tsp(rng)
        plan = _ortools.solve_tsp(p, ORTOOLS)
        check_tsp_plan(p, plan, "ortools")
        best = brute_tsp(p)
        assert plan.cost >= best - TOL, "OR-Tools beat brute force: a brute force or cost bug"
        # Integer costs (x1000, rounded) can reorder tours within n * 0.5e-3 of each other.
        equal += plan.cost <= best + p.n * 0.5 / ORTOOLS.cost_scale
        assert plan.runtime_s >= 0
    assert equal >= 0.95 * total, f"OR-Tools optimal on only {equal}/{total}"


def test_ortools_tsp_costs_are_not_truncated_to_zero():
    # Costs below 1 would all become 0 without scaling (and so would a float callback): the
    # solver would then return any order. Only one open path is cheap, and it is not in index
    # order, so a solver that sees no costs is unlikely to stumble on it.
    path = [0, 3, 1, 5, 2, 4]
    cost = np.full((6, 6), 0.4)
    for a, b in zip(path, path[1:], strict=False):
        cost[a, b] = 0.01
    plan = _ortools.solve_tsp(TSPProblem(cost), ORTOOLS)
    assert plan.order == (3, 1, 5, 2, 4)
    assert plan.cost == pytest.approx(0.05)


@pytest.mark.parametrize("start, closed", [(0, False), (3, False), (2, True)])
def test_ortools_tsp_respects_start_and_closure(start, closed):
    p = TSPProblem(asymmetric(np.random.default_rng(start), 7), start=start, closed=closed)
    plan = _ortools.solve_tsp(p, ORTOOLS)
    assert plan.tour[0] == start
    assert (plan.tour[-1] == start) == closed
    assert len(plan.tour) == 7 + closed


def test_pythontsp_exact_matches_brute_force():
    rng = np.random.default_rng(99)
    for _ in range(200):
        p = random_tsp(rng)
        plan = _pythontsp.solve_tsp(p, SolverOptions(method="python-tsp"), heuristic=False)
        check_tsp_plan(p, plan, "python-tsp")
        assert plan.optimal
        assert plan.cost == pytest.approx(brute_tsp(p), abs=1e-9)


def test_pythontsp_heuristic_valid_and_seeded():
    rng = np.random.default_rng(7)
    opts = SolverOptions(method="python-tsp-heuristic", time_limit_s=0.5, seed=3)
    outside = random.getstate()
    for _ in range(40):
        p = random_tsp(rng)
        plan = _pythontsp.solve_tsp(p, opts, heuristic=True)
        check_tsp_plan(p, plan, "python-tsp-heuristic")
        assert plan.cost >= brute_tsp(p) - TOL
        assert not plan.optimal or p.n <= 2
        # Same seed, same answer.
        assert _pythontsp.solve_tsp(p, opts, heuristic=True).order == plan.order
    # Seeding is local to the call: the caller's global random state is untouched.
    assert random.getstate() == outside


# --------------------------------------------------------------------------- TSPTW


def random_tsptw(rng: np.random.Generator, objective: str, closed: bool) -> TSPTWProblem:
    """Integer travel times and windows (so scaling is exact). Two thirds of the instances get
    windows around the times of a random route, so they are feasible; the others get narrow
    windows at random times and are often infeasible."""
    n = int(rng.integers(2, 8))
    if rng.random() < 0.5:
        travel = np.rint(euclidean(rng, n) / 5.0)
    else:
        travel = np.rint(asymmetric(rng, n) / 5.0)
    start = int(rng.integers(n))
    if rng.random() < 2 / 3:
        route = [start] + list(rng.permutation([i for i in range(n) if i != start]))
        t, times = 0.0, np.zeros(n)
        for a, b in zip(route, route[1:], strict=False):
            t += travel[a, b] + float(rng.integers(0, 4))
            times[b] = t
        ready = np.maximum(0.0, times - rng.integers(0, 26, size=n))
        due = times + rng.integers(0, 26, size=n)
    else:
        ready = rng.integers(0, 15 * n, size=n).astype(float)
        due = ready + rng.integers(0, 15, size=n)
    ready[start] = 0.0
    due[start] = 10_000.0 if closed else float(due[start])
    return TSPTWProblem(travel, ready, due, start=start, closed=closed, objective=objective)


@pytest.mark.parametrize("objective", ["makespan", "travel"])
@pytest.mark.parametrize("closed", [False, True])
def test_ortools_tsptw_against_brute_force(objective, closed):
    rng = np.random.default_rng(17 + 2 * closed + (objective == "travel"))
    feasible = equal = infeasible = 0
    for _ in range(20):
        p = random_tsptw(rng, objective, closed)
        best = brute_tsptw(p)
        if best is None:
            infeasible += 1
            with pytest.raises(PlanError):
                _ortools.solve_tsptw(p, ORTOOLS)
            continue
        feasible += 1
        plan = _ortools.solve_tsptw(p, ORTOOLS)
        assert sorted(plan.order) == sorted(i for i in range(p.n) if i != p.start)
        assert plan.objective == objective and plan.method == "ortools"
        # Feasible, with the arrivals the plan claims.
        value = tw_value(p, plan.order)
        assert value is not None, "OR-Tools returned a tour that misses a window"
        assert plan.cost == pytest.approx(value, abs=1e-9)
        for j, t in zip(plan.order, plan.arrivals, strict=True):
            assert p.ready[j] - TOL <= t <= p.due[j] + TOL
        assert plan.cost >= best - TOL
        equal += plan.cost <= best + TOL
    assert feasible >= 10 and infeasible >= 1, (feasible, infeasible)  # the generator mixes both
    assert equal >= 0.95 * feasible, f"OR-Tools optimal on only {equal}/{feasible}"


def test_ortools_tsptw_waits_for_ready_times():
    # 0 -> 1 takes 1 but node 1 opens at 10; 1 -> 2 takes 1: service at 10 and 11. The other
    # order serves 2 at 5 and 1 at 5 + 8 = 13.
    travel = np.array([[0, 1, 5], [1, 0, 1], [5, 8, 0]], dtype=float)
    p = TSPTWProblem(travel, ready=[0, 10, 0], due=[100, 20, 20])
    plan = _ortools.solve_tsptw(p, ORTOOLS)
    assert plan.order == (1, 2)
    assert plan.arrivals == (10.0, 11.0)
    assert plan.cost == 11.0


@pytest.mark.parametrize("objective", ["makespan", "travel"])
def test_ortools_tsptw_finds_a_feasible_route_on_25_nodes(objective):
    # Windows of +-80 around a random route's times: feasible by construction, but too tight
    # for a greedy first route (PATH_CHEAPEST_ARC alone finds none here).
    rng = np.random.default_rng(1)
    n = 25
    travel = np.rint(euclidean(rng, n))
    route = [0, *rng.permutation(np.arange(1, n))]
    times = np.zeros(n)
    for a, b in zip(route, route[1:], strict=False):
        times[b] = times[a] + travel[a, b] + rng.integers(0, 10)
    ready = np.maximum(0.0, times - rng.integers(0, 80, n))
    due = times + rng.integers(0, 80, n)
    p = TSPTWProblem(travel, ready, due, objective=objective)
    plan = _ortools.solve_tsptw(p, SolverOptions(method="ortools", time_limit_s=0.5))
    assert sorted(plan.order) == list(range(1, n))
    assert tw_value(p, plan.order) == pytest.approx(plan.cost)
    # No worse than the route the windows were built around (on its own objective).
    assert plan.cost <= tw_value(p, route[1:]) + TOL


def test_ortools_tsptw_infeasible_raises():
    # Node 1 closes at 2 but is at least 10 away, directly or through node 2.
    travel = np.array([[0, 10, 1], [10, 0, 10], [1, 10, 0]], dtype=float)
    with pytest.raises(PlanError, match="no feasible"):
        _ortools.solve_tsptw(TSPTWProblem(travel, ready=[0, 0, 0], due=[100, 2, 100]), ORTOOLS)
    # Closed: every node reachable, but the return to the start is too late.
    with pytest.raises(PlanError, match="no feasible"):
        _ortools.solve_tsptw(TSPTWProblem(travel, ready=[0, 0, 0], due=[15, 100, 100], closed=True), ORTOOLS)
    # The same closed tour is fine when the start stays open long enough (1 + 10 + 10 = 21).
    plan = _ortools.solve_tsptw(TSPTWProblem(travel, ready=[0, 0, 0], due=[21, 100, 100], closed=True), ORTOOLS)
    assert plan.cost == 21.0


# --------------------------------------------------------------------------- TimedTSP


def random_deadline(rng: np.random.Generator) -> DeadlineTSPProblem:
    n = int(rng.integers(1, 9))
    travel = euclidean(rng, n) if rng.random() < 0.5 else asymmetric(rng, n) / 2
    # Deadlines from "tight" to "loose": some nodes must be skipped, some end the episode.
    deadlines = rng.uniform(20.0, 45.0 * n, size=n)
    return DeadlineTSPProblem(travel, deadlines)


def test_played_semantics_by_hand():
    travel = np.array([[0, 5, 5], [5, 0, 5], [5, 5, 0]], dtype=float)
    # Enter 1 at 5 (its deadline: counts), then 2 at 10 > 9: only one visit.
    assert played(DeadlineTSPProblem(travel, [0, 5, 9]), [1, 2]) == ([1], [5.0])
    # Node 2 unvisited with deadline 4 < 5 ends the episode before node 1 is entered.
    assert played(DeadlineTSPProblem(travel, [0, 50, 4]), [1, 2]) == ([], [])
    # A deadline equal to the entry time of another node ends it only after that entry.
    assert played(DeadlineTSPProblem(travel, [0, 50, 5]), [1, 2]) == ([1], [5.0])
    assert brute_deadline(DeadlineTSPProblem(travel, [0, 50, 5])) == (2, 10.0)


def test_deadline_prefix_matches_episode_rules():
    # Integer travel and deadlines make ties (entry exactly at a deadline) common.
    rng = np.random.default_rng(31)
    for _ in range(300):
        n = int(rng.integers(1, 8))
        travel = rng.integers(0, 6, size=(n, n)).astype(float)
        p = DeadlineTSPProblem(travel, rng.integers(0, 4 * n, size=n).astype(float))
        order = list(rng.permutation(np.arange(1, n)))
        assert _ortools.deadline_prefix(p, order) == played(p, order)


def test_ortools_deadline_against_brute_force():
    rng = np.random.default_rng(2024)
    total = same_visits = same_time = 0
    for _ in range(30):
        p = random_deadline(rng)
        plan = _ortools.solve_deadline(p, ORTOOLS)
        best_visits, best_time = brute_deadline(p)
        # The plan is exactly what the episode would play, nothing truncated.
        entered, times = played(p, plan.order)
        assert list(plan.order) == entered, "plan contains entries the episode never reaches"
        assert plan.arrivals == pytest.approx(times)
        assert plan.visits == len(plan.order)
        assert plan.cost == pytest.approx(times[-1] if times else 0.0)
        assert plan.objective == "last_entry" and plan.method == "ortools"
        assert plan.visits <= best_visits
        if plan.visits == best_visits:
            same_visits += 1
            assert plan.cost >= best_time - TOL
            same_time += plan.cost <= best_time + p.n * 1e-3
        total += 1
    assert same_visits >= 0.9 * total, f"best visit count on only {same_visits}/{total}"
    assert same_time >= 0.9 * total, f"best last entry on only {same_time}/{total}"


def test_ortools_deadline_skipped_node_caps_the_route():
    # Node 3 is out of reach (deadline 1, 50 away). Skipping it ends the episode at t = 1, so
    # nothing can be entered even though nodes 1 and 2 are close and have loose deadlines.
    travel = np.array([[0, 2, 4, 50], [2, 0, 2, 50], [4, 2, 0, 50], [50, 50, 50, 0]], dtype=float)
    plan = _ortools.solve_deadline(DeadlineTSPProblem(travel, [0, 100, 100, 1]), ORTOOLS)
    assert plan.order == () and plan.visits == 0 and plan.cost == 0.0
    # With node 3's deadline at 4, entering 1 at 2 and 2 at 4 is allowed; 3 is then missed.
    plan = _ortools.solve_deadline(DeadlineTSPProblem(travel, [0, 100, 100, 4]), ORTOOLS)
    assert plan.order == (1, 2) and plan.arrivals == (2.0, 4.0) and plan.cost == 4.0


def test_ortools_deadline_beats_truncating_a_plain_route():
    # Nodes 1, 2 (deadline 2) lie 2 from the start, 10 from each other and from nodes 3, 4, 5;
    # 3, 4, 5 (loose deadlines) lie 1 from the start, from each other, and from 1, 2 when
    # coming from them (asymmetric). At most one of 1, 2 can be entered, and the other ends the
    # episode at t = 2. Planning against each node's own deadline only gives 1 -> 3 -> 4 -> 5
    # (four entries), of which only the first is played; the best plans enter two of 3, 4, 5
    # by t = 2.
    travel = np.ones((6, 6))
    np.fill_diagonal(travel, 0.0)
    travel[0, 1:3] = travel[1:3, 0] = 2.0
    travel[1, 2] = travel[2, 1] = 10.0
    travel[3:, 1:3] = 10.0
    p = DeadlineTSPProblem(travel, [0, 2, 2, 100, 100, 100])
    assert brute_deadline(p) == (2, 2.0)
    plan = _ortools.solve_deadline(p, ORTOOLS)
    assert plan.visits == 2 and plan.cost == 2.0
    assert set(plan.order) <= {3, 4, 5}
    assert played(p, plan.order) == (list(plan.order), [1.0, 2.0])


def test_ortools_deadline_orders_by_deadlines_when_it_must():
    # On a line: start at 0, node 1 at +10 (deadline 10), nodes 2, 3 at -1, -2 (deadline 100).
    # The shortest route 2 -> 3 -> 1 reaches node 1 at 14, too late; going to node 1 first
    # enters all three (at 10, 21, 22).
    x = np.array([0.0, 10.0, -1.0, -2.0])
    p = DeadlineTSPProblem(np.abs(x[:, None] - x[None, :]), [0, 10, 100, 100])
    assert brute_deadline(p) == (3, 22.0)
    plan = _ortools.solve_deadline(p, ORTOOLS)
    assert plan.order == (1, 2, 3) and plan.arrivals == (10.0, 21.0, 22.0) and plan.visits == 3
