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

from .problems import Plan, SolverOptions, TSPProblem, path_cost

__all__ = ["solve_tsp"]


def solve_tsp(problem: TSPProblem, options: SolverOptions, heuristic: bool) -> Plan:
    """Shortest tour or open path from ``problem.start``; exact DP, or local search if
    ``heuristic`` (limited to ``options.time_limit_s``, seeded by ``options.seed``)."""
    t0 = time.perf_counter()
    n, start = problem.n, problem.start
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
