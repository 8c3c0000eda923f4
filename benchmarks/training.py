"""End-to-end PPO frames/s with the paper's settings, split into collection and update time.

64 000 env steps per update (128 000 on ColourMatch), 10 epochs, minibatch 1 600, 256 envs,
2 torch threads; the median over ``--updates`` updates after one warm-up update.

    python benchmarks/training.py --out benchmarks/results/training.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import envs  # noqa: E402
from _common import write_json  # noqa: E402
from rl import Trainer, preset  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(envs.TASKS))
    parser.add_argument("--preset", default="ppo-0.99")
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--out", default="benchmarks/results/training.json")
    args = parser.parse_args()
    results = {}
    for task in args.tasks:
        config = preset(args.preset, task)
        with tempfile.TemporaryDirectory() as out:
            trainer = Trainer(task, config, seed=0, out=out, log=False)
            rows = trainer.train(config.steps_per_update * (args.updates + 1), checkpoint_every=0)[1:]
            trainer.close()
        collect = statistics.median(r["collect_s"] for r in rows)
        update = statistics.median(r["update_s"] for r in rows)
        results[task] = {
            "steps_per_update": config.steps_per_update,
            "frames_per_s": config.steps_per_update / (collect + update),
            "collect_s": collect,
            "update_s": update,
            "collect_frames_per_s": config.steps_per_update / collect,
        }
        print(task, json.dumps(results[task]), flush=True)
    report = {"benchmark": "training", "preset": args.preset, "updates": args.updates,
              "statistic": "median", "date": time.strftime("%Y-%m-%d"), "results": results}
    write_json(report, args.out)


if __name__ == "__main__":
    main()
