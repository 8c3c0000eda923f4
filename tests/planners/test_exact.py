"""The exact programmes against brute force over every order, on hundreds of small instances."""

import itertools

import numpy as np
import pytest

from combrl import envs
from combrl.envs import rules
from combrl.planners import ColourProblem, DeadlineTSPProblem, PlanError, SolverOptions, TSPProblem, TSPTWProblem, solve
from combrl.planners.exact import fewest_colour_changes, solve_tsptw_labels


def random_matrix(rng, n, symmetric):
    if symmetric:
        xy = rng.uniform(0, 10, size=(n, 2))
        return np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    m = rng.uniform(0, 10, size=(n, n))
    np.fill_diagonal(m, 0)
    return m


def path_cost(cost, nodes):
    return sum(cost[a, b] for a, b in zip(nodes[:-1], nodes[1:], strict=True))


def brute_tsp(cost, start, closed):
    others = [i for i in range(len(cost)) if i != start]
    return min(path_cost(cost, [start, *p] + ([start] if closed else [])) for p in itertools.permutations(others))


def brute_tsptw(p: TSPTWProblem):
    others = [i for i in range(p.n) if i != p.start]
    best = np.inf
    for order in itertools.permutations(others):
        t, here, travel, ok = p.ready[p.start], p.start, 0.0, True
        for node in list(order) + ([p.start] if p.closed else []):
            t = max(p.ready[node], t + p.travel[here, node])
            travel += p.travel[here, node]
            if t > p.due[node]:
                ok = False
                break
            here = node
        if ok:
            best = min(best, travel if p.objective == "travel" else t)
    return best


def brute_deadline(p: DeadlineTSPProblem):
    """(most visits, earliest last entry) over every order, played until a deadline ends it."""
    best = (0, 0.0)
    for order in itertools.permutations(range(1, p.n)):
        t, here, visited = 0.0, 0, set()
        for node in order:
            t += p.travel[here, node]
            unvisited = set(range(1, p.n)) - visited - {node}
            # Entering at t counts if t is within the node's own deadline and no other unvisited
            # deadline passed before t; one due exactly at t ends the episode after this entry.
            # No deadline check precedes the first step, so an entry by t = 1 always counts.
            late = t > p.deadlines[node] or any(p.deadlines[u] < t for u in unvisited)
            if late and t > 1:
                break
            visited.add(node)
            here = node
            score = (len(visited), -t)
            if score > (best[0], -best[1]):
                best = (len(visited), t)
            if any(p.deadlines[u] <= t for u in unvisited):
                break
    return best


@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize("closed", [True, False])
def test_held_karp_equals_brute_force(symmetric, closed):
    rng = np.random.default_rng(1 + 2 * symmetric + closed)
    for _ in range(120):
        n = int(rng.integers(1, 9))
        cost = random_matrix(rng, n, symmetric)
        start = int(rng.integers(0, n))
        plan = solve(TSPProblem(cost, start=start, closed=closed))
        assert plan.optimal and plan.method == "exact"
        assert sorted(plan.tour[:n] if closed else plan.tour) == list(range(n))
        assert plan.cost == pytest.approx(path_cost(cost, plan.tour), abs=1e-9)
        assert plan.cost == pytest.approx(brute_tsp(cost, start, closed), abs=1e-9)


@pytest.mark.parametrize("objective", ["makespan", "travel"])
@pytest.mark.parametrize("closed", [True, False])
def test_tsptw_equals_brute_force(objective, closed):
    rng = np.random.default_rng(10 + closed)
    feasible = 0
    for _ in range(150):
        n = int(rng.integers(2, 8))
        travel = random_matrix(rng, n, symmetric=bool(rng.integers(0, 2)))
        ready = rng.uniform(0, 30, n)
        due = ready + rng.uniform(5, 60, n)
        ready[0], due[0] = 0.0, 1e6
        problem = TSPTWProblem(travel, ready, due, closed=closed, objective=objective)
        expected = brute_tsptw(problem)
        if not np.isfinite(expected):
            with pytest.raises(PlanError, match="time window"):
                solve(problem)
            continue
        feasible += 1
        plan = solve(problem)
        assert plan.cost == pytest.approx(expected, abs=1e-9)
        for node, arrival in zip(plan.order, plan.arrivals, strict=True):
            assert problem.ready[node] <= arrival <= problem.due[node]
        if objective == "makespan":  # both exact programmes agree
            assert solve_tsptw_labels(problem).cost == pytest.approx(expected, abs=1e-9)
    assert feasible > 30


def test_deadline_programme_equals_brute_force():
    rng = np.random.default_rng(5)
    partial = 0
    for _ in range(200):
        n = int(rng.integers(2, 8))
        travel = np.round(random_matrix(rng, n, symmetric=True) * 10)
        deadlines = rng.integers(5, 250, size=n)
        problem = DeadlineTSPProblem(travel, deadlines)
        visits, last = brute_deadline(problem)
        plan = solve(problem)
        assert plan.visits == visits == len(plan.order)
        assert plan.cost == pytest.approx(last)
        partial += visits < n - 1
    assert partial > 20  # the deadlines really bite on a good share of instances


def test_colour_bfs_equals_hamming_distance():
    for colours in itertools.product(range(3), repeat=4):
        changes, path = fewest_colour_changes(colours)
        assert changes == rules.hamming_distance(np.array(colours)) == len(path)
        final = list(colours)
        for z in path:
            final[z] = (final[z] + 1) % 3
        assert len(set(final)) == 1


def brute_colour(problem, max_len=7):
    best = np.inf
    n = len(problem.colours)
    for length in range(0, max_len + 1):
        for seq in itertools.product(range(n), repeat=length):
            colours = list(problem.colours)
            t, here = 0.0, -1
            for z in seq:
                t += problem.cooldown if z == here else problem.travel[here + 1, z + 1]
                colours[z] = (colours[z] + 1) % 3
                here = z
            if len(set(colours)) == 1:
                best = min(best, t)
    return best


def test_colour_dijkstra_equals_brute_force():
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(2, 5))
        colours = rng.integers(0, 3, size=n)
        if len(set(colours.tolist())) == 1:
            continue
        travel = np.round(random_matrix(rng, n + 1, symmetric=True) * 10)
        problem = ColourProblem(travel, colours, cooldown=float(rng.choice([5, 150])))
        plan = solve(problem)
        assert plan.cost == pytest.approx(brute_colour(problem, max_len=2 * n))


def test_bad_problems_and_options():
    with pytest.raises(PlanError, match="square"):
        TSPProblem(np.zeros((2, 3)))
    with pytest.raises(PlanError, match="non-negative"):
        TSPProblem(-np.ones((2, 2)))
    with pytest.raises(PlanError, match="unknown method"):
        SolverOptions(method="magic")
    with pytest.raises(PlanError, match="up to 5 nodes"):
        solve(TSPProblem(np.ones((7, 7))), SolverOptions(max_exact_nodes=5))
    with pytest.raises(PlanError, match="before ready"):
        TSPTWProblem(np.zeros((2, 2)), [0, 5], [1, 4])


def test_exact_is_fast_on_the_task_sizes():
    import time

    inst = envs.make_instance("PointTSP", 1_000_003)
    from combrl.planners.robot.tasks import problem_for

    problem = problem_for(inst)
    solve(problem)  # builds the cached index tables
    start = time.perf_counter()
    plan = solve(problem)
    assert time.perf_counter() - start < 1.0  # generous for CI; the benchmark measures it
    assert len(plan.order) == 15


def test_deadline_tie_entry_counts_then_ends_the_episode():
    # Node 1 is entered at t = 5 while node 2's deadline 5 passes at that same step: the entry
    # counts, then the episode ends. One visit, not zero (a strict rule) and not two.
    travel = np.array([[0, 5, 10], [5, 0, 5], [10, 5, 0]], dtype=float)
    plan = solve(DeadlineTSPProblem(travel, [0, 50, 5]))
    assert plan.visits == 1 and plan.order == (1,) and plan.cost == 5


@pytest.mark.parametrize("objective", ["makespan", "travel"])
def test_tsptw_pruning_keeps_the_optimum_on_non_metric_tight_instances(objective):
    """Window tightening, precedence and reachability pruning against brute force, on travel
    matrices that break the triangle inequality and windows tight enough that the tests fire."""
    rng = np.random.default_rng(41)
    feasible = 0
    for trial in range(60):
        n = int(rng.integers(5, 10 if trial < 6 else 9))  # up to 8 customers
        travel = random_matrix(rng, n, symmetric=bool(trial % 2))
        order = 1 + rng.permutation(n - 1)  # windows around a random tour's arrivals, as Dumas et al.
        t, here, arrival = 0.0, 0, np.zeros(n)
        for node in order:
            t += travel[here, node]
            arrival[node], here = t, node
        half = rng.uniform(0.0, float(rng.choice([2.0, 8.0, 30.0])), n)
        ready, due = np.maximum(arrival - half, 0.0), arrival + half
        ready[0], due[0] = 0.0, 1e6
        problem = TSPTWProblem(travel, ready, due, closed=bool(trial % 3), objective=objective)
        expected = brute_tsptw(problem)
        assert np.isfinite(expected)  # the tour the windows were built around is feasible
        plan = solve_tsptw_labels(problem)
        assert plan.cost == pytest.approx(expected, abs=1e-9)
        feasible += 1
    assert feasible == 60


def test_tsptw_pruning_uses_shortest_paths_not_direct_travel():
    """The only feasible tour reaches node 3 through node 2: direct travel 1 -> 3 is 100, too late
    for node 3's window, but 1 -> 2 -> 3 takes 2. Pruning on direct travel would lose it."""
    travel = np.full((4, 4), 100.0)
    np.fill_diagonal(travel, 0.0)
    travel[0, 1] = travel[1, 2] = travel[2, 3] = travel[3, 0] = 1.0
    problem = TSPTWProblem(travel, np.zeros(4), np.array([1e6, 10.0, 10.0, 10.0]), closed=True, objective="travel")
    plan = solve_tsptw_labels(problem)
    assert plan.order == (1, 2, 3) and plan.cost == pytest.approx(4.0)


def test_tsptw_beyond_the_dp_limit_is_solved_exactly_and_a_state_explosion_is_refused():
    from combrl.planners.problems import random_tsptw

    problem = random_tsptw(40, 60, seed=3)  # 41 nodes: past max_exact_nodes (18)
    plan = solve(problem)
    assert plan.optimal and plan.method == "exact" and sorted(plan.order) == list(range(1, 41))
    for node, arrival in zip(plan.order, plan.arrivals, strict=True):
        assert problem.ready[node] <= arrival <= problem.due[node] + 1e-9
    ortools = solve(problem, SolverOptions(method="ortools", time_limit_s=2.0))
    assert plan.cost <= ortools.cost + 1e-6  # a heuristic never beats the proven optimum
    wide = TSPTWProblem(random_matrix(np.random.default_rng(0), 25, True), np.zeros(25), np.full(25, 1e9))
    with pytest.raises(PlanError, match="passed 10,000 labels.*method='ortools'"):
        solve(wide, SolverOptions(max_labels=10_000))
