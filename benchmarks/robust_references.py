"""Make every shipped best-known episode robust: re-play each under planners.check_robust's
perturbations, and search afresh (bang-bang yaw) wherever one changes the return.

    python benchmarks/robust_references.py --work results/robust_references.sqlite

A shipped episode that gives its recorded return under every perturbation is kept as it is.
One that does not (an optimiser episode from before the yaw command was made bang-bang), and a
scripted record without actions, is replaced by the best robust episode of a new search on its
map: ``combrl solve --optimise``'s search with this budget (TimedTSP: from every candidate plan),
then, on the TSP tasks, ``combrl refine``'s retiming. Its score may be lower than the fragile
one's: that score only held on one machine's arithmetic.

Each new episode goes into the ``--work`` store as soon as its map is done, so an interrupted run
resumes where it stopped. At the end the reference table is written again (every episode re-played
first) and the before/after means are printed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from combrl import envs
from combrl.evaluation import BestKnownStore
from combrl.evaluation.best_known import OPTIMISED_METHOD
from combrl.evaluation.references import REFERENCES_FILE, load_reference_rows, shipped_references, write_references
from combrl.evaluation.refine import REFINED_METHOD
from combrl.planners.robot import OptimiserOptions, candidate_plans, optimise_episodes
from combrl.planners.robot.optimise import decode_actions, encode_actions
from combrl.planners.robot.robustness import check_robust
from combrl.planners.robot.trajectory import RETIMED_TASKS, RefineOptions, RobotModel, refine_episode


def _actions(record: dict) -> np.ndarray | None:
    plan = record.get("plan")
    return decode_actions(plan["actions"]) if isinstance(plan, dict) and plan.get("actions") else None


def _search(task: str, seed: int, budget: int, attempt: int) -> tuple[float, str, dict]:
    """The best robust episode a new search finds on one map: (return, method, provenance)."""
    instance = envs.make_instance(task, seed)
    options = OptimiserOptions(budget=budget, plans="each" if task == "TimedTSP" else "best", seed=attempt)
    [found] = optimise_episodes([instance], [candidate_plans(instance)], options)
    value, method = found.episode_return, OPTIMISED_METHOD
    provenance = {
        **found.plan.to_dict(),
        "actions": encode_actions(found.actions),
        "optimiser": options.to_dict(),
        "scripted_return": found.scripted_return,
    }
    if task in RETIMED_TASKS:
        refined = refine_episode(instance, found.actions, RefineOptions(), RobotModel.from_mujoco())
        if refined.improved and check_robust([instance], [refined.actions])[0].robust:
            value, method = refined.episode_return, REFINED_METHOD
            provenance = {
                "order": list(refined.order),
                "actions": encode_actions(refined.actions),
                "refined_from": {"method": OPTIMISED_METHOD, "return": found.episode_return},
                "model_steps": refined.model_steps,
                "refine": RefineOptions().to_dict(),
            }
    return value, method, provenance


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("results/robust_references.sqlite"))
    parser.add_argument("--budget", type=int, default=100_000)
    parser.add_argument("--out", type=Path, default=REFERENCES_FILE)
    args = parser.parse_args()

    shipped = shipped_references()
    args.work.parent.mkdir(parents=True, exist_ok=True)
    with BestKnownStore(args.work) as work:
        kept, replaced = [], {}
        for task in envs.TASKS:
            records = [r for r in shipped if r["task"] == task]
            with_actions = [r for r in records if _actions(r) is not None]
            checks = check_robust(
                [envs.make_instance(task, r["instance_seed"]) for r in with_actions],
                [_actions(r) for r in with_actions],  # type: ignore[misc]
            )
            robust = {r["instance_seed"] for r, c in zip(with_actions, checks, strict=True) if c.robust}
            kept += [r for r in records if r["instance_seed"] in robust]
            redo = [r for r in records if r["instance_seed"] not in robust]
            print(f"{task}: {len(robust)} robust, {len(redo)} to search again", flush=True)
            for r in redo:
                seed = r["instance_seed"]
                done = work.get(task, seed)
                if done is None or done.best_return is None:
                    began = time.perf_counter()
                    for attempt in range(5):  # a new seed for the noise until the episode is robust
                        value, method, provenance = _search(task, seed, args.budget, attempt)
                        acts = decode_actions(provenance["actions"])
                        if check_robust([envs.make_instance(task, seed)], [acts])[0].robust:
                            break
                    else:
                        raise RuntimeError(f"{task} map {seed}: no robust episode in 5 searches")
                    work.offer(task, seed, value, method=method, version="robust-references", plan=provenance)
                    done = work.get(task, seed)
                    print(
                        f"  {task} {seed}: {r['best_return']:.3f} (fragile) -> {value:.3f} robust, {method}, "
                        f"{time.perf_counter() - began:.0f} s",
                        flush=True,
                    )
                assert done is not None and done.best_return is not None
                replaced[(task, seed)] = {
                    **r,
                    "best_return": done.best_return,
                    "method": done.method,
                    "version": done.version,
                    "date": done.date,
                    "plan": done.plan,
                }
        table = Path(args.work.with_suffix(".table.sqlite"))
        table.unlink(missing_ok=True)
        with BestKnownStore(table) as store:
            rows = [*kept, *replaced.values()]
            load_reference_rows(store, rows, "robust-references")
            print(write_references(store, args.out))
        summary = {}
        for task in envs.TASKS:
            before = [r["best_return"] for r in shipped if r["task"] == task]
            after = [r["best_return"] for r in rows if r["task"] == task]
            bound = [r["upper_bound"] for r in rows if r["task"] == task]
            summary[task] = {
                "mean_before": float(np.mean(before)),
                "mean_after": float(np.mean(after)),
                "best_known_over_bound_after": float(np.mean(np.array(after) / np.array(bound))),
                "replaced": sum(1 for t, _ in replaced if t == task),
            }
        print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
