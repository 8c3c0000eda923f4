"""``combrl``: the toolkit's command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    """One episode of each task with the greedy scripted policy; PNG frames and drawings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    import envs
    from envs.rendering import draw_instance, save_figure, save_frame
    from envs.scripted import greedy_targets, steer

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for task in envs.TASKS:
        env = envs.TaskEnv(task, render_mode="rgb_array")
        seed = envs.EVALUATION_SEEDS[0]
        env.reset(seed=0, options={"instance": seed})
        world = env.world
        path = [env.instance.robot_xy.copy()]
        total, done, info = 0.0, False, {}
        while not done:
            phys = env.physics_state[None]
            xy, yaw = world.robot_xy(phys), world.robot_yaw(phys)
            target = greedy_targets(env.task_state, xy)
            goal = env.task_state.zones[0, max(int(target[0]), 0)][None]
            action = steer(xy, yaw, goal)[0] if target[0] >= 0 else np.zeros(2)
            _, reward, terminated, truncated, info = env.step(action)
            total += reward
            done = terminated or truncated
            path.append(world.robot_xy(env.physics_state[None])[0])
        frame = save_frame(env.render(), out / f"{task.lower()}_frame.png")
        fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
        draw_instance(env.instance, ax, trajectories={"greedy": np.array(path)})
        drawing = save_figure(fig, out / f"{task.lower()}_trajectory.png")
        plt.close(fig)
        print(
            f"{task:<12} seed {seed}: return {total:7.3f}  steps {info['t']:4d}  "
            f"success {info['is_success']}  -> {frame}, {drawing}"
        )
        env.close()
    return 0


def _parse_seeds(text: str) -> list[int]:
    """``eval`` -> the 100 evaluation seeds; ``1,2,5-9`` -> those seeds."""
    import envs

    if text == "eval":
        return list(envs.EVALUATION_SEEDS)
    seeds: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        try:
            seeds.extend(range(int(lo), int(hi) + 1) if hi else [int(lo)])
        except ValueError:
            raise ValueError(f"bad seed list {text!r}: use 'eval' or e.g. '1,2,10-19'") from None
    return seeds


def _solve(args: argparse.Namespace) -> int:
    """Plan every instance, bound it, drive the plan, record best-known scores, print a table."""
    import time

    import numpy as np
    from tqdm import tqdm

    import envs
    from evaluation.store import BestKnownStore
    from planners import SolverOptions
    from planners.controller import run_plans
    from planners.tasks import plan_instance, upper_bound

    tasks = list(envs.TASKS) if args.task == "all" else [envs.canonical_task_name(args.task)]
    seeds = _parse_seeds(args.instances)
    options = SolverOptions(method=args.method)
    version = _version()
    with BestKnownStore(args.store) as store:
        for task in tasks:
            instances = [envs.make_instance(task, s) for s in seeds]
            began = time.perf_counter()
            plans, bounds, solver_s = [], [], []
            for inst in tqdm(instances, desc=f"{task}: planning", unit="map", leave=False,
                             disable=not sys.stderr.isatty()):
                plan = plan_instance(inst, options=options if task != "ColourMatch" else None)
                plans.append(plan)
                solver_s.append(plan.runtime_s)
                bounds.append(upper_bound(inst)[0])
            results = run_plans(instances, plans)
            returns = np.array([r.episode_return for r in results])
            bounds = np.array(bounds)
            if np.any(returns > bounds + 1e-9):
                raise RuntimeError("a return exceeded its certified upper bound: the bound is unsound")
            new_best = 0
            for inst, plan, result, bound in zip(instances, plans, results, bounds):
                store.set_upper_bound(task, inst.seed, float(bound))
                new_best += store.offer(
                    task, inst.seed, result.episode_return, method=f"planner-{plan.method}+scripted",
                    version=version, plan=plan.to_dict(),
                )
            elapsed = time.perf_counter() - began
            print(f"\n{task} ({len(instances)} maps, planner {options.method if task != 'ColourMatch' else 'exact'})")
            print("| mean return | mean upper bound | mean return / bound | success | solver ms (median, max) | new best | total s |")
            print("|---|---|---|---|---|---|---|")
            print(
                f"| {returns.mean():.3f} | {bounds.mean():.3f} | {np.mean(returns / bounds):.3f} | "
                f"{np.mean([r.success for r in results]):.2f} | {1e3 * np.median(solver_s):.1f}, "
                f"{1e3 * np.max(solver_s):.1f} | {new_best} | {elapsed:.1f} |"
            )
    print(f"\nbest-known scores: {args.store}")
    return 0


def _plan(args: argparse.Namespace) -> int:
    """Solve a TSPLIB or TSPTW file and print the tour."""
    from planners import SolverOptions, TSPProblem, solve
    from planners.files import read_problem

    problem = read_problem(args.file)
    plan = solve(problem, SolverOptions(method=args.method, time_limit_s=args.time_limit))
    # TSPLIB numbers its nodes from 1; the TSPTW format's depot is node 0.
    base = 1 if isinstance(problem, TSPProblem) else 0
    out = plan.to_dict()
    out["tour"] = [i + base for i in plan.tour]
    out["order"] = [i + base for i in plan.order]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{problem.name or args.file}: cost {plan.cost:g} ({plan.objective}), "
              f"{'optimal' if plan.optimal else 'not proven optimal'}, {plan.method}, {plan.runtime_s:.3f} s")
        print("tour:", " ".join(str(i) for i in out["tour"]))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    """Evaluate a policy on an instance set; record every episode and offer it to the best-known."""
    import envs
    from evaluation.runner import evaluate
    from evaluation.store import BestKnownStore

    tasks = list(envs.TASKS) if args.task == "all" else [envs.canonical_task_name(args.task)]
    with BestKnownStore(args.store) as store:
        for task in tasks:
            result = evaluate(
                args.policy, task, seeds=_parse_seeds(args.instances), episodes=args.episodes,
                seed=args.seed, store=store, method=args.method, train_seed=args.train_seed,
                version=_version(),
            )
            print(
                f"{result.method} on {task}: {result.returns.size} episodes, mean return "
                f"{result.returns.mean():.3f} (γ 0.99: {result.returns_099.mean():.3f}), success "
                f"{result.success.mean():.2f}, {result.new_best} new best-known scores"
            )
    print(f"episodes recorded in {args.store}")
    return 0


def _report(args: argparse.Namespace) -> int:
    """Write index.md with tables and figures from everything in the store."""
    from evaluation.report import write_report
    from evaluation.store import BestKnownStore

    if not Path(args.store).exists():
        raise ValueError(f"no store at {args.store}: run 'combrl solve' or 'combrl evaluate' first")
    with BestKnownStore(args.store) as store:
        index = write_report(store, args.out, runs=args.runs if Path(args.runs).is_dir() else None)
    print(f"report written: {index}")
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("combrl")
    except PackageNotFoundError:
        return "unknown"


def _instance(args: argparse.Namespace) -> int:
    import envs

    inst = envs.make_instance(args.task, args.seed)
    print(json.dumps(inst.to_dict(), indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="combrl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("train", help="train PPO / PPO-VD (see: combrl train --help)", add_help=False)
    demo = sub.add_parser("demo", help="run one scripted episode per task and write PNGs")
    demo.add_argument("--out", default="results/demo", help="folder for the pictures")
    demo.set_defaults(func=_demo)
    solve = sub.add_parser("solve", help="best-known scores: plan, bound and drive every instance")
    solve.add_argument("--task", default="all", help="pointtsp, timedtsp, colourmatch or all")
    solve.add_argument("--instances", default="eval", help="'eval' (the 100 evaluation maps) or seeds like 1,2,10-19")
    solve.add_argument("--method", default="exact", choices=["exact", "ortools"], help="TSP backend")
    solve.add_argument("--store", default="results/best_known.sqlite", help="best-known SQLite file")
    solve.set_defaults(func=_solve)
    plan = sub.add_parser("plan", help="solve a TSPLIB .tsp or TSPTW (Lopez-Ibanez-Blum) file")
    plan.add_argument("file")
    plan.add_argument("--method", default="exact", choices=["exact", "ortools", "python-tsp", "python-tsp-heuristic"])
    plan.add_argument("--time-limit", type=float, default=5.0, help="seconds, for OR-Tools and heuristics")
    plan.add_argument("--json", action="store_true", help="print the plan as JSON")
    plan.set_defaults(func=_plan)
    ev = sub.add_parser("evaluate", help="evaluate a policy on the evaluation maps, record every episode")
    ev.add_argument("--policy", required=True, help="scripted, random, package.module:factory (or a checkpoint)")
    ev.add_argument("--task", default="all", help="pointtsp, timedtsp, colourmatch or all")
    ev.add_argument("--episodes", type=int, default=5, help="episodes per map")
    ev.add_argument("--instances", default="eval", help="'eval' or seeds like 1,2,10-19")
    ev.add_argument("--seed", type=int, default=0, help="seeds the envs and the policy")
    ev.add_argument("--method", default=None, help="name in tables (default: from the policy)")
    ev.add_argument("--train-seed", type=int, default=0, help="training seed of a learned policy")
    ev.add_argument("--store", default="results/best_known.sqlite")
    ev.set_defaults(func=_evaluate)
    rep = sub.add_parser("report", help="write tables and figures from the store")
    rep.add_argument("--out", default="results/report", help="folder for index.md and figures")
    rep.add_argument("--store", default="results/best_known.sqlite")
    rep.add_argument("--runs", default="runs", help="training runs folder (for learning curves)")
    rep.set_defaults(func=_report)
    inst = sub.add_parser("instance", help="print an instance as JSON")
    inst.add_argument("task", help="pointtsp, timedtsp or colourmatch")
    inst.add_argument("seed", type=int)
    inst.set_defaults(func=_instance)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["train"]:  # its flags are generated from the training dataclasses by tyro
        from rl.cli import main as train_main

        return train_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, RuntimeError, OSError) as error:
        print(f"combrl {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
