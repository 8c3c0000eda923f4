"""MP4 videos of single episodes: any evaluation policy on one instance, filmed from the top camera.

The policy spec is resolved exactly as the evaluation runner resolves it (``scripted``,
``random``, a checkpoint path, ``module:callable``) and drives a batched env of one, stepped by
the same episode loop (:func:`envs.play.play_episodes`), so a video shows the episode the
evaluation would play for that instance and seed (for a deterministic policy such as
``scripted``, the same return).

Frames stream into ffmpeg as they are rendered, so memory stays flat over a 2000-step episode.
By default every second env step is filmed (``frame_every=2``) and played at 25 fps, which is
real time (the env runs at 50 steps/s): offscreen rendering dominates the cost, and halving
the frames halves it while the robot's motion stays smooth. The MP4 is encoded into a temporary
file beside ``out`` and renamed over it only when complete.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from combrl import envs
from combrl.envs import rules
from combrl.envs._io import atomic_path
from combrl.envs.play import play_episodes

from .runner import EVAL_GAMMA, policy_env, policy_factory

__all__ = ["VideoResult", "draw_overlay", "overlay_lines", "record_episode"]

STEPS_PER_SECOND = 50
"""Env steps per simulated second (the envs' ``render_fps``)."""


@dataclasses.dataclass(frozen=True)
class VideoResult:
    """What :func:`record_episode` filmed."""

    path: Path
    frames: int
    """Frames in the MP4: the start, every ``frame_every``-th step, and the last step."""
    fps: float
    episode_return: float
    """Undiscounted return of the episode."""
    steps: int
    success: bool
    trajectory: np.ndarray | None = None
    """[steps + 1, 2] the robot's positions over the episode."""


def overlay_lines(state: Any, episode_return: float, next_zone: int | None) -> list[str]:
    """The text a frame carries: the step, the return so far, what is left to do (zones not yet
    entered, or for ColourMatch zones not yet of the target colour) and the next planned zone,
    when the policy follows a plan."""
    if state.colours is not None:
        left = f"zones off colour {int(rules.hamming_distance(state.colours)[0])}"
    else:
        left = f"zones left {int((~state.visited[0]).sum())}"
    lines = [f"step {int(state.t[0])}", f"return {episode_return:.2f}", left]
    if next_zone is not None:
        lines.append(f"next zone {next_zone}")
    return lines


def draw_overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """``frame`` with ``lines`` in a dark box at its top left, legible at any frame size."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    size = max(10, frame.shape[0] // 30)
    try:
        font: Any = ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType sizes: its bitmap font
        font = ImageFont.load_default()
    text = "\n".join(lines)
    left, top, right, bottom = draw.multiline_textbbox((0, 0), text, font=font)
    pad = max(3, size // 3)
    draw.rectangle((0, 0, right - left + 2 * pad, bottom - top + 2 * pad), fill=(0, 0, 0, 150))
    draw.multiline_text((pad - left, pad - top), text, font=font, fill=(255, 255, 255, 255))
    return np.asarray(image)


class _Camera:
    """Wraps a policy for :func:`play_episodes`: acts as the policy does, and after each step
    (the ``observe`` hook, forwarded to the policy's own) hands every ``every``-th frame to
    ``write``, with the overlay (:func:`overlay_lines`) drawn on it unless ``overlay`` is off."""

    def __init__(
        self, policy: Callable, env: Any, write: Callable[[np.ndarray], None], every: int, overlay: bool = True
    ):
        self._policy = policy
        self._observe = getattr(policy, "observe", None)
        self._next_zone = getattr(policy, "next_zone", None)
        self._env = env
        self._write = write
        self._every = every
        self._overlay = overlay
        self.steps = 0
        self.frames = 0
        self.episode_return = 0.0
        self._filmed_step = -1

    def __call__(self, obs: dict, env: Any) -> np.ndarray:
        return self._policy(obs, env)

    def observe(self, info: dict, env: Any, live: np.ndarray) -> None:
        if self._observe is not None:
            self._observe(info, env, live)
        self.steps += 1
        if live[0]:
            self.episode_return += float(info["reward_dense"][0] + info["reward_sparse"][0])
        if self.steps % self._every == 0:
            self.film()

    def film(self) -> None:
        """The current frame, once per step however often it is asked for."""
        if self._filmed_step == self.steps:
            return
        frame = self._env.render()[0]
        state = getattr(self._env, "task_state", None)
        if self._overlay and state is not None:
            next_zone = self._next_zone(0) if self._next_zone is not None else None
            frame = draw_overlay(frame, overlay_lines(state, self.episode_return, next_zone))
        self._write(frame)
        self._filmed_step = self.steps
        self.frames += 1


def record_episode(
    policy: str,
    task: str,
    instance: int,
    out: str | Path,
    *,
    size: int = 480,
    frame_every: int = 2,
    fps: float | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    progress: bool = False,
    overlay: bool = True,
) -> VideoResult:
    """Play one episode of ``task`` on instance seed ``instance`` with ``policy`` and film it.

    Args:
        policy: a spec as for :func:`evaluation.runner.evaluate` (``scripted``, ``random``, the
            path of a checkpoint, ``module:callable``).
        out: the MP4 to write (its folder is created); replaced only once the video is complete.
        size: frame width and height in pixels (even, at least 16: H.264's 4:2:0 needs even sides).
        frame_every: film every this many env steps (the first and the last state always).
        fps: playback rate; ``None`` plays in real time (50 / ``frame_every``).
        seed: seeds the env and the policy, as the evaluation's ``seed`` does.
        max_steps: end the episode (truncated) after this many steps; ``None``: the full 2000.
        progress: show a bar of the steps filmed, on a terminal.
        overlay: draw the step, the return so far, what is left and the next planned zone (for a
            policy that follows a plan) on every frame.

    Returns the video's path, frame count and rate, and the episode's return, length and success.
    """
    import imageio.v2 as imageio  # imported here: only videos need it, and it loads slowly

    task = envs.canonical_task_name(task)
    if size < 16 or size % 2:
        raise ValueError(f"size must be an even number of pixels >= 16, got {size}")
    if frame_every < 1:
        raise ValueError(f"frame_every must be >= 1, got {frame_every}")
    fps = STEPS_PER_SECOND / frame_every if fps is None else float(fps)
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    factory, _ = policy_factory(policy, task)
    env = policy_env(factory, task, 1, render_mode="rgb_array", render_size=size, max_episode_steps=max_steps)
    try:
        obs, _ = env.reset(seed=seed, options={"instances": [int(instance)]})
        with atomic_path(out, suffix=".mp4") as tmp:
            # macro_block_size=2: sizes need only be even, not padded up to multiples of 16.
            writer = imageio.get_writer(
                tmp,
                format="FFMPEG",
                mode="I",
                fps=fps,
                codec="libx264",
                pixelformat="yuv420p",
                macro_block_size=2,
                ffmpeg_log_level="error",
            )
            try:
                camera = _Camera(factory(env, seed), env, writer.append_data, frame_every, overlay)
                camera.film()  # the start
                [record] = play_episodes(
                    env,
                    camera,
                    obs,
                    gamma=EVAL_GAMMA,
                    record_trajectories=True,
                    progress=f"filming {task}" if progress else None,
                )
                camera.film()  # the end, unless its step was filmed already
            finally:
                writer.close()  # also on errors: ffmpeg must exit before the temp file goes
    finally:
        env.close()
    return VideoResult(
        path=Path(out),
        frames=camera.frames,
        fps=fps,
        episode_return=record.episode_return,
        steps=record.steps,
        success=record.success,
        trajectory=record.trajectory,
    )
