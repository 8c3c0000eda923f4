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


def _instance(args: argparse.Namespace) -> int:
    import envs

    inst = envs.make_instance(args.task, args.seed)
    print(json.dumps(inst.to_dict(), indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="combrl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run one scripted episode per task and write PNGs")
    demo.add_argument("--out", default="results/demo", help="folder for the pictures")
    demo.set_defaults(func=_demo)
    inst = sub.add_parser("instance", help="print an instance as JSON")
    inst.add_argument("task", help="pointtsp, timedtsp or colourmatch")
    inst.add_argument("seed", type=int)
    inst.set_defaults(func=_instance)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, RuntimeError) as error:
        print(f"combrl {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
