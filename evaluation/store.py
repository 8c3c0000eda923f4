"""Best-known score store: one SQLite file holding, per (task, instance seed), the
highest return any method has reached and the tightest certified upper bound.

Learners, planners and benchmark scripts all report into the same file, often from
several processes at once, so every write is a single atomic SQLite statement or
one ``BEGIN IMMEDIATE`` transaction, and the file runs in WAL mode with a busy
timeout so that writers queue instead of failing.

Two invariants hold for every row:

* ``best_return`` never decreases; its provenance (method, version, plan, date)
  always describes the run that achieved it.
* ``upper_bound`` never increases: a new bound is kept only if it is tighter.

The two are independent: a bound may be recorded before any score exists, in which
case the row's score fields are ``None``.

This module holds those rules (and the episodes' keys and the exports); the file's format, the
connection and the one write transaction are the SQLite layer's, :mod:`combrl.evaluation._sqlite`.
"""

from __future__ import annotations

import csv
import json
import math
import operator
import os
import sqlite3
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from ._sqlite import (
    APPLICATION_ID,
    BEST_KNOWN_COLUMNS,
    EPISODE_COLUMNS,
    REFERENCES_SCHEMA,
    SCHEMA_VERSION,
    TRACES_SCHEMA,
    StoreError,
    has_table,
    open_store,
    rollback,
    translate_errors,
    write_transaction,
)

__all__ = [
    "APPLICATION_ID",
    "DEFAULT_STORE_PATH",
    "SCHEMA_VERSION",
    "BestKnown",
    "BestKnownStore",
    "EpisodeRow",
    "Recorded",
    "StoreError",
]

DEFAULT_STORE_PATH = Path("results/best_known.sqlite")

_EPISODE_KEY = ("method", "train_seed", "task", "instance_seed", "eval_seed", "episode")
_EPISODE_POLICY_SQL = "SELECT policy_id FROM episodes WHERE " + " AND ".join(f"{c} = ?" for c in _EPISODE_KEY)
_RECORD_TRACE_SQL = "INSERT OR REPLACE INTO episode_traces VALUES (?, ?, ?, ?, ?, ?, ?, ?)"
_DROP_TRACE_SQL = (
    "DELETE FROM episode_traces WHERE method = ? AND train_seed = ? AND task = ? AND instance_seed = ? "
    "AND eval_seed = ? AND episode = ?"
)
_RECORD_EPISODE_SQL = f"""
INSERT OR REPLACE INTO episodes ({", ".join(EPISODE_COLUMNS)})
VALUES ({", ".join("?" * len(EPISODE_COLUMNS))})
"""


# One statement, so the compare and the write cannot be split by another writer.
# ``changes()`` is 1 exactly when the row was inserted or the WHERE let the update
# through, i.e. when the offered value became the new best.
def _refuse_above_bound(conn: sqlite3.Connection, row: tuple) -> None:
    """Raise ``StoreError`` if the offered return (row[2]) exceeds the map's stored upper bound."""
    task, seed, value = row[0], row[1], row[2]
    stored = conn.execute(
        "SELECT upper_bound FROM best_known WHERE task = ? AND instance_seed = ?", (task, seed)
    ).fetchone()
    if stored is not None and stored[0] is not None and value > stored[0] + 1e-9:
        raise StoreError(
            f"{task} map {seed}: return {value} exceeds the certified upper bound {stored[0]} stored for it; "
            "a bound holds for every episode, so the bound or the return is wrong (nothing was recorded)"
        )


_OFFER_SQL = """
INSERT INTO best_known (task, instance_seed, best_return, method, version, plan, date)
VALUES (?, ?, ?, ?, ?, ?, ?)
ON CONFLICT (task, instance_seed) DO UPDATE SET
    best_return = excluded.best_return,
    method      = excluded.method,
    version     = excluded.version,
    plan        = excluded.plan,
    date        = excluded.date
WHERE best_known.best_return IS NULL OR excluded.best_return > best_known.best_return
"""

# Touches upper_bound only, so it never disturbs the score or its provenance.
_BOUND_SQL = """
INSERT INTO best_known (task, instance_seed, upper_bound)
VALUES (?, ?, ?)
ON CONFLICT (task, instance_seed) DO UPDATE SET
    upper_bound = excluded.upper_bound
WHERE best_known.upper_bound IS NULL OR excluded.upper_bound < best_known.upper_bound
"""


@dataclass(frozen=True)
class BestKnown:
    """One row of the store.

    ``best_return`` and its provenance are ``None`` when only an upper bound has been
    recorded for the instance; ``upper_bound`` is ``None`` when no bound is known.
    ``plan`` is the decoded JSON value that was offered with the best score.
    ``date`` is an ISO-8601 timestamp in UTC.
    """

    task: str
    instance_seed: int
    best_return: float | None
    method: str | None
    version: str | None
    plan: Any
    date: str | None
    upper_bound: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class EpisodeRow:
    """One evaluation episode as stored: who played (method, training seed, policy id),
    where (task, instance seed), in which evaluation (its seed, the episode's index on that
    map), and what happened."""

    method: str
    train_seed: int
    task: str
    instance_seed: int
    episode: int
    """Index of the episode among the evaluation's episodes on this map (0 … E - 1)."""
    policy_id: str
    episode_return: float
    """Undiscounted return."""
    return_099: float
    """Return under γ_eval = 0.99."""
    length: int
    success: bool
    entries: tuple[int, ...] = ()
    """The env step at which the i-th zone change happened."""
    set_best: bool = False
    """Whether this episode raised the instance's best-known score when it was recorded."""
    date: str | None = None
    eval_seed: int = 0
    """The seed of the evaluation that played it (envs and policy)."""
    path: np.ndarray | None = field(default=None, compare=False, repr=False)
    """The robot's path, [length + 1, 2] (x, y) in metres, where the evaluation recorded it (the
    episodes on its first map); None otherwise."""
    rewards: np.ndarray | None = field(default=None, compare=False, repr=False)
    """The reward at each step, [length], where the evaluation recorded it; None otherwise."""


@dataclass(frozen=True)
class Recorded:
    """What :meth:`BestKnownStore.record_episodes` did: rows new to the store, and rows of
    the same evaluation (same method, seeds, map and episode index) that it replaced."""

    added: int
    replaced: int

    @property
    def written(self) -> int:
        return self.added + self.replaced


class BestKnownStore:
    """The best-known scores in one SQLite file (created with its folder if missing).

    Safe to open from several processes at once. Use as a context manager, or call
    :meth:`close` when done.
    """

    def __init__(self, path: str | os.PathLike[str] = DEFAULT_STORE_PATH, *, create: bool = True) -> None:
        """``create=False``: open an existing store only (to read it); a missing or empty file
        is refused rather than made into a store."""
        self.path = Path(path)
        self._connection: sqlite3.Connection | None = None
        if not create and not (self.path.is_file() and self.path.stat().st_size > 0):
            state = "is empty" if self.path.is_file() else "does not exist"
            raise StoreError(
                f"the best-known store {self.path} {state}: run 'combrl solve' or 'combrl evaluate' "
                "to fill one, or pass the path of an existing store"
            )
        self._connection = open_store(self.path)

    # ----------------------------------------------------------------- lifecycle

    def close(self) -> None:
        """Close the connection; further use raises StoreError. Closing twice is fine."""
        if self._connection is not None:
            self._connection.close()
            self._connection = None

    def __enter__(self) -> BestKnownStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._connection is None else "open"
        return f"BestKnownStore({str(self.path)!r}, {state})"

    @property
    def _conn(self) -> sqlite3.Connection:
        if self._connection is None:
            raise StoreError(f"the best-known store {self.path} is closed; open a new BestKnownStore")
        return self._connection

    # -------------------------------------------------------------------- writes

    def offer(
        self,
        task: str,
        instance_seed: int,
        value: float,
        *,
        method: str,
        version: str,
        plan: Any = None,
        date: datetime | str | None = None,
    ) -> bool:
        """Record ``value`` if it beats the stored best (or none is stored).

        Returns True when it became the new best. Equal values do not replace the
        stored one, so the first run to reach a score keeps the credit.
        ``plan`` must be JSON-serialisable (numpy arrays and scalars are converted);
        ``date`` defaults to now and must carry a time zone if given.
        """
        return (
            self.offer_many(
                [
                    {
                        "task": task,
                        "instance_seed": instance_seed,
                        "value": value,
                        "method": method,
                        "version": version,
                        "plan": plan,
                        "date": date,
                    }
                ]
            )
            == 1
        )

    def offer_many(self, records: Iterable[Mapping[str, Any]]) -> int:
        """Offer several scores in one transaction; returns how many became new bests.

        Each record is a mapping with the arguments of :meth:`offer` as keys (``task``,
        ``instance_seed``, ``value``, ``method``, ``version``, optional ``plan`` and
        ``date``). All records are validated before anything is written, so one bad
        record leaves the store unchanged. A return above the map's stored certified upper
        bound is refused (``StoreError``, nothing written): a bound is a proof, so one of the two
        is wrong, and a report would otherwise normalise by a bound that a score beats.
        """
        rows = [_record_row(record, f"record {i}") for i, record in enumerate(records)]
        if not rows:
            return 0
        conn = self._conn
        with translate_errors(self.path):
            with write_transaction(conn):
                for row in rows:
                    _refuse_above_bound(conn, row)
                improved = sum(conn.execute(_OFFER_SQL, row).rowcount for row in rows)
        return improved

    def load_references(self, records: Iterable[Mapping[str, Any]], digest: str) -> int:
        """Offer a table of references (records as for :meth:`offer_many`, each with an optional
        ``upper_bound``) once: a table whose ``digest`` this store has loaded before is skipped.

        One transaction: scores only rise, bounds only tighten, and the digest is noted with
        them, so two processes loading the same table at once load it once. Returns how many
        scores became new bests (0 when skipped).
        """
        rows, bounds = [], []
        for i, record in enumerate(records):
            rows.append(_record_row(record, f"reference {i}"))
            if record.get("upper_bound") is not None:
                bound = record["upper_bound"]
                try:
                    bounds.append((rows[-1][0], rows[-1][1], _check_finite(bound, "upper_bound")))
                except (TypeError, ValueError) as err:
                    raise type(err)(f"reference {i}: {err}") from None
                if bound < rows[-1][2] - 1e-9:
                    raise ValueError(f"reference {i}: its return {rows[-1][2]} exceeds its own upper bound {bound}")
        digest = _check_text(digest, "digest")
        conn = self._conn
        with translate_errors(self.path):
            # Loaded already (every later use): a read, no write lock taken.
            if (
                has_table(conn, "loaded_references")
                and conn.execute("SELECT 1 FROM loaded_references WHERE digest = ?", (digest,)).fetchone()
            ):
                return 0
            with write_transaction(conn):
                # A table of its own, made on first use: files written before it existed
                # stay valid stores (the layout check covers the two score tables only).
                conn.execute(REFERENCES_SCHEMA)
                if conn.execute("SELECT 1 FROM loaded_references WHERE digest = ?", (digest,)).fetchone():
                    rollback(conn)
                    return 0
                improved = sum(conn.execute(_OFFER_SQL, row).rowcount for row in rows)
                for bound in bounds:
                    conn.execute(_BOUND_SQL, bound)
                conn.execute("INSERT INTO loaded_references VALUES (?, ?)", (digest, _utc_iso(None)))
        return improved

    def set_upper_bound(self, task: str, instance_seed: int, bound: float) -> bool:
        """Record a certified upper bound on the return; keeps the minimum ever given.

        Returns True when ``bound`` is tighter than the stored one (or none was stored). A bound
        below the best return already recorded is refused with a ``ValueError``: a return that
        happened disproves it, and storing it would make that return look impossible.
        """
        row = (_check_task(task), _check_seed(instance_seed), _check_finite(bound, "bound"))
        conn = self._conn
        with translate_errors(self.path):
            with write_transaction(conn):  # the check and the write see the same row
                known = conn.execute(
                    "SELECT best_return FROM best_known WHERE task = ? AND instance_seed = ?", row[:2]
                ).fetchone()
                if known is not None and known[0] is not None and row[2] < known[0] - 1e-9:
                    raise ValueError(
                        f"{row[0]} map {row[1]}: upper bound {row[2]} is below the recorded return "
                        f"{known[0]}, so it is not a bound (nothing was written)"
                    )
                changed = conn.execute(_BOUND_SQL, row).rowcount == 1
        return changed

    # --------------------------------------------------------------------- reads

    def get(self, task: str, instance_seed: int) -> BestKnown | None:
        """The row for one instance, or None if nothing was ever recorded for it."""
        with translate_errors(self.path):
            row = self._conn.execute(
                f"SELECT {', '.join(BEST_KNOWN_COLUMNS)} FROM best_known WHERE task = ? AND instance_seed = ?",
                (_check_task(task), _check_seed(instance_seed)),
            ).fetchone()
        return None if row is None else _to_record(row)

    def best_returns(self, task: str, seeds: Iterable[int]) -> np.ndarray:
        """Best returns for ``seeds`` in the given order as float64; nan where none is known."""
        seeds = [_check_seed(s) for s in seeds]
        with translate_errors(self.path):
            known = dict(
                self._conn.execute(
                    "SELECT instance_seed, best_return FROM best_known WHERE task = ? AND best_return IS NOT NULL",
                    (_check_task(task),),
                ).fetchall()
            )
        return np.array([known.get(s, math.nan) for s in seeds], dtype=np.float64)

    def all(self, task: str | None = None) -> list[BestKnown]:
        """Every row (or those of one task), ordered by task, then instance seed."""
        query = f"SELECT {', '.join(BEST_KNOWN_COLUMNS)} FROM best_known"
        params: tuple[Any, ...] = ()
        if task is not None:
            query += " WHERE task = ?"
            params = (_check_task(task),)
        query += " ORDER BY task, instance_seed"
        with translate_errors(self.path):
            rows = self._conn.execute(query, params).fetchall()
        return [_to_record(row) for row in rows]

    # ------------------------------------------------------------------ episodes

    def record_episodes(self, episodes: Iterable[EpisodeRow]) -> Recorded:
        """Store evaluation episodes in one transaction. An episode is keyed by method,
        training seed, task, map, evaluation seed and episode index: another evaluation seed
        adds rows, and only the same evaluation run again (the same ``policy_id``) replaces its
        own rows; rows of another policy under the same key are a ``StoreError``, nothing
        written. Returns how many rows were added and replaced."""
        episodes = list(episodes)
        rows = []
        for ep in episodes:
            if not (math.isfinite(ep.episode_return) and math.isfinite(ep.return_099)):
                raise ValueError(f"episode return must be finite, got {ep.episode_return}")
            rows.append(
                (
                    ep.method,
                    int(ep.train_seed),
                    _check_task(ep.task),
                    int(ep.instance_seed),
                    int(ep.eval_seed),
                    int(ep.episode),
                    ep.policy_id,
                    float(ep.episode_return),
                    float(ep.return_099),
                    int(ep.length),
                    int(bool(ep.success)),
                    json.dumps([int(e) for e in ep.entries]),
                    int(bool(ep.set_best)),
                    _utc_iso(ep.date),
                )
            )
        keys = [row[:6] for row in rows]
        traces = [
            (
                *key,
                _pack(ep.path, np.float32, (ep.length + 1, 2), "path"),
                _pack(ep.rewards, np.float64, (ep.length,), "rewards"),
            )
            for key, ep in zip(keys, episodes, strict=True)
            if ep.path is not None or ep.rewards is not None
        ]
        if len(set(keys)) != len(keys):
            raise ValueError(
                "two of the episodes have the same key (method, training seed, task, map, "
                "evaluation seed, episode index); one would silently replace the other"
            )
        with translate_errors(self.path):
            conn = self._conn
            with write_transaction(conn):
                held = [conn.execute(_EPISODE_POLICY_SQL, key).fetchone() for key in keys]
                for row, found in zip(rows, held, strict=True):
                    if found is not None and found[0] != row[6]:
                        raise StoreError(
                            f"{self.path} already holds {row[0]} (train seed {row[1]}, evaluation seed {row[4]}) "
                            f"on {row[2]} map {row[3]} from another policy ({found[0]}, not {row[6]}); "
                            "nothing was recorded: give this evaluation its own --method or --train-seed"
                        )
                replaced = sum(found is not None for found in held)
                conn.executemany(_RECORD_EPISODE_SQL, rows)
                # An episode recorded again without its traces must not keep the earlier
                # recording's: they would be read as this one's.
                untraced = [k for k, ep in zip(keys, episodes, strict=True) if ep.path is None and ep.rewards is None]
                if untraced and replaced and has_table(conn, "episode_traces"):
                    conn.executemany(_DROP_TRACE_SQL, untraced)
                if traces:
                    conn.execute(TRACES_SCHEMA)
                    conn.executemany(_RECORD_TRACE_SQL, traces)
        return Recorded(added=len(rows) - replaced, replaced=replaced)

    def episodes(self, method: str | None = None, task: str | None = None) -> list[EpisodeRow]:
        """Recorded episodes, optionally of one method and/or task, in key order."""
        query = f"SELECT {', '.join(EPISODE_COLUMNS)} FROM episodes"
        where, params = [], []
        if method is not None:
            where.append("method = ?")
            params.append(method)
        if task is not None:
            where.append("task = ?")
            params.append(_check_task(task))
        if where:
            query += " WHERE " + " AND ".join(where)
        query += " ORDER BY method, task, train_seed, instance_seed, eval_seed, episode"
        with translate_errors(self.path):
            rows = self._conn.execute(query, params).fetchall()
        out = []
        for row in rows:
            value = dict(zip(EPISODE_COLUMNS, row, strict=True))
            value.update(
                success=bool(value["success"]),
                entries=tuple(json.loads(value["entries"])),
                set_best=bool(value["set_best"]),
            )
            out.append(EpisodeRow(**value))
        return out

    def traces(self, task: str, method: str | None = None) -> list[EpisodeRow]:
        """The episodes of ``task`` (of one method, or all) that were recorded with their traces, in
        key order, each with its ``rewards`` and, where recorded, its ``path``: what the report
        draws, read instead of played again."""
        query = (
            f"SELECT {', '.join('e.' + c for c in EPISODE_COLUMNS)}, x.path, x.rewards FROM episodes e "
            "JOIN episode_traces x USING (method, train_seed, task, instance_seed, eval_seed, episode) "
            "WHERE e.task = ?" + (" AND e.method = ?" if method is not None else "")
        )
        params = [_check_task(task)] + ([method] if method is not None else [])
        with translate_errors(self.path):
            if not has_table(self._conn, "episode_traces"):
                return []
            rows = self._conn.execute(query + " ORDER BY method, train_seed, instance_seed, eval_seed, episode", params)
            out = []
            for row in rows.fetchall():
                value = dict(zip(EPISODE_COLUMNS, row[: len(EPISODE_COLUMNS)], strict=True))
                length = int(value["length"])
                value.update(
                    success=bool(value["success"]),
                    entries=tuple(json.loads(value["entries"])),
                    set_best=bool(value["set_best"]),
                    path=_unpack(row[-2], np.float32, (length + 1, 2)),
                    rewards=_unpack(row[-1], np.float64, (length,)),
                )
                out.append(EpisodeRow(**value))
        return out

    # ------------------------------------------------------------------- exports

    def export_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write every row to a CSV file, atomically; returns the path.

        Missing values are empty cells; ``plan`` is its JSON text. Floats are written
        with ``repr`` precision, so they parse back to the exact stored values.
        """
        # Imported here, not at the top: importing ``envs`` loads MuJoCo and Gymnasium, which a
        # process that only opens the store (a spawned worker) does not need.
        from combrl.envs._io import atomic_write

        records = self.all()

        def write(handle: IO[str]) -> None:
            writer = csv.writer(handle)
            writer.writerow(BEST_KNOWN_COLUMNS)
            for rec in records:
                row = rec.to_dict()
                row["plan"] = None if rec.plan is None else json.dumps(rec.plan, allow_nan=False)
                writer.writerow(["" if row[c] is None else row[c] for c in BEST_KNOWN_COLUMNS])

        return atomic_write(path, write, newline="")

    def export_json(self, path: str | os.PathLike[str]) -> Path:
        """Write every row to a JSON file, atomically; returns the path.

        The file is ``{"schema_version": 1, "records": [{column: value, ...}, ...]}``
        with missing values as ``null`` and ``plan`` as nested JSON.
        """
        from combrl.envs._io import atomic_write  # lazily, as in export_csv

        document = {
            "schema_version": SCHEMA_VERSION,
            "records": [rec.to_dict() for rec in self.all()],
        }

        def write(handle: IO[str]) -> None:
            json.dump(document, handle, indent=2, allow_nan=False)
            handle.write("\n")

        return atomic_write(path, write)


# ------------------------------------------------------------- opening the file


# ------------------------------------------------------------------ episode traces


def _pack(values: np.ndarray | None, dtype: type, shape: tuple[int, ...], name: str) -> bytes:
    """A trace's array as its compressed bytes, after checking it fits the episode."""
    array: np.ndarray = np.zeros(0, dtype) if values is None else np.asarray(values, dtype=dtype)
    if values is not None and array.shape != shape:
        raise ValueError(f"an episode's {name} has shape {array.shape}, not {shape} (its length)")
    if not np.isfinite(array).all():
        raise ValueError(f"an episode's {name} must be finite")
    return zlib.compress(np.ascontiguousarray(array).tobytes())


def _unpack(blob: bytes, dtype: type, shape: tuple[int, ...]) -> np.ndarray | None:
    array: np.ndarray = np.frombuffer(zlib.decompress(blob), dtype=dtype)
    return array.reshape(shape) if array.size else None


# ------------------------------------------------------------------ validation


def _check_task(task: Any) -> str:
    if not isinstance(task, str) or not task:
        raise TypeError(f"task must be a non-empty string, got {task!r}")
    return task


def _check_seed(seed: Any) -> int:
    # operator.index accepts Python and numpy integers but not floats like 3.0, which
    # would silently become a different key.
    if isinstance(seed, bool):
        raise TypeError(f"instance_seed must be an integer, got {seed!r}")
    try:
        seed = operator.index(seed)
    except TypeError:
        raise TypeError(f"instance_seed must be an integer, got {seed!r}") from None
    # SQLite integers are signed 64-bit; say so here rather than fail inside a write.
    if not -(2**63) <= seed < 2**63:
        raise ValueError(f"instance_seed {seed} does not fit in a signed 64-bit integer")
    return seed


def _check_finite(value: Any, name: str) -> float:
    value = float(value)
    # SQLite would store nan as NULL and inf would beat every real score forever.
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _check_text(value: Any, name: str) -> str:
    if not isinstance(value, str) or not value:
        raise TypeError(f"{name} must be a non-empty string, got {value!r}")
    return value


def _json_default(obj: Any) -> Any:
    # Plans are usually numpy arrays of actions or targets.
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"plan contains a {type(obj).__name__}, which is not JSON-serialisable")


def _encode_plan(plan: Any) -> str | None:
    if plan is None:
        return None
    try:
        return json.dumps(plan, default=_json_default, allow_nan=False)
    except ValueError as err:  # nan or inf inside the plan
        raise ValueError(f"plan is not valid JSON: {err}") from None


def _utc_iso(date: datetime | str | None) -> str:
    if date is None:
        return datetime.now(UTC).replace(microsecond=0).isoformat()
    if isinstance(date, str):
        try:
            date = datetime.fromisoformat(date)
        except ValueError:
            raise ValueError(f"date {date!r} is not an ISO-8601 timestamp") from None
    if not isinstance(date, datetime):
        raise TypeError(f"date must be a datetime or an ISO-8601 string, got {date!r}")
    # A naive time could be any zone; guessing would make the stored dates disagree.
    if date.tzinfo is None or date.utcoffset() is None:
        raise ValueError(f"date {date.isoformat()} has no time zone; give it one, e.g. UTC")
    return date.astimezone(UTC).isoformat()


def _record_row(record: Mapping[str, Any], name: str) -> tuple[Any, ...]:
    """One offer's row from a record mapping (the keyword arguments of ``offer``); errors name
    the record."""
    try:
        return _offer_row(
            record["task"],
            record["instance_seed"],
            record["value"],
            record["method"],
            record["version"],
            record.get("plan"),
            record.get("date"),
        )
    except KeyError as missing:
        raise ValueError(f"{name} lacks the key {missing}") from None
    except (TypeError, ValueError) as err:
        raise type(err)(f"{name}: {err}") from None


def _offer_row(
    task: Any, instance_seed: Any, value: Any, method: Any, version: Any, plan: Any, date: datetime | str | None
) -> tuple[Any, ...]:
    """Validate the arguments of one offer and return them in _OFFER_SQL's order."""
    return (
        _check_task(task),
        _check_seed(instance_seed),
        _check_finite(value, "value"),
        _check_text(method, "method"),
        _check_text(version, "version"),
        _encode_plan(plan),
        _utc_iso(date),
    )


def _to_record(row: Sequence[Any]) -> BestKnown:
    values = dict(zip(BEST_KNOWN_COLUMNS, row, strict=True))
    if values["plan"] is not None:
        values["plan"] = json.loads(values["plan"])
    return BestKnown(**values)


# The dataclass and the table must list the same columns in the same order: rows are
# built positionally from SELECTs over BEST_KNOWN_COLUMNS.
assert tuple(f.name for f in fields(BestKnown)) == BEST_KNOWN_COLUMNS
