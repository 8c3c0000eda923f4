"""Certified bounds: runtime and tightness of the straight-line and inertial bounds per task.

On the first evaluation maps of each task: median runtime of each bound (the inertial one's
certificate table is built once per process, timed apart), their ratio measured in the same run,
and how much the inertial bound lowers the straight-line one.

    python benchmarks/bound_speed.py --maps 10 --out benchmarks/results/bounds.json
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np
from _common import write_json

from combrl import envs
from combrl.planners.robot import bound
from combrl.planners.robot.tasks import straight_line_bound


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=10)
    parser.add_argument("--out", default="benchmarks/results/bounds.json")
    args = parser.parse_args()
    began = time.perf_counter()
    bound._dynamics_terms(False)
    bound._dynamics_terms(True)
    report = {
        "benchmark": "bounds",
        "maps": args.maps,
        "machine": platform.processor(),
        "date": time.strftime("%Y-%m-%d"),
        "certificate_tables_s": time.perf_counter() - began,
        "tasks": {},
    }
    for task in envs.TASKS:
        straight_s, inertial_s, straight, inertial = [], [], [], []
        for seed in list(envs.EVALUATION_SEEDS)[: args.maps]:
            instance = envs.make_instance(task, seed)
            t0 = time.perf_counter()
            straight.append(straight_line_bound(instance)[0])
            t1 = time.perf_counter()
            inertial.append(bound.inertial_bound(instance).value)
            t2 = time.perf_counter()
            straight_s.append(t1 - t0)
            inertial_s.append(t2 - t1)
        row = {
            "straight_ms_median": 1e3 * statistics.median(straight_s),
            "inertial_ms_median": 1e3 * statistics.median(inertial_s),
            "inertial_over_straight_time": statistics.median(inertial_s) / statistics.median(straight_s),
            "straight_bound_mean": float(np.mean(straight)),
            "inertial_bound_mean": float(np.mean(inertial)),
            "tightening_mean": float(np.mean(np.subtract(straight, inertial))),
        }
        report["tasks"][task] = row
        print(task, row, flush=True)
    write_json(report, args.out)


if __name__ == "__main__":
    main()
