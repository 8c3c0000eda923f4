"""End-to-end PPO frames/s with the paper's settings, split into collection and update time, for
the paper's network (SPEC §8, width 185) and the small one (width 64), on every task.

64 000 env steps per update (128 000 on ColourMatch), 10 epochs, minibatch 1 600, 256 envs,
2 torch threads; the median over ``--updates`` updates after one warm-up update. The same run
also times the env alone (``TaskVectorEnv`` with the same number of envs, random actions, the same
number of frames as one update's collection, median of 3), so that the figures can be read as
ratios on a machine whose speed varies: ``collect_over_env`` is what acting and storing cost on
top of stepping, ``end_to_end_over_env`` what the whole of PPO costs; ``update_frames_per_s`` is
the rate of the update alone (frames of the batch / seconds of its epochs).

    python benchmarks/training.py --out benchmarks/results/training.json

``--methods`` instead times each named preset as it trains (its own network, rollout shape and
controller: the hierarchical agents' two levels of h = 128 on 16 envs × 4 000 steps), beside
``ppo-0.99``'s flat PPO in the same run; ``over_flat`` is a method's frames/s over flat PPO's:

    python benchmarks/training.py --updates 2 --methods ppo-0.99 fixed-skills \
        diayn options xy-goals zone-goals tsp-solver --out benchmarks/results/training_hrl.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time

from _common import median_rate, random_stepper, write_json

from combrl import envs
from combrl.rl import PRESET_CONTROLLERS, preset
from combrl.rl.training import trainer_class


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(envs.TASKS))
    parser.add_argument("--preset", default="ppo-0.99")
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--networks", nargs="+", default=["paper", "small"], choices=["paper", "small"])
    parser.add_argument("--methods", nargs="+", help="presets to time as they train, beside ppo-0.99")
    parser.add_argument("--out", default="benchmarks/results/training.json")
    args = parser.parse_args()
    if args.methods:
        methods = ["ppo-0.99", *[m for m in args.methods if m != "ppo-0.99"]]  # the baseline first
        results: dict[str, dict[str, dict]] = {method: {} for method in methods}
        for task in args.tasks:
            for method in methods:
                results[method][task] = _time(
                    task, preset(method, task), args.updates, PRESET_CONTROLLERS.get(method, "flat")
                )
                results[method][task]["over_flat"] = (
                    results[method][task]["frames_per_s"] / results["ppo-0.99"][task]["frames_per_s"]
                )
                print(method, task, json.dumps(results[method][task]), flush=True)
    else:
        results = {network: {} for network in args.networks}
        for task in args.tasks:
            base = preset(args.preset, task)
            env_rate = _env_only_rate(task, base.num_envs, base.steps_per_update)  # once per task: shared
            for network in args.networks:
                row = _time(task, dataclasses.replace(base, network=network), args.updates, "flat")
                row["env_only_frames_per_s"] = env_rate
                row["collect_over_env"] = row["collect_frames_per_s"] / env_rate
                row["end_to_end_over_env"] = row["frames_per_s"] / env_rate
                results[network][task] = row
                print(network, task, json.dumps(row), flush=True)
    report = {
        "benchmark": "training",
        "preset": args.preset if not args.methods else None,
        "methods": methods if args.methods else None,
        "updates": args.updates,
        "statistic": "median",
        "date": time.strftime("%Y-%m-%d"),
        "results": results,
    }
    write_json(report, args.out)


def _time(task: str, config, updates: int, controller: str) -> dict:
    """Median collection and update times of ``updates`` updates after a warm-up one."""
    with tempfile.TemporaryDirectory() as out:
        trainer = trainer_class(controller)(task, config, seed=0, out=out, log=False, controller=controller)
        parameters = trainer.parameter_count
        rows = trainer.train(config.steps_per_update * (updates + 1), checkpoint_every=0)[1:]
        trainer.close()
    collect = statistics.median(r["collect_s"] for r in rows)
    update = statistics.median(r["update_s"] for r in rows)
    return {
        "controller": controller,
        "width": config.width,
        "parameters": parameters,
        "num_envs": config.num_envs,
        "steps_per_update": config.steps_per_update,
        "frames_per_s": config.steps_per_update / (collect + update),
        "collect_s": collect,
        "update_s": update,
        "collect_frames_per_s": config.steps_per_update / collect,
        "update_frames_per_s": config.steps_per_update / update,
    }


def _env_only_rate(task: str, num_envs: int, frames: int, repeats: int = 3) -> float:
    """Frames/s of the batched env alone under random actions: the ceiling for collection."""
    env = envs.TaskVectorEnv(task, num_envs)
    env.reset(seed=0)
    rate = median_rate(random_stepper(env, num_envs), num_envs, frames // num_envs, repeats)
    env.close()
    return rate


if __name__ == "__main__":
    main()
