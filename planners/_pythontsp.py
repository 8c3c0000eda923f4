"""python-tsp backends: its exact dynamic programme and its local search.

python-tsp solves closed tours that start at index 0 of the matrix it is given. The matrix is
therefore permuted so that ``problem.start`` comes first; an open path is a closed tour whose
arcs back into the start are free (their column set to 0). Costs are recomputed from the
problem's own matrix, not taken from python-tsp.
"""

from __future__ import annotations

import random
import time

import numpy as np
from python_tsp.exact import solve_tsp_dynamic_programming
from python_tsp.heuristics import solve_tsp_local_search

from .problems import Plan, PlanError, SolverOptions, TSPProblem, path_cost

__all__ = ["PYTHON_TSP_MAX_NODES", "check_exact_size", "solve_tsp"]

PYTHON_TSP_MAX_NODES = 16
"""The most nodes python-tsp's exact DP is given, below ``SolverOptions.max_exact_nodes``.

Its DP memoises every (node, remaining set) in Python objects, so memory and time double with
each node. Measured here (one process per n, random Euclidean closed tours, python-tsp 0.5.0):

    n      10     11     12     13     14     15     16     17
    time   0.01   0.03   0.08   0.26   0.57   2.3    4.6    11 s
    RSS    +2     +4     +9     +21    +47    +103   +224   +483 MB

against 0.07 s / +71 MB at n = 16 for our Held–Karp (``planners.exact``). 16 nodes (the tasks'
TSPs: the start and 15 zones) keeps one call within a few seconds and a quarter of a GiB; the
24 nodes that ``max_exact_nodes`` allows would take ~60 GiB and most of an hour (extrapolated),
and att48 (48 nodes) never ends."""


def check_exact_size(n: int, options: SolverOptions) -> None:
    """Refuse problems too large for python-tsp's DP, naming the backend that can solve them.

    The same guard as the exact backend (``options.max_exact_nodes``), capped lower at
    :data:`PYTHON_TSP_MAX_NODES` because this DP needs far more memory per state than ours.
    """
    limit = min(options.max_exact_nodes, PYTHON_TSP_MAX_NODES)
    if n <= limit:
        return
    if n <= options.max_exact_nodes:
        instead = (
            f"use method 'exact' (--method exact), our Held–Karp, which finds the same optimum "
            f"much faster for up to {options.max_exact_nodes} nodes"
        )
    else:
        instead = "use method 'ortools' or 'python-tsp-heuristic' (e.g. --method ortools)"
    raise PlanError(
        f"python-tsp's exact DP handles up to {limit} nodes (its memory doubles with each node); "
        f"this problem has {n}: {instead}"
    )


def solve_tsp(problem: TSPProblem, options: SolverOptions, heuristic: bool) -> Plan:
    """Shortest tour or open path from ``problem.start``; exact DP, or local search if
    ``heuristic`` (limited to ``options.time_limit_s``, seeded by ``options.seed``)."""
    t0 = time.perf_counter()
    n, start = problem.n, problem.start
    if not heuristic:
        check_exact_size(n, options)  # before any work: a too-large DP never returns
    # perm[k] is the problem node at python-tsp index k; the start goes first.
    perm = np.array([start] + [i for i in range(n) if i != start], dtype=np.int64)
    matrix = problem.cost[np.ix_(perm, perm)].copy()
    if not problem.closed:
        matrix[:, 0] = 0.0

    if n <= 2:  # one candidate order; python-tsp's DP does not handle a single node
        local = list(range(n))
    elif heuristic:
        # python-tsp draws its start tour and its neighbour order from the global `random`
        # module and takes no seed: seed it for this call only, then restore the caller's state.
        saved = random.getstate()
        try:
            random.seed(options.seed)
            local, _ = solve_tsp_local_search(matrix, max_processing_time=options.time_limit_s)
        finally:
            random.setstate(saved)
    else:
        local, _ = solve_tsp_dynamic_programming(matrix)

    local = [int(k) for k in local]
    if local[0] != 0:  # python-tsp documents tours that start at 0; do not rely on it silently
        k = local.index(0)
        local = local[k:] + local[:k]
    order = [int(perm[k]) for k in local[1:]]
    cost = path_cost(problem.cost, start, order, problem.closed)
    return Plan(
        order=tuple(order),
        cost=cost,
        objective="length",
        optimal=(not heuristic) or n <= 2,
        method="python-tsp-heuristic" if heuristic else "python-tsp",
        runtime_s=time.perf_counter() - t0,
        start=start,
        closed=problem.closed,
    )
