"""Scores to read a user's results against: the paper's reported means (Table 1) and the points of
this toolkit's own studies on the reference learner, with every episode.

They are reference rows, never runs: they are not in any store, so they set no best-known score and
no "new best", and every table that shows them labels them with their provenance. The paper's rows
hold a mean only (no per-episode data exists for them); a study point holds the return of each of
its episodes on the evaluation maps (``data/study_scores.json.gz``, written by
``benchmarks/ship_study_scores.py`` from the study's stores), so it gets the same statistics as a
user's method.
"""

from __future__ import annotations

import dataclasses
import functools
import gzip
import json
from importlib import resources

import numpy as np

from combrl import envs

__all__ = ["PublishedScore", "StudyScore", "paper_scores", "study_scores"]


@dataclasses.dataclass(frozen=True)
class PublishedScore:
    """One method's reported mean return on one task, with where it comes from."""

    method: str
    """The toolkit's preset of the method (``ppo-0.99``, ``zone-goals``, …)."""
    name: str
    """The method as the paper names it."""
    task: str
    mean_return: float
    frames: int
    provenance: str
    """How a table labels the row, e.g. ``paper (reported mean, 100 M frames)``."""


@functools.cache
def _paper_table() -> dict:
    return json.loads(resources.files("combrl.evaluation").joinpath("data/paper_scores.json").read_text("utf-8"))


def paper_scores(task: str) -> list[PublishedScore]:
    """The paper's reported mean return of each of its methods on ``task`` (Table 1; SPEC §7)."""
    task = envs.canonical_task_name(task)
    table = _paper_table()
    frames = int(table["frames"][task])
    label = f"paper (reported mean, {frames // 1_000_000} M frames)"
    return [
        PublishedScore(row["method"], row["name"], task, float(row[task]), frames, label)
        for row in table["scores"]
        if task in row
    ]


@dataclasses.dataclass(frozen=True)
class StudyScore:
    """One point of this toolkit's studies: a method trained to ``frames`` over ``seeds``, every
    episode of its evaluation on the protocol's maps."""

    method: str
    """``<preset>@<frames>``, with ``[<rule>]`` when a rule chose the high level at evaluation."""
    task: str
    frames: int
    seeds: tuple[int, ...]
    learner: str
    network: str
    instance_seeds: tuple[int, ...]
    returns: np.ndarray
    """[seeds, maps, episodes] undiscounted returns."""
    provenance: str


@functools.cache
def _study_table() -> dict:
    data = resources.files("combrl.evaluation").joinpath("data/study_scores.json.gz").read_bytes()
    return json.loads(gzip.decompress(data))


def study_scores(task: str) -> list[StudyScore]:
    """The study points on ``task``, the seeds of one point together (on the maps all of them have)."""
    task = envs.canonical_task_name(task)
    groups: dict[tuple[str, str, int], list[dict]] = {}
    for point in _study_table()["points"]:
        if point["task"] == task:
            groups.setdefault((point["method"], point["high_level"], point["frames"]), []).append(point)
    scores = []
    for (method, high_level, frames), points in sorted(groups.items()):
        points = sorted(points, key=lambda p: p["seed"])
        maps = sorted(set.intersection(*(set(p["instance_seeds"]) for p in points)))
        episodes = min(len(p["returns"][0]) for p in points)
        returns = np.array(
            [[p["returns"][p["instance_seeds"].index(m)][:episodes] for m in maps] for p in points], dtype=np.float64
        )
        seeds = tuple(p["seed"] for p in points)
        label = (
            f"combrl study ({points[0]['learner']} learner, {points[0]['network']}, {frames / 1e6:.2f} M frames, "
            f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))})"
        )
        name = f"{method}@{frames}" + ("" if high_level == "learned" else f"[{high_level}]")
        learner, network = points[0]["learner"], points[0]["network"]
        scores.append(StudyScore(name, task, frames, seeds, learner, network, tuple(maps), returns, label))
    return scores
