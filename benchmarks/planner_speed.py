"""Planner runtimes and optimality gaps on 100 random instances of each task.

For every backend: median and max runtime, and the gap of its plan's cost to the exact programme's
(same problem, calibrated travel model). python-tsp's exact DP is timed on a subset (it is slow).

    python benchmarks/planner_speed.py --out benchmarks/results/planners.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np
from _common import write_json

from combrl import envs
from combrl.planners import SolverOptions, solve
from combrl.planners.robot.tasks import problem_for


def summarise(times: list[float], gaps: list[float]) -> dict[str, float | int | None]:
    return {
        "runtime_ms_median": 1e3 * statistics.median(times),
        "runtime_ms_max": 1e3 * max(times),
        "gap_mean": float(np.mean(gaps)) if gaps else None,
        "gap_max": float(np.max(gaps)) if gaps else None,
        "n": len(times),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=100)
    parser.add_argument("--python-tsp-exact", type=int, default=5, help="instances for its slow DP")
    parser.add_argument("--ortools-time-limit", type=float, default=1.0)
    parser.add_argument("--out", default="benchmarks/results/planners.json")
    args = parser.parse_args()
    seeds = range(500_000, 500_000 + args.instances)  # random maps, outside train and eval sets
    report = {
        "benchmark": "planners",
        "instances": args.instances,
        "machine": platform.processor(),
        "date": time.strftime("%Y-%m-%d"),
        "tasks": {},
    }
    for task in envs.TASKS:
        problems = [problem_for(envs.make_instance(task, s)) for s in seeds]
        solve(problems[0])  # warm the cached index tables
        exact = [solve(p) for p in problems]
        rows = {"exact": summarise([p.runtime_s for p in exact], [])}
        if task != "ColourMatch":
            backends = [
                ("ortools", SolverOptions(method="ortools", time_limit_s=args.ortools_time_limit), len(problems))
            ]
            if task == "PointTSP":
                backends += [
                    ("python-tsp-heuristic", SolverOptions(method="python-tsp-heuristic"), len(problems)),
                    ("python-tsp", SolverOptions(method="python-tsp"), args.python_tsp_exact),
                ]
            for name, options, count in backends:
                times: list[float] = []
                gaps: list[float] = []
                for problem, reference in zip(problems[:count], exact[:count], strict=True):
                    plan = solve(problem, options)
                    times.append(plan.runtime_s)
                    if task == "TimedTSP":
                        # Every TimedTSP backend counts the zones its plan enters.
                        assert reference.visits is not None and plan.visits is not None
                        gaps.append(float(reference.visits - plan.visits))  # zones fewer than exact
                    else:
                        gaps.append((plan.cost - reference.cost) / reference.cost)
                rows[name] = summarise(times, gaps)
                if name == "python-tsp":
                    exact_ms = [1e3 * p.runtime_s for p in exact[:count]]
                    rows[name]["speedup_of_exact"] = statistics.median(
                        [1e3 * t / e for t, e in zip(times, exact_ms, strict=True)]
                    )
        report["tasks"][task] = rows
        print(task, json.dumps(rows), flush=True)
    write_json(report, args.out)


if __name__ == "__main__":
    main()
