"""What a newcomer sees first: the toolkit's best baseline playing each task, as video and pictures.

The baseline is the training-free one that sets the best-known scores (exact planner + scripted
controller, method ``scripted``), not a straw man: its return on the demo map is the one
``combrl solve`` records there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from combrl import envs

from .best_known import BASELINE_METHOD
from .video import record_episode

__all__ = ["DemoEpisode", "demo_baseline"]


@dataclasses.dataclass(frozen=True)
class DemoEpisode:
    """One task's demo episode and the files that show it."""

    task: str
    instance: int
    episode_return: float
    steps: int
    success: bool
    files: tuple[Path, ...]
    """The MP4 video, its last frame (PNG) and the trajectory drawing (PNG)."""


def _last_frame(video: Path) -> np.ndarray:
    import imageio.v2 as imageio

    reader = imageio.get_reader(video, format="FFMPEG")
    frame: np.ndarray | None = None
    with reader:
        for current in reader.iter_data():  # every frame in turn: the last one is wanted
            frame = current
    if frame is None:
        raise RuntimeError(f"{video}: the video has no frames")
    return frame


def demo_baseline(
    out: str | Path,
    *,
    instance: int = envs.EVALUATION_SEEDS[0],
    tasks: Iterable[str] = tuple(envs.TASKS),
    size: int = 480,
    progress: bool = False,
) -> list[DemoEpisode]:
    """For each task, film the baseline on ``instance`` (``<task>.mp4``), save the video's last
    frame (``<task>_frame.png``) and draw the instance with the robot's path
    (``<task>_trajectory.png``), all in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from combrl.envs.rendering import draw_instance, save_figure, save_frame

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shown: list[DemoEpisode] = []
    for name in tasks:  # each filming shows its own bar of steps
        task = envs.canonical_task_name(name)
        stem = task.lower()
        video = record_episode(BASELINE_METHOD, task, instance, out / f"{stem}.mp4", size=size, progress=progress)
        frame = save_frame(_last_frame(video.path), out / f"{stem}_frame.png")
        inst = envs.make_instance(task, instance)
        assert video.trajectory is not None  # record_episode records the robot's path
        fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
        draw_instance(inst, ax, trajectories={BASELINE_METHOD: video.trajectory})
        drawing = save_figure(fig, out / f"{stem}_trajectory.png")
        plt.close(fig)
        shown.append(
            DemoEpisode(
                task=task,
                instance=int(instance),
                episode_return=video.episode_return,
                steps=video.steps,
                success=video.success,
                files=(video.path, frame, drawing),
            )
        )
    return shown
