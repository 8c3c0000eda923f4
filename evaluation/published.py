"""Published scores to read a user's results against: the paper's reported means (Table 1).

They are reference rows, never runs: they hold a mean only (no per-episode data exists for them),
they are not in any store, so they set no best-known score and no "new best", and every table that
shows them labels them with their provenance.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from importlib import resources

from combrl import envs

__all__ = ["PublishedScore", "paper_scores"]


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
