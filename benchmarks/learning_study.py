"""The learning study: one task, one seed per method, mean undiscounted return on the 100
evaluation maps at given frame counts, by default on the store's protocol (SPEC §7: 5 stochastic
episodes per map; the CSV's ``episodes`` column says how many each point used); CSV + PNG.

    python benchmarks/learning_study.py --frames 1000000 2000000 5000000 10000000
    python benchmarks/learning_study.py --task TimedTSP --methods ppo-0.99-paper zone-goals ...

PointTSP's study is ``learning_study.csv`` with its runs in ``study_runs/``; another task's is
``learning_study_<task>.csv`` with its runs in ``study_runs/<task>/``.

Methods: PPO γ 0.99 and PPO-VD γ 1 (flat, the paper's settings), the plan-following controller
(goal-conditioned low level trained with PPO on the shaped reward; the exact planner picks the
goals), the hierarchical agents of SPEC §9 and the TSP-solver, each under its preset's name.

A study folder (``--runs``, committed under benchmarks/results) that holds a method's checkpoint is
resumed; without one the method starts afresh and its earlier rows in the CSV are dropped. Methods
ending in ``-small`` train the toolkit's earlier network with its earlier settings; ``-paper`` the
presets' network of SPEC §8. ``train_s`` is the wall time of one
segment: training from the previous point to this one plus the evaluation at this point.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path
from typing import IO, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import envs
from envs._io import atomic_write
from envs.rendering import save_figure
from evaluation.runner import evaluate
from rl import HRL_CONTROLLERS, PRESET_CONTROLLERS, Trainer, preset
from rl.config import LEGACY_FIELDS
from rl.training import trainer_class

# name -> (preset, controller, configuration overrides). "-small" runs are the toolkit's earlier
# network and settings (LEGACY_FIELDS: advantage normalisation, Adam eps 1e-5, no value
# clipping), as the study's first rows ran; "-paper" runs the presets as they are now (SPEC §8).
METHODS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "ppo-0.99-small": ("ppo-0.99", "flat", LEGACY_FIELDS),
    "ppo-vd-1-small": ("ppo-vd-1", "flat", LEGACY_FIELDS),
    "plan-following-small": ("ppo-0.99", "plan-following", LEGACY_FIELDS),
    "ppo-0.99-paper": ("ppo-0.99", "flat", {}),
    # The paper's learner with one thing changed, to find what holds the return down:
    "ppo-0.99-paper-advnorm": ("ppo-0.99", "flat", {"normalize_advantages": True}),
    "ppo-0.99-paper-16x4000": ("ppo-0.99", "flat", {"num_envs": 16}),  # the reference's rollout shape
    "ppo-0.99-paper-freeheads": ("ppo-0.99", "flat", {"heads": "free"}),  # the small network's heads
    # The policy's std climbs to its cap in every run above: is the entropy bonus pushing it?
    "ppo-0.99-paper-noentropy": ("ppo-0.99", "flat", {"entropy_coef": 0.0}),
    # The paper's network, plan-following (its low level at the flat width, the paper's learner).
    "plan-following-paper": ("ppo-0.99", "plan-following", {}),
}
# The hierarchical agents and the TSP-solver, as their presets are (Table 3, h = 128 per level).
METHODS.update({name: (name, PRESET_CONTROLLERS[name], {}) for name in (*HRL_CONTROLLERS, "tsp-solver")})

SCRIPTED = {"PointTSP": 25.46, "TimedTSP": 23.04, "ColourMatch": 19.60}
"""The scripted controller's mean return on the 100 evaluation maps (the best-known store's)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[1_000_000, 2_000_000, 5_000_000, 10_000_000])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--task", default="PointTSP")
    # Committed, so that a study continues on another machine from its last checkpoint.
    parser.add_argument("--runs", help="default: benchmarks/results/study_runs[/<task>]")
    parser.add_argument("--out", help="default: benchmarks/results/learning_study[_<task>]")
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    task = envs.canonical_task_name(args.task)
    suffix = "" if task == "PointTSP" else f"_{task}"
    out = Path(args.out or f"benchmarks/results/learning_study{suffix}")
    runs = Path(args.runs or "benchmarks/results/study_runs" + (f"/{task}" if suffix else ""))
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    if out.with_suffix(".csv").exists():  # a continued study keeps the points it already has
        with open(out.with_suffix(".csv"), newline="") as handle:
            rows = [
                # points from before the column existed were one episode per map
                {"episodes": 1} | {k: _parse(k, v) for k, v in r.items()}
                for r in csv.DictReader(handle)
            ]
    for method in args.methods:
        preset_name, kind, overrides = METHODS[method]
        run = runs / method
        trainer: Trainer
        if (run / "checkpoint.pt").exists():
            trainer = Trainer.resume(run)
        else:  # a fresh run: points from an earlier run of this method are no longer its points
            rows = [r for r in rows if r["method"] != method]
            trainer = trainer_class(kind)(
                task,
                preset(preset_name, task, **overrides),
                seed=0,
                out=run,
                preset=preset_name,
                controller=kind,
            )
        for frames in sorted(args.frames):
            if any(r["method"] == method and r["frames"] >= frames for r in rows):
                continue  # a resumed run: this point was measured before it stopped
            start = time.perf_counter()
            trainer.train(frames)
            policy = str(trainer.checkpoint_path)
            result = evaluate(policy, task, episodes=args.episodes, seed=0)
            rows = [r for r in rows if (r["method"], r["frames"]) != (method, trainer.frames)]
            rows.append(
                {
                    "method": method,
                    "frames": trainer.frames,
                    "eval_return_mean": float(result.returns.mean()),
                    "eval_success": float(result.success.mean()),
                    "episodes": args.episodes,
                    "train_s": time.perf_counter() - start,
                }
            )
            print(rows[-1], flush=True)
            _write(rows, out, task)
        trainer.close()


FIELDS = ["method", "frames", "eval_return_mean", "eval_success", "episodes", "train_s"]


def _parse(key: str, value: str) -> str | int | float:
    return value if key == "method" else int(value) if key in ("frames", "episodes") else float(value)


def _write(rows: list[dict[str, Any]], out: Path, task: str) -> None:
    def write(handle: IO[str]) -> None:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)

    atomic_write(out.with_suffix(".csv"), write, newline="")
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["frames"], r["eval_return_mean"]) for r in rows if r["method"] == method)
        ax.plot(*zip(*pts, strict=True), marker="o", label=method)
    ax.axhline(SCRIPTED[task], ls="--", color="0.5", label=f"scripted controller ({SCRIPTED[task]:.2f})")
    ax.set_xlabel("frames")
    ax.set_ylabel("mean return, 100 evaluation maps")
    ax.set_title(f"{task} learning study (one seed per method)")
    ax.legend(fontsize=8)
    save_figure(fig, out.with_suffix(".png"))
    plt.close(fig)


if __name__ == "__main__":
    main()
