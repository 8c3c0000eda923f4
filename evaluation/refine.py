"""Raise best-known scores by retiming the store's best episodes (``combrl refine``).

:func:`refine_best_known` takes each map's best-known episode from the store (its recorded
actions), retimes it through the robot model of :mod:`planners.robot.trajectory`, and offers every
faster episode back to the store as method ``trajopt``. Each one has been re-played from its
actions and checked against the map's certified bound first. The store only ever rises, so a run
that finds less changes nothing, and two runs on one store lose nothing.

This module imports torch (through the model), so ``import evaluation`` does not import it.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from combrl import envs
from combrl.planners import Plan
from combrl.planners.robot.optimise import decode_actions, drive_plans, encode_actions
from combrl.planners.robot.trajectory import RETIMED_TASKS, RefineOptions, RobotModel, refine_episode

from .best_known import SoundnessError, _certified_bound, _open_store
from .references import ensure_references, plan_of_record
from .runner import distinct_maps
from .store import DEFAULT_STORE_PATH, BestKnown, BestKnownStore

__all__ = ["REFINED_METHOD", "RefineScores", "format_refine_summary", "refine_best_known"]

REFINED_METHOD = "trajopt"
"""The method name of a retimed episode; its provenance names the episode it was retimed from."""


@dataclasses.dataclass(frozen=True)
class RefineScores:
    """What :func:`refine_best_known` did on one task. Arrays are [I], over the maps retimed."""

    task: str
    seeds: tuple[int, ...]
    """The maps retimed: those whose best-known episode has recorded actions, or a plan that the
    scripted controller drives again to record them."""
    before: np.ndarray
    """The store's best-known return before this run."""
    refined: np.ndarray
    """The best return this run's retiming reached (the incumbent's where it found nothing better)."""
    after: np.ndarray
    """The store's best-known return after this run."""
    bounds: np.ndarray
    skipped: tuple[int, ...]
    """Maps without an episode to retime (no score, or a score recorded with neither actions nor a
    zone order to drive again)."""
    raised: int
    seconds: float
    options: RefineOptions


def refine_best_known(
    tasks: str | Iterable[str] = RETIMED_TASKS,
    seeds: Sequence[int] = envs.EVALUATION_SEEDS,
    *,
    store: BestKnownStore | str | Path = DEFAULT_STORE_PATH,
    version: str = "unknown",
    options: RefineOptions | None = None,
    progress: bool = False,
) -> list[RefineScores]:
    """Retime the best-known episode of each map of ``tasks`` (PointTSP, TimedTSP) and offer what is
    faster to ``store``, map by map as each is done (an interrupted run keeps what it found).
    Raises ``SoundnessError``, recording nothing of that map, if a retimed return exceeds its
    map's certified bound."""
    names = [tasks] if isinstance(tasks, str) else list(tasks)
    names = [envs.canonical_task_name(t) for t in names]
    if not names:
        raise ValueError("no tasks given: name PointTSP, TimedTSP or both")
    if unsupported := [t for t in names if t not in RETIMED_TASKS]:
        raise ValueError(
            f"refine retimes {' and '.join(RETIMED_TASKS)} episodes, not {', '.join(unsupported)} (its episodes "
            "re-enter zones under cooldowns); use 'combrl solve --optimise' for it"
        )
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("no instance seeds given")
    distinct_maps(seeds)
    options = options or RefineOptions()
    summaries = []
    with _open_store(store) as db:
        assert db is not None  # a path or a store was given
        ensure_references(db)
        for task in names:
            began = time.perf_counter()
            chosen: list[BestKnown] = []
            actions: list[np.ndarray | None] = []
            to_drive: dict[int, Plan] = {}  # index into chosen -> the plan a scripted best followed
            skipped = []
            for seed in seeds:
                record = db.get(task, seed)
                if record is None or not isinstance(record.plan, dict):
                    skipped.append(seed)
                elif record.plan.get("actions"):
                    chosen.append(record)
                    actions.append(_stored_actions(record))
                elif _has_zone_order(record, task):
                    to_drive[len(chosen)] = plan_of_record(task, record.plan)
                    chosen.append(record)
                    actions.append(None)
                else:
                    skipped.append(seed)
            if to_drive:
                # A best stored with its plan alone (the scripted baseline): the scripted
                # controller drives that plan again, recording its actions, and the retiming
                # starts from that episode (its return is the replay's, whatever was recorded).
                driven = drive_plans(
                    [envs.make_instance(task, chosen[i].instance_seed) for i in to_drive], list(to_drive.values())
                )
                for i, (_, _, recorded) in zip(to_drive, driven, strict=True):
                    actions[i] = recorded
            model = RobotModel.from_mujoco()
            refined, bounds, raised = [], [], 0
            bar = tqdm(chosen, desc=f"{task}: retiming", unit="map", disable=not (progress and sys.stderr.isatty()))
            for record, acts in zip(bar, actions, strict=True):
                assert acts is not None  # every chosen map has actions now
                instance = envs.make_instance(task, record.instance_seed)
                episode = refine_episode(instance, acts, options, model)
                bound = _certified_bound(instance, db)[0]
                if episode.episode_return > bound + 1e-9:
                    raise SoundnessError(
                        f"{task} map {record.instance_seed}: retimed return {episode.episode_return:.6f} exceeds "
                        f"its certified upper bound {bound:.6f}; the bound is unsound (it was not recorded)"
                    )
                # Offered map by map: an interrupted run keeps what it found.
                if episode.improved:
                    raised += db.offer(
                        task,
                        record.instance_seed,
                        episode.episode_return,
                        method=REFINED_METHOD,
                        version=version,
                        plan={
                            "order": list(episode.order),
                            "actions": encode_actions(episode.actions),
                            "refined_from": {"method": record.method, "return": record.best_return},
                            "model_steps": episode.model_steps,
                            "refine": options.to_dict(),
                        },
                    )
                refined.append(episode.episode_return)
                bounds.append(bound)
            kept = tuple(r.instance_seed for r in chosen)
            summaries.append(
                RefineScores(
                    task=task,
                    seeds=kept,
                    before=np.array([r.best_return for r in chosen], dtype=np.float64),
                    refined=np.array(refined),
                    after=db.best_returns(task, kept),
                    bounds=np.array(bounds),
                    skipped=tuple(skipped),
                    raised=raised,
                    seconds=time.perf_counter() - began,
                    options=options,
                )
            )
    return summaries


def _stored_actions(record: BestKnown) -> np.ndarray:
    """The recorded actions of a best-known episode; a provenance whose ``actions`` is not an
    encoded action array is refused with the map it belongs to."""
    try:
        return decode_actions(record.plan["actions"])
    except ValueError as error:
        raise ValueError(
            f"{record.task} map {record.instance_seed}: the stored episode cannot be retimed: {error}"
        ) from None


def _has_zone_order(record: BestKnown, task: str) -> bool:
    """Whether a best stored without actions names zones of the task to drive again, each once
    (node 0 is the start; a TimedTSP plan may stop short of the last zones)."""
    order = record.plan.get("order") if isinstance(record.plan, dict) else None
    n = envs.task_spec(task).n_zones
    return (
        isinstance(order, list)
        and bool(order)
        and len(set(order)) == len(order)
        and all(isinstance(i, int) and not isinstance(i, bool) and 1 <= i <= n for i in order)
    )


def format_refine_summary(scores: RefineScores) -> str:
    """A Markdown table of one task's :class:`RefineScores` (what ``combrl refine`` prints)."""
    title = f"{scores.task} ({len(scores.seeds)} maps retimed, margin {scores.options.margin} m"
    if scores.skipped:
        title += f"; {len(scores.skipped)} without an episode to retime: {', '.join(map(str, scores.skipped[:5]))}"
        title += ", ..." if len(scores.skipped) > 5 else ""
    if not scores.seeds:
        return title + ")"
    head = (
        "| best-known before | retimed | best-known after | before / bound | after / bound | worst map / bound "
        "| maps raised | total s |"
    )
    fraction = scores.after / scores.bounds
    cells = (
        f"| {scores.before.mean():.3f} | {scores.refined.mean():.3f} | {scores.after.mean():.3f} | "
        f"{(scores.before / scores.bounds).mean():.3f} | {fraction.mean():.3f} | {fraction.min():.3f} | "
        f"{scores.raised} | {scores.seconds:.1f} |"
    )
    return "\n".join([title + ")", head, "|" + "---|" * (head.count("|") - 1), cells])
