"""Ship the studies' points with the package: every evaluation episode of the reference learner's
study (``benchmarks/results/study_store_<task>*.sqlite``) as ``evaluation/data/study_scores.json.gz``, so that
``combrl report`` shows them beside a user's methods (``--compare studies``) with the same statistics.

One entry per (task, method at frames, training seed): the study CSV's provenance (learner,
network, preset, version) and the return of every episode on the 100 evaluation maps. The study
writes it again whenever it records a point.

    python benchmarks/ship_study_scores.py
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import re
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.evaluation import BestKnownStore
from combrl.evaluation.statistics import bootstrap_ci

RESULTS = Path(__file__).resolve().parent / "results"
OUT = Path(__file__).resolve().parents[1] / "evaluation" / "data" / "study_scores.json.gz"
POINT = re.compile(r"^(?P<method>.+)@(?P<frames>\d+)(?:\[(?P<high>[\w-]+)\])?$")


def study_store(folder: Path, task: str, high_level: bool = False, method: str = "") -> Path:
    """The study store of ``task`` in ``folder``: the points' episodes; (``high_level``) a
    Zone-goals point's episodes under rule-based high levels; or, for a ``method`` with overrides
    (``ppo-0.99+init=pytorch``: an ablation, ``learner`` ``custom``), the ablations' own file.
    One file per task and kind keeps each a few MB."""
    kind = "_high_level" if high_level else "_ablation" if "+" in method else ""
    return folder / f"study_store_{task}{kind}.sqlite"


def point_scores(
    folder: Path, task: str, method: str, frames: int | str, seeds: Iterable[int | str]
) -> tuple[list[int], np.ndarray] | None:
    """The returns of ``method``'s study point at ``frames`` for those of the training ``seeds``
    that have it, from the study stores in ``folder``: those seeds, and ``[seed, map, episode]`` in
    seed and map order (the shape :func:`~combrl.evaluation.statistics.bootstrap_ci` takes); None
    where no seed has it or the seeds' maps or episodes differ (a point still being recorded)."""
    seeds = {int(s) for s in seeds}
    with BestKnownStore(study_store(folder, task, method=method)) as store:
        episodes = [e for e in store.episodes(method=f"{method}@{frames}", task=task) if e.train_seed in seeds]
    by_seed: dict[int, dict[int, list[float]]] = {}
    for e in episodes:
        by_seed.setdefault(e.train_seed, {}).setdefault(e.instance_seed, []).append(e.episode_return)
    counts = {len(per_map) for maps in by_seed.values() for per_map in maps.values()}
    if not by_seed or len(counts) != 1 or len({len(m) for m in by_seed.values()}) != 1:
        return None
    return sorted(by_seed), np.array([[maps[m] for m in sorted(maps)] for _, maps in sorted(by_seed.items())])


def point_summary(
    folder: Path, task: str, method: str, frames: int | str, seeds: Iterable[int | str]
) -> dict[str, str | float | int] | None:
    """A seeds-table row's statistics of :func:`point_scores`: the seeds found, the mean over them
    with a 90 % bootstrap interval over seeds and maps (SPEC §7), and the episodes' count; None
    where :func:`point_scores` has none."""
    measured = point_scores(folder, task, method, frames, seeds)
    if measured is None:
        return None
    found, scores = measured
    interval = bootstrap_ci(scores, rng=0)
    return {
        "seeds": " ".join(map(str, found)),
        "eval_return_mean": float(scores.mean()),
        "ci_low": interval.low,
        "ci_high": interval.high,
        "episodes": int(scores.size),
    }


def _provenance(task: str) -> dict[tuple[str, int, int], dict[str, str]]:
    """The study CSV's row of each reference-learner point, by (method, frames, seed)."""
    name = "learning_study" if task == "PointTSP" else f"learning_study_{task}"
    path = RESULTS / f"{name}.csv"
    if not path.exists():
        return {}
    with path.open() as handle:
        rows = [r for r in csv.DictReader(handle) if r.get("learner") == "reference"]
    return {(r["method"], int(r["frames"]), int(r["seed"])): r for r in rows}


def study_points(folder: Path = RESULTS) -> list[dict]:
    """The points of the reference learner's studies, with their per-episode returns: the study
    stores in ``folder``, a task's points and then its high-level ablations."""
    points = []
    for task in envs.TASKS:
        provenance = _provenance(task)
        groups: defaultdict[tuple[str, int], list] = defaultdict(list)
        for path in (study_store(folder, task), study_store(folder, task, high_level=True)):
            if not path.is_file():
                continue
            with BestKnownStore(path, create=False) as store:
                for row in store.episodes(task=task):
                    groups[(row.method, row.train_seed)].append(row)
        for (name, seed), rows in sorted(groups.items()):
            match = POINT.match(name)
            if match is None:
                continue
            method, frames = match["method"], int(match["frames"])
            row = provenance.get((method, frames, seed))
            if row is None:
                continue  # only the reference learner's points, each with its CSV row
            maps = sorted({r.instance_seed for r in rows})
            episodes = sorted({(r.eval_seed, r.episode) for r in rows})
            by_key = {(r.instance_seed, (r.eval_seed, r.episode)): r for r in rows}
            points.append(
                {
                    "task": task,
                    "method": method,
                    "high_level": match["high"] or "learned",
                    "frames": frames,
                    "seed": seed,
                    "learner": row["learner"],
                    "network": row["network"],
                    "preset": row["preset"],
                    "version": row["version"],
                    "instance_seeds": maps,
                    "returns": [[by_key[(i, e)].episode_return for e in episodes] for i in maps],
                    "success": [[bool(by_key[(i, e)].success) for e in episodes] for i in maps],
                }
            )
    return points


def write(out: Path = OUT) -> Path:
    table = {"format": "combrl-study-scores", "version": 1, "points": study_points()}
    data = gzip.compress(json.dumps(table, separators=(",", ":")).encode(), mtime=0)
    return atomic_write(out, data, binary=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    print(f"wrote {write(args.out)}")


if __name__ == "__main__":
    main()
