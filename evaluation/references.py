"""The best-known references that ship with combrl, and the replay of any best-known episode.

Normalised returns divide by each map's best-known return, so every user should divide by the
best ones without re-running the optimiser. The package carries them as a data file,
``evaluation/data/best_known.json.gz``: per (task, evaluation map) the return, the certified
upper bound, the method, version and date, and the episode's recorded actions (or, for a
scripted episode the optimiser did not beat, its plan). They enter a
user's store on first use (:func:`ensure_references`: scores only rise, bounds only tighten,
once per table), and :func:`replay` plays any stored or shipped best-known episode again in the
env, so that a reference is a return anyone can watch happen, not a number to trust.

``benchmarks/ship_references.py --store results/best_known.sqlite`` writes the data file from a
store (the maintainers' step after an optimiser run; every episode is re-played first).
"""

from __future__ import annotations

import dataclasses
import gzip
import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.planners import Plan
from combrl.planners.robot import replay_actions, run_plans
from combrl.planners.robot.optimise import decode_actions, drive_plans

from .store import BestKnown, BestKnownStore, StoreError

__all__ = [
    "REFERENCES_FILE",
    "Replayed",
    "ensure_references",
    "episode_actions",
    "load_reference_rows",
    "plan_of_record",
    "replay",
    "shipped_references",
    "write_references",
]

REFERENCES_FILE = Path(__file__).with_name("data") / "best_known.json.gz"
FORMAT = "combrl-best-known-references"


@cache
def _load(path: Path) -> tuple[str, tuple[dict[str, Any], ...]]:
    raw = path.read_bytes()
    table = json.loads(gzip.decompress(raw))
    if table.get("format") != FORMAT or not isinstance(table.get("references"), list):
        raise StoreError(f"{path} is not a combrl reference table (format {table.get('format')!r})")
    return hashlib.sha256(raw).hexdigest(), tuple(table["references"])


def shipped_references(path: Path | None = None) -> list[dict[str, Any]]:
    """The shipped records: ``task``, ``instance_seed``, ``best_return``, ``upper_bound``,
    ``method``, ``version``, ``date`` and ``plan`` (the provenance; ``plan["actions"]`` replays
    the episode). Empty when the package has no table. ``path``: default :data:`REFERENCES_FILE`."""
    path = REFERENCES_FILE if path is None else path
    if not path.is_file():
        return []
    return [dict(r) for r in _load(path)[1]]


def ensure_references(store: BestKnownStore, path: Path | None = None) -> int:
    """Load the shipped references (``path``, default :data:`REFERENCES_FILE`) into ``store``
    unless it has loaded this table before. Returns how many of its scores they raised."""
    path = REFERENCES_FILE if path is None else path
    if not path.is_file():
        return 0
    digest, records = _load(path)
    return load_reference_rows(store, records, digest)


def load_reference_rows(store: BestKnownStore, rows: Iterable[Mapping[str, Any]], digest: str) -> int:
    """Load reference rows (as :func:`shipped_references` gives them) into ``store`` once per
    ``digest`` (:meth:`BestKnownStore.load_references`); returns how many scores they raised."""
    return store.load_references(
        (
            {
                "task": r["task"],
                "instance_seed": r["instance_seed"],
                "value": r["best_return"],
                "method": r["method"],
                "version": r["version"],
                "plan": r["plan"],
                "date": r["date"],
                "upper_bound": r.get("upper_bound"),
            }
            for r in rows
        ),
        digest,
    )


@dataclasses.dataclass(frozen=True)
class Replayed:
    """A best-known episode played again: what was recorded and what the env gave now."""

    task: str
    instance_seed: int
    recorded: float
    replayed: float
    success: bool
    method: str
    how: str
    """``actions`` (the recorded action sequence) or ``plan`` (the scripted controller re-drove
    the recorded zone order)."""

    @property
    def matches(self) -> bool:
        return abs(self.replayed - self.recorded) <= 1e-9


def plan_of_record(task: str, provenance: dict[str, Any]) -> Plan:
    """The :class:`Plan` a stored provenance names (its ``order``; cost and method as recorded)."""
    return Plan(
        order=tuple(provenance["order"]),
        cost=float(provenance.get("cost") or 0.0),
        objective=str(provenance.get("objective") or "unknown"),
        optimal=False,
        method=str(provenance.get("method") or "recorded"),
        runtime_s=0.0,
        revisits=task == "ColourMatch",
    )


def replay(task: str, instance_seed: int, record: BestKnown | dict[str, Any]) -> Replayed:
    """Play a best-known record's episode again in a fresh env.

    A record with actions in its provenance (the optimiser's) is re-played action for action; a
    scripted record without them is re-driven from its zone order by the scripted controller
    (the same code gives the same episode; a few shipped records are such, where the optimiser
    found nothing better than the scripted episode). Anything else has nothing to
    replay and raises ``StoreError`` saying so.
    """
    task = envs.canonical_task_name(task)
    fields = dataclasses.asdict(record) if isinstance(record, BestKnown) else dict(record)
    recorded, method, provenance = fields["best_return"], fields["method"], fields["plan"]
    if recorded is None:
        raise StoreError(f"{task} map {instance_seed} has an upper bound but no best-known episode yet")
    instance = envs.make_instance(task, instance_seed)
    if isinstance(provenance, dict) and provenance.get("actions"):
        try:
            [(value, success)] = replay_actions([instance], [decode_actions(provenance["actions"])])
        except ValueError as error:  # not a whole episode: it cannot be the one that scored
            raise StoreError(f"{task} map {instance_seed}: the recorded actions do not re-play: {error}") from None
        how = "actions"
    elif isinstance(provenance, dict) and provenance.get("order") is not None and method == "scripted":
        [episode] = run_plans([instance], [plan_of_record(task, provenance)])
        value, success, how = episode.episode_return, episode.success, "plan"
    else:
        raise StoreError(
            f"{task} map {instance_seed}: its best-known return {recorded} (method {method}) was "
            "recorded without actions or a scripted plan, so there is nothing to replay"
        )
    return Replayed(task, instance_seed, float(recorded), float(value), bool(success), str(method), how)


def episode_actions(task: str, instance_seed: int, record: BestKnown | dict[str, Any]) -> np.ndarray:
    """[T, 2] float32 actions of a best-known record's episode: its recorded actions, or for a
    scripted record without them, the actions of the scripted controller driving its zone order
    again (``planners.drive_plans``). ``StoreError`` where there is neither."""
    task = envs.canonical_task_name(task)
    fields = dataclasses.asdict(record) if isinstance(record, BestKnown) else dict(record)
    provenance = fields["plan"]
    if isinstance(provenance, dict) and provenance.get("actions"):
        try:
            return decode_actions(provenance["actions"])
        except ValueError as error:
            raise StoreError(f"{task} map {instance_seed}: {error}") from None
    if isinstance(provenance, dict) and provenance.get("order") is not None and fields["method"] == "scripted":
        instance = envs.make_instance(task, instance_seed)
        [(_, _, actions)] = drive_plans([instance], [plan_of_record(task, provenance)])
        return actions
    raise StoreError(f"{task} map {instance_seed}: its best-known record has neither actions nor a scripted plan")


def write_references(
    store: BestKnownStore,
    path: Path | None = None,
    tasks: Sequence[str] = tuple(envs.TASKS),
    seeds: Sequence[int] = envs.EVALUATION_SEEDS,
) -> Path:
    """Write the reference table of ``tasks`` x ``seeds`` from ``store`` (atomically).

    Every record must re-play to its return (from its actions, or a scripted record from its
    plan): the table ships only episodes anyone can watch happen. A map without a score, or one
    that does not re-play, is an error naming it (nothing is written).
    """
    references = []
    for task in tasks:
        for seed in seeds:
            record = store.get(task, seed)
            if record is None or record.best_return is None:
                raise StoreError(f"{task} map {seed} has no best-known score in {store.path}: run 'combrl solve' first")
            again = replay(task, seed, record)  # raises where there is nothing to replay
            if not again.matches:
                raise StoreError(f"{task} map {seed}: recorded {again.recorded} but re-played {again.replayed}")
            references.append(
                {
                    "task": task,
                    "instance_seed": seed,
                    "best_return": record.best_return,
                    "upper_bound": record.upper_bound,
                    "method": record.method,
                    "version": record.version,
                    "date": record.date,
                    "plan": record.plan,
                }
            )
    path = REFERENCES_FILE if path is None else path
    payload = gzip.compress(
        json.dumps({"format": FORMAT, "references": references}, sort_keys=True).encode(), 9, mtime=0
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, payload)
    _load.cache_clear()
    return path
