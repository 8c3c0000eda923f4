"""Env-steps/s an SB3 user gets: combrl's SB3VecEnv (the batched env) against SB3's DummyVecEnv
over the same number of single envs, as SB3 would step them (step_async + step_wait, auto-reset).

For each count n the two are timed interleaved, so machine noise hits both alike; each figure is
the median of ``--repeats`` timings, and the ratio is taken within the run.

    python benchmarks/sb3_vecenv.py --out benchmarks/results/sb3_vecenv.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics

import gymnasium
import mujoco
import stable_baselines3
from _common import median_rate, random_stepper, write_json
from stable_baselines3.common.vec_env import DummyVecEnv

from combrl import envs
from combrl.envs.sb3 import SB3VecEnv


def bench(task: str, n: int, calls: int, repeats: int) -> dict:
    ours = SB3VecEnv(task, n, seed=0)
    theirs = DummyVecEnv([lambda: gymnasium.make(envs.ENV_IDS[task])] * n)
    theirs.seed(0)
    ours.reset()
    theirs.reset()
    step_ours, step_theirs = random_stepper(ours, n), random_stepper(theirs, n)
    a, b = [], []
    for _ in range(repeats):
        a.append(median_rate(step_ours, n, calls, 1))
        b.append(median_rate(step_theirs, n, calls, 1))
    ours.close()
    theirs.close()
    row = {"n": n, "sb3vecenv_steps_per_s": statistics.median(a), "dummyvecenv_steps_per_s": statistics.median(b)}
    row["ratio"] = row["sb3vecenv_steps_per_s"] / row["dummyvecenv_steps_per_s"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PointTSP")
    parser.add_argument("--counts", type=int, nargs="+", default=[16, 64, 256])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--env-steps", type=int, default=10_000, help="env steps per timing")
    parser.add_argument("--out", default="benchmarks/results/sb3_vecenv.json")
    args = parser.parse_args()
    rows = []
    for n in args.counts:
        rows.append(bench(args.task, n, max(10, args.env_steps // n), args.repeats))
        print(json.dumps(rows[-1]))
    report = {
        "benchmark": "sb3_vecenv",
        "task": args.task,
        "repeats": args.repeats,
        "statistic": "median",
        "rows": rows,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "stable_baselines3": stable_baselines3.__version__,
        },
    }
    write_json(report, args.out)


if __name__ == "__main__":
    main()
