"""evaluation.video: one episode filmed to MP4, the same episode the evaluation plays."""

import imageio.v3 as iio
import numpy as np
import pytest

from combrl.evaluation.runner import PolicyError, evaluate
from combrl.evaluation.video import VideoResult, record_episode

MAP = 1_000_000


def still(env):
    """A policy factory (spec ``tests.evaluation.test_video:still``): never moves."""
    return lambda obs, env: np.zeros((env.num_envs, 2))


class _Breaks:
    def __init__(self):
        self.calls = 0

    def __call__(self, obs, env):
        self.calls += 1
        if self.calls > 5:
            raise RuntimeError("policy crashed")
        return np.zeros((env.num_envs, 2))


def breaks(env):
    """A policy factory whose policy raises on its sixth step."""
    return _Breaks()


def frames_of(path):
    return iio.imread(path, plugin="FFMPEG")


def test_a_short_scripted_clip(tmp_path):
    result = record_episode(
        "scripted", "PointTSP", MAP, tmp_path / "clips" / "tsp.mp4", size=64, max_steps=40, frame_every=2
    )
    assert isinstance(result, VideoResult) and result.path == tmp_path / "clips" / "tsp.mp4"
    assert result.steps == 40 and not result.success  # truncated by max_steps
    assert result.frames == 1 + 40 // 2 and result.fps == 25.0  # the start + every 2nd step; real time
    video = frames_of(result.path)
    assert video.shape == (result.frames, 64, 64, 3) and video.dtype == np.uint8
    assert iio.immeta(result.path, plugin="FFMPEG")["fps"] == 25.0
    assert [p.name for p in result.path.parent.iterdir()] == ["tsp.mp4"]  # no temporary left


def test_the_robot_moves_in_the_video_and_not_when_the_policy_stands_still(tmp_path):
    def change(path):
        video = frames_of(path).astype(np.int16)
        return np.abs(video[-1] - video[0]).max(axis=-1)  # [H, W] per-pixel change, start to end

    moving = record_episode(
        "scripted", "PointTSP", MAP, tmp_path / "moving.mp4", size=128, max_steps=100, frame_every=10, overlay=False
    )
    standing = record_episode(
        "tests.evaluation.test_video:still",
        "PointTSP",
        MAP,
        tmp_path / "still.mp4",
        size=128,
        max_steps=100,
        frame_every=10,
        overlay=False,  # its step counter would change pixels where nothing moves
    )
    assert moving.frames == standing.frames == 11
    # The codec's noise changes pixels a little; a robot that drives off changes some a lot.
    assert (change(moving.path) > 60).sum() >= 30  # about 85 pixels at this size
    assert (change(standing.path) > 60).sum() == 0


@pytest.mark.parametrize("task", ["PointTSP", "ColourMatch"])  # TSP and colour plan followers
def test_the_filmed_episode_is_the_evaluations_episode(tmp_path, task):
    # Filming must not change what the policy does (ColourMatch's plan follower needs its
    # observe hook): the full scripted episode, rarely filmed.
    result = record_episode("scripted", task, MAP, tmp_path / "full.mp4", size=32, frame_every=400)
    evaluation = evaluate("scripted", task, seeds=[MAP], episodes=1)
    assert result.episode_return == evaluation.returns[0, 0] > 10
    assert result.steps == evaluation.lengths[0, 0] and result.success == evaluation.success[0, 0]
    # Steps 0, 400, 800 and the last one (not a multiple of 400).
    assert result.steps % 400 and result.frames == 2 + result.steps // 400
    assert len(frames_of(result.path)) == result.frames


def test_a_failure_keeps_the_old_video_and_leaves_no_temporary(tmp_path):
    out = tmp_path / "clip.mp4"
    out.write_bytes(b"the old video")
    with pytest.raises(PolicyError, match="raised RuntimeError: policy crashed"):
        record_episode("tests.evaluation.test_video:breaks", "PointTSP", MAP, out, size=32)
    with pytest.raises(PolicyError):
        record_episode("no-such-policy", "PointTSP", MAP, out, size=32)
    with pytest.raises(ValueError, match="even"):
        record_episode("random", "PointTSP", MAP, out, size=33)
    assert out.read_bytes() == b"the old video"
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]


def test_the_overlay_reads_the_episode_and_covers_only_its_corner(tmp_path):
    from combrl import envs
    from combrl.evaluation.video import overlay_lines

    env = envs.TaskVectorEnv("PointTSP", 1)
    env.reset(options={"instances": [MAP]})
    assert overlay_lines(env.task_state, 0.0, 4) == ["step 0", "return 0.00", "zones left 15", "next zone 4"]
    env.close()
    env = envs.TaskVectorEnv("ColourMatch", 1)
    env.reset(options={"instances": [MAP]})
    lines = overlay_lines(env.task_state, 1.5, None)
    assert lines[:2] == ["step 0", "return 1.50"] and lines[2].startswith("zones off colour ") and len(lines) == 3
    env.close()

    kw = dict(size=128, max_steps=60, frame_every=30)
    plain = frames_of(record_episode("scripted", "PointTSP", MAP, tmp_path / "plain.mp4", overlay=False, **kw).path)
    shown = frames_of(record_episode("scripted", "PointTSP", MAP, tmp_path / "shown.mp4", **kw).path)
    changed = np.abs(shown.astype(np.int16) - plain.astype(np.int16)).max(axis=(0, -1)) > 60  # [H, W]
    rows, cols = np.nonzero(changed)
    assert len(rows) > 50  # the text is there
    assert rows.max() < 128 * 0.6 and cols.max() < 128 * 0.75  # and only in the top-left box
