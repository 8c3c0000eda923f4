"""The exact TSPTW programme at the classic benchmark's sizes: seconds to the proven optimum on
instances generated as Dumas et al. (1995) generated theirs (``planners.problems.random_tsptw``:
n customers in a 50 × 50 square, windows of width up to w around a random tour), and how far
OR-Tools' heuristic (2 s) lands from that optimum on the 40-customer ones.

    python benchmarks/tsptw_exact.py --out benchmarks/results/tsptw_exact.json

For each (n, w): 5 instances (seeds 0–4), each solved 3 times; the median time per instance, and
the median and largest of those over the instances. Wider windows than the benchmark's (w = 200,
400) show where the states start to grow.
"""

from __future__ import annotations

import argparse
import statistics
import time

from _common import write_json

from combrl.planners import PlanError, SolverOptions, solve
from combrl.planners.problems import random_tsptw


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 40, 60])
    parser.add_argument("--widths", type=float, nargs="+", default=[20, 40, 60, 80, 100, 200, 400])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--ortools-n", type=int, default=40, help="compare with OR-Tools at this size")
    parser.add_argument("--out", default="benchmarks/results/tsptw_exact.json")
    args = parser.parse_args()
    results = []
    for n in args.sizes:
        for width in args.widths:
            times, gaps, refused = [], [], 0
            for seed in range(args.seeds):
                problem = random_tsptw(n, width, seed)
                runs = []
                try:
                    for _ in range(3):
                        began = time.perf_counter()
                        plan = solve(problem)
                        runs.append(time.perf_counter() - began)
                except PlanError:  # the label budget: too many states for the exact programme
                    refused += 1
                    continue
                times.append(statistics.median(runs))
                if n == args.ortools_n and width <= 100:
                    heuristic = solve(problem, SolverOptions(method="ortools", time_limit_s=2.0))
                    gaps.append(heuristic.cost / plan.cost - 1.0)
            row = {
                "customers": n,
                "width": width,
                "instances": args.seeds,
                "solved": len(times),
                "refused": refused,
                "median_s": statistics.median(times) if times else None,
                "max_s": max(times) if times else None,
                "ortools_gap_median": statistics.median(gaps) if gaps else None,
                "ortools_gap_max": max(gaps) if gaps else None,
            }
            results.append(row)
            print(row, flush=True)
    write_json(
        {
            "benchmark": "tsptw_exact",
            "statistic": "median of 3 per instance",
            "date": time.strftime("%Y-%m-%d"),
            "results": results,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
