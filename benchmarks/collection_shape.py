"""Which rollout shape flat PPO collects in (SPEC §8): its speed, and whether its logged
statistics cycle with the phase of the horizon.

Three shapes of the same 64 000-step batch, the paper preset (ppo-0.99, paper network) on one
task, trained from the same seed in one run:

* ``256x250-staggered``: 256 envs × 250 steps, each env's first episode starting part-way through
  the horizon (``stagger_starts``, the toolkit's default);
* ``256x250-together``: the same with every env reset together, so on PointTSP every episode ends
  in the same update and each batch holds one eighth of the 2 000-step horizon;
* ``16x4000``: the reference's 16 workers × 4 000 steps (whole episodes in every batch).

A phase cycle shows as a period-8 pattern in the per-update statistics: ``cycle_share`` is the
share of a statistic's variance (after removing its linear trend) explained by ``update mod 8``
(about 1/8·(8−1)/(n/8) ≈ 0.1–0.2 by chance for 16 updates, near 1 for a strong cycle).

    python benchmarks/collection_shape.py --updates 16 --out benchmarks/results/collection_shape.json
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time

from _common import cycle_share, write_json

from combrl.rl import preset
from combrl.rl.training import Trainer

SHAPES = {
    "256x250-staggered": dict(num_envs=256, stagger_starts=True),
    "256x250-together": dict(num_envs=256, stagger_starts=False),
    "16x4000": dict(num_envs=16, stagger_starts=False),
}
STATISTICS = ("policy_std", "value_loss", "entropy", "approx_kl", "policy_loss")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PointTSP")
    parser.add_argument("--updates", type=int, default=16)
    parser.add_argument("--shapes", nargs="+", default=list(SHAPES), choices=list(SHAPES))
    parser.add_argument("--speed-updates", type=int, default=3, help="updates of 16x4000 (speed only)")
    parser.add_argument("--out", default="benchmarks/results/collection_shape.json")
    args = parser.parse_args()
    results = {}
    for shape in args.shapes:
        config = dataclasses.replace(preset("ppo-0.99", args.task), **SHAPES[shape])
        updates = args.speed_updates if shape == "16x4000" else args.updates
        with tempfile.TemporaryDirectory() as out:
            trainer = Trainer(args.task, config, seed=0, out=out, log=False)
            rows = trainer.train(config.steps_per_update * updates, checkpoint_every=0)
            trainer.close()
        timed = rows[1:]  # the first update warms up
        result = {
            "num_envs": config.num_envs,
            "rollout_length": config.rollout_length,
            "stagger_starts": config.stagger_starts,
            "updates": len(rows),
            "frames_per_s": statistics.median(r["frames_per_s"] for r in timed),
            "collect_s": statistics.median(r["collect_s"] for r in timed),
            "update_s": statistics.median(r["update_s"] for r in timed),
            "per_update": {k: [r[k] for r in rows] for k in (*STATISTICS, "episodes", "episode_return_mean")},
        }
        if len(rows) >= 16:
            result["cycle_share"] = {k: cycle_share([r[k] for r in rows]) for k in STATISTICS}
        results[shape] = result
        print(shape, {k: v for k, v in result.items() if k != "per_update"}, flush=True)
    baseline = results.get("256x250-staggered")
    if baseline:
        for result in results.values():
            result["speed_over_staggered"] = result["frames_per_s"] / baseline["frames_per_s"]
    write_json(
        {
            "benchmark": "collection_shape",
            "task": args.task,
            "preset": "ppo-0.99",
            "statistic": "median over updates after the first",
            "date": time.strftime("%Y-%m-%d"),
            "results": results,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
