import os
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest

from combrl import envs
from combrl.envs.rendering import draw_instance, save_figure, save_frame


def distinct_colours(image):
    return len(np.unique(image.reshape(-1, image.shape[-1])[:, :3].round(2), axis=0))


@pytest.mark.parametrize("task", list(envs.TASKS))
def test_rgb_array_frames(task, tmp_path):
    env = envs.TaskEnv(task, render_mode="rgb_array", render_size=128)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert distinct_colours(frame) > 10
    path = save_frame(frame, tmp_path / "frame.png")
    assert matplotlib.image.imread(path).shape[:2] == (128, 128)
    env.close()


def test_zone_colours_follow_state():
    env = envs.TaskEnv("PointTSP", render_mode="rgb_array", render_size=64)
    env.reset(seed=0)
    env.render()
    renderer = env._renderer
    before = renderer.zone_colours(env.task_state, 0).copy()
    env.task_state.visited[0, 3] = True  # a view: only for this check
    after = renderer.zone_colours(env.task_state, 0)
    assert not np.array_equal(before[3], after[3]) and np.array_equal(before[4], after[4])


def test_vector_env_renders_every_sub_env():
    env = envs.TaskVectorEnv("ColourMatch", 2, render_mode="rgb_array", render_size=64)
    env.reset(seed=0)
    frames = env.render()
    assert len(frames) == 2 and frames[0].shape == (64, 64, 3)


def test_top_down_drawing(tmp_path):
    inst = envs.make_instance("TimedTSP", 1_000_000)
    fig, ax = plt.subplots(figsize=(4, 4), dpi=50)
    path = np.cumsum(np.full((50, 2), 0.02), axis=0) + inst.robot_xy
    draw_instance(inst, ax, trajectories={"policy": path}, order=range(15))
    out = save_figure(fig, tmp_path / "drawing.png")
    plt.close(fig)
    image = matplotlib.image.imread(out)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert distinct_colours(image) > 5


def test_render_works_headless_with_nothing_set_and_leaves_the_environment_alone():
    # A new user's machine: no display, no MUJOCO_GL. MuJoCo alone would pick GLFW and fail; the
    # renderer finds an offscreen backend itself and leaves os.environ as it found it.
    code = (
        "import os, gymnasium, combrl.envs\n"
        "from mujoco.rendering.classic import gl_context\n"
        "chosen, before = gl_context.GLContext, dict(os.environ)\n"
        "env = gymnasium.make('combrl/PointTSP-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "frame = env.render()\n"
        "assert frame.shape == (480, 480, 3) and frame.std() > 10, (frame.shape, frame.std())\n"
        "assert dict(os.environ) == before, set(os.environ.items()) ^ set(before.items())\n"
        "assert gl_context.GLContext is chosen  # MuJoCo's own choice is put back\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
