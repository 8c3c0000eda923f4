"""Wall time of one evaluation (100 maps x 5 episodes, one task) per policy.

Beside each policy's time, the same run times the batched env alone stepping the same number of
env steps with constant actions, so the policy's own cost shows as a ratio.

    python benchmarks/evaluation_speed.py --out benchmarks/results/evaluation.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from typing import Any

import numpy as np
from _common import write_json

from combrl import envs
from combrl.evaluation.runner import evaluate


def env_only(task: str, batch: int, steps: int) -> float:
    env = envs.TaskVectorEnv(task, batch)
    env.reset(seed=0, options={"instances": [1_000_000 + i % 100 for i in range(batch)]})
    actions = np.zeros((batch, 2))
    start = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    env.close()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PointTSP")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="benchmarks/results/evaluation.json")
    args = parser.parse_args()
    rows = []
    # A learned policy of the paper's size (trained for one tiny update: the speed is the point).
    from combrl.rl import Trainer, preset

    run = tempfile.mkdtemp()
    trainer = Trainer(
        args.task,
        preset("ppo-0.99", args.task, steps_per_update=256, num_envs=16, minibatch_size=64, epochs=1),
        out=run,
        preset="ppo-0.99",
        log=False,
    )
    trainer.train(256)
    trainer.close()
    for policy in ("scripted", "random", str(trainer.checkpoint_path)):
        times, env_times, steps = [], [], 0
        for _ in range(args.repeats):
            start = time.perf_counter()
            result = evaluate(policy, args.task, episodes=5)
            times.append(time.perf_counter() - start)
            steps = int(result.lengths.max())  # the batch steps until its longest episode ends
            env_times.append(env_only(args.task, result.lengths.size, steps))
        row: dict[str, Any] = {
            "policy": policy if not policy.endswith(".pt") else "learned (ppo-0.99 network)",
            "episodes": int(result.lengths.size),
            "env_steps": int(result.lengths.sum()),
            "batch_steps": steps,
            "wall_s_median": statistics.median(times),
            "env_only_s_median": statistics.median(env_times),
        }
        row["ratio_to_env_only"] = row["wall_s_median"] / row["env_only_s_median"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    report = {
        "benchmark": "evaluation",
        "task": args.task,
        "repeats": args.repeats,
        "date": time.strftime("%Y-%m-%d"),
        "results": rows,
    }
    write_json(report, args.out)


if __name__ == "__main__":
    main()
