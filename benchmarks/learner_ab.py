"""The learner's end-to-end speed against an earlier commit's, in one process: both train flat PPO
(the ppo-0.99 preset, paper network) from seed 0 on the same task, one update each in turn (the
order swapped every turn), so that a shared machine's drift falls on both alike; the medians of
collection and update time over the turns after one warm-up update each.

    git worktree add /tmp/old 1de99bd^
    python benchmarks/learner_ab.py --old /tmp/old --updates 3 --out benchmarks/results/learner_ab.json

``--old`` is a checkout from before the layers became ``combrl.*`` (top-level ``rl`` and ``envs``):
it is imported under those names beside this checkout's ``combrl``. Timing old and new in separate
processes, minutes apart, gave pairs from 0.77 to 1.11 for the same two commits
(``learner_speed_old_vs_new.jsonl``): the machine's speed moved more than the code's did.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _common import write_json

from combrl import envs
from combrl.rl import preset
from combrl.rl.training import trainer_class


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, required=True, help="a checkout with top-level rl/ and envs/")
    parser.add_argument("--tasks", nargs="+", default=list(envs.TASKS))
    parser.add_argument("--updates", type=int, default=3, help="timed updates of each learner, after a warm-up one")
    parser.add_argument("--out", default="benchmarks/results/learner_ab.json")
    args = parser.parse_args()
    if not (args.old / "rl" / "training.py").is_file():
        raise SystemExit(f"{args.old} has no rl/training.py: give a checkout from before combrl.* (e.g. 1de99bd^)")
    sys.path.insert(0, str(args.old.resolve()))
    import rl as old_rl  # the earlier commit's learner, under its own top-level name
    from rl.training import trainer_class as old_trainer_class

    makers = {
        "old": lambda task, out: old_trainer_class("flat")(
            task, old_rl.preset("ppo-0.99", task), seed=0, out=out, log=False, controller="flat"
        ),
        "new": lambda task, out: trainer_class("flat")(
            task, preset("ppo-0.99", task), seed=0, out=out, log=False, controller="flat"
        ),
    }
    results = {}
    for task in args.tasks:
        with tempfile.TemporaryDirectory() as folder:
            trainers = {name: make(task, f"{folder}/{name}") for name, make in makers.items()}
            turns: dict[str, list[tuple[float, float]]] = {name: [] for name in trainers}
            for turn in range(args.updates + 1):
                for name in list(trainers)[:: 1 if turn % 2 == 0 else -1]:
                    timed = _one_update(trainers[name])
                    if turn:  # the first is the warm-up
                        turns[name].append(timed)
                    print(task, name, turn, f"collect {timed[0]:.2f} s, update {timed[1]:.2f} s", flush=True)
            steps = {name: t.config.steps_per_update for name, t in trainers.items()}
            for trainer in trainers.values():
                trainer.close()
        row = {}
        for name, timings in turns.items():
            row[name] = {
                "collect_s": statistics.median(c for c, _ in timings),
                "update_s": statistics.median(u for _, u in timings),
                "frames_per_s": statistics.median(steps[name] / (c + u) for c, u in timings),
                "turns": [{"collect_s": c, "update_s": u} for c, u in timings],
            }
        row["new_over_old_frames_per_s"] = row["new"]["frames_per_s"] / row["old"]["frames_per_s"]
        results[task] = row
        print(task, f"new / old frames/s {row['new_over_old_frames_per_s']:.3f}", flush=True)
    report = {
        "benchmark": "learner_ab",
        "old": str(args.old),
        "updates": args.updates,
        "statistic": "median over the timed turns",
        "date": time.strftime("%Y-%m-%d"),
        "results": results,
    }
    write_json(report, args.out)


def _one_update(trainer) -> tuple[float, float]:
    """(collection s, update s) of one PPO update of ``trainer``."""
    start = time.perf_counter()
    trainer.collect()
    collected = time.perf_counter()
    trainer.update()
    return collected - start, time.perf_counter() - collected


if __name__ == "__main__":
    main()
