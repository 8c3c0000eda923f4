"""The scripted controller's scores on the 100 evaluation maps per task (what ``combrl solve``
records): mean return, mean certified upper bound, their ratio, success, and the wall time of the
planning, bounds and driving, each task in one run. docs/planners.md's first table is written from
the JSON by ``benchmarks/readme_results.py --write``.

    python benchmarks/scripted_scores.py --out benchmarks/results/scripted.json
"""

from __future__ import annotations

import argparse
import datetime

import numpy as np
from _common import write_json

from combrl import envs
from combrl.evaluation import best_known


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/scripted.json")
    args = parser.parse_args()
    results = {}
    for scores in best_known(list(envs.TASKS), seeds=envs.EVALUATION_SEEDS, store=None):
        results[scores.task] = {
            "maps": len(scores.seeds),
            "return_mean": float(np.mean(scores.scripted)),
            "bound_mean": float(np.mean(scores.bounds)),
            "return_over_bound_mean": float(np.mean(scores.scripted / scores.bounds)),
            "success": float(np.mean(scores.success)),
            "seconds": scores.seconds,
        }
        print(scores.task, results[scores.task], flush=True)
    write_json({"benchmark": "scripted", "date": datetime.date.today().isoformat(), "tasks": results}, args.out)


if __name__ == "__main__":
    main()
