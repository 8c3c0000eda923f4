"""Env-steps/s of the batched env against the raw MuJoCo ceiling and Gymnasium's SyncVectorEnv.

For each batch size B the same run measures:
  * ``raw``: the env's own MjModel stepped by ``mujoco.rollout`` (10 substeps, same threads, same
    preallocated buffers), no task logic, no observation: the ceiling.
  * ``batched``: ``TaskVectorEnv(B)`` stepped with random actions (autoreset included).
  * ``sync16`` (B = 16 only): ``gymnasium.vector.SyncVectorEnv`` over 16 single ``TaskEnv``.
Each figure is the median of ``--repeats`` timings; ratios are taken within the run.

    python benchmarks/env_throughput.py --out benchmarks/results/env_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import gymnasium
import mujoco
import numpy as np
from _common import median_rate, random_stepper, write_json

from combrl import envs
from combrl.envs.world import SUBSTEPS


def bench_batch(task: str, b: int, calls: int, repeats: int) -> dict:
    env = envs.TaskVectorEnv(task, b)
    env.reset(seed=0)
    step_env = random_stepper(env, b)

    world = env.world
    state = world.initial_state(env.instances)
    action = np.random.default_rng(0).uniform(-1, 1, size=(b, 2))
    control = np.repeat(action[:, None, :], SUBSTEPS, axis=1)
    trajectory = np.zeros((b, SUBSTEPS, world.nstate))
    sensordata = np.zeros((b, SUBSTEPS, 0))
    pool = mujoco.rollout.Rollout(nthread=world.num_threads)
    datas = [mujoco.MjData(world.model) for _ in range(max(1, world.num_threads))]
    models = [world.model] * b
    chunk = max(1, b // (10 * max(1, world.num_threads)))

    def step_raw() -> None:
        pool.rollout(
            models,
            datas,
            state,
            control,
            control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
            skip_checks=True,
            nstep=SUBSTEPS,
            initial_warmstart=None,
            state=trajectory,
            sensordata=sensordata,
            chunk_size=chunk,
        )
        state[:] = trajectory[:, -1]

    # Interleave the two so that machine noise hits both alike.
    raw, batched = [], []
    for _ in range(repeats):
        raw.append(median_rate(step_raw, b, calls, 1))
        batched.append(median_rate(step_env, b, calls, 1))
    pool.close()
    env.close()
    result = {
        "B": b,
        "threads": world.num_threads,
        "raw_steps_per_s": statistics.median(raw),
        "batched_steps_per_s": statistics.median(batched),
    }
    result["batched_over_raw"] = result["batched_steps_per_s"] / result["raw_steps_per_s"]
    return result


def bench_sync(task: str, n: int, calls: int, repeats: int) -> float:
    env = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(envs.ENV_IDS[task]) for _ in range(n)])
    env.reset(seed=0)
    rate = median_rate(random_stepper(env, n), n, calls, repeats)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PointTSP")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--env-steps", type=int, default=20_000, help="env steps per timing")
    parser.add_argument("--out", default="benchmarks/results/env_throughput.json")
    args = parser.parse_args()

    rows = []
    for b in args.batch_sizes:
        calls = max(20, args.env_steps // b)
        row = bench_batch(args.task, b, calls, args.repeats)
        if b == 16:
            row["sync16_steps_per_s"] = bench_sync(args.task, 16, calls, args.repeats)
            row["batched_over_sync16"] = row["batched_steps_per_s"] / row["sync16_steps_per_s"]
        rows.append(row)
        print(json.dumps(row))
    sync = next((r["sync16_steps_per_s"] for r in rows if "sync16_steps_per_s" in r), None)
    if sync is None:
        sync = bench_sync(args.task, 16, max(20, args.env_steps // 16), args.repeats)
    for row in rows:
        row["batched_over_sync16"] = row["batched_steps_per_s"] / sync
    report = {
        "benchmark": "env_throughput",
        "task": args.task,
        "repeats": args.repeats,
        "statistic": "median",
        "sync16_steps_per_s": sync,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
        },
        "date": time.strftime("%Y-%m-%d"),
        "results": rows,
    }
    write_json(report, args.out)


if __name__ == "__main__":
    main()
