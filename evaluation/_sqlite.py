"""The best-known store's SQLite layer: the file's format and the connection it runs on.

What a store file is (its header, ``application_id``, schema version and tables), how one is
opened (foreign and damaged files refused before anything is written, a blank one given the
schema, a version-1 one migrated, WAL mode switched on), the one write transaction every write
runs in, and SQLite's errors turned into :class:`StoreError` naming the file. The rules of the
store (a score only ever rises, a bound only ever falls, the episodes' keys) are
:mod:`combrl.evaluation.store`'s; nothing here knows them.
"""

from __future__ import annotations

import contextlib
import random
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Literal

__all__ = [
    "APPLICATION_ID",
    "BEST_KNOWN_COLUMNS",
    "BUSY_TIMEOUT_S",
    "EPISODE_COLUMNS",
    "TRACES_SCHEMA",
    "REFERENCES_SCHEMA",
    "SCHEMA_VERSION",
    "StoreError",
    "has_table",
    "open_store",
    "rollback",
    "translate_errors",
    "write_transaction",
]

# PRAGMA application_id marks a file as ours; the value spells "CRLB" (combrl best)
# in ASCII so it is recognisable in a hex dump of the header (offset 68).
APPLICATION_ID = int.from_bytes(b"CRLB", "big")
# PRAGMA user_version: bumped whenever the table layout changes. Version 2 added the
# evaluation seed to the episodes' key (version-1 files are migrated when opened).
SCHEMA_VERSION = 2

# Long enough to ride out another process's transaction on a busy machine; a
# writer holds the lock for milliseconds, so hitting this means something is stuck.
BUSY_TIMEOUT_S = 30.0

SQLITE_MAGIC = b"SQLite format 3\x00"

BEST_KNOWN_COLUMNS = (
    "task",
    "instance_seed",
    "best_return",
    "method",
    "version",
    "plan",
    "date",
    "upper_bound",
)

# best_return and its provenance are nullable only so that a row can carry an upper
# bound before any score for that instance exists.
BEST_KNOWN_SCHEMA = """
CREATE TABLE best_known (
    task          TEXT    NOT NULL,
    instance_seed INTEGER NOT NULL,
    best_return   REAL,
    method        TEXT,
    version       TEXT,
    plan          TEXT,
    date          TEXT,
    upper_bound   REAL,
    PRIMARY KEY (task, instance_seed)
)
"""

# Every evaluation episode, one row each: the evaluation suite's raw data. A method's
# training seeds are rows with different ``train_seed``; evaluations with another seed are
# rows with a different ``eval_seed``; only re-running the same evaluation replaces rows.
EPISODE_COLUMNS = (
    "method",
    "train_seed",
    "task",
    "instance_seed",
    "eval_seed",
    "episode",
    "policy_id",
    "episode_return",
    "return_099",
    "length",
    "success",
    "entries",
    "set_best",
    "date",
)
EPISODES_SCHEMA = """
CREATE TABLE episodes (
    method         TEXT    NOT NULL,
    train_seed     INTEGER NOT NULL,
    task           TEXT    NOT NULL,
    instance_seed  INTEGER NOT NULL,
    eval_seed      INTEGER NOT NULL,
    episode        INTEGER NOT NULL,
    policy_id      TEXT    NOT NULL,
    episode_return REAL    NOT NULL,
    return_099     REAL    NOT NULL,
    length         INTEGER NOT NULL,
    success        INTEGER NOT NULL,
    entries        TEXT    NOT NULL,
    set_best       INTEGER NOT NULL,
    date           TEXT    NOT NULL,
    PRIMARY KEY (method, train_seed, task, instance_seed, eval_seed, episode)
)
"""

# The reference tables (evaluation.references) this store has loaded, by digest.
REFERENCES_SCHEMA = """
CREATE TABLE IF NOT EXISTS loaded_references (
    digest TEXT PRIMARY KEY,
    date   TEXT NOT NULL
)
"""


# What an evaluation records of its episodes beyond their scores, for the report to draw without
# playing anything again: each step's reward ([T] float64; every episode) and the robot's path
# ([T + 1, 2] float32 x, y; the episodes on the evaluation's first map, empty for the others), each
# zlib-compressed. Created on the first write (a store without it has no traces yet): the layout
# of the two tables above, and the schema version, stay as they were.
TRACES_SCHEMA = """
CREATE TABLE IF NOT EXISTS episode_traces (
    method         TEXT    NOT NULL,
    train_seed     INTEGER NOT NULL,
    task           TEXT    NOT NULL,
    instance_seed  INTEGER NOT NULL,
    eval_seed      INTEGER NOT NULL,
    episode        INTEGER NOT NULL,
    path           BLOB    NOT NULL,
    rewards        BLOB    NOT NULL,
    PRIMARY KEY (method, train_seed, task, instance_seed, eval_seed, episode)
)
"""


class StoreError(RuntimeError):
    """The store file is not ours, is damaged, or the store cannot be used."""


def open_store(path: Path) -> sqlite3.Connection:
    """Connect to ``path``, refusing foreign files before anything is written to them."""
    if path.is_dir():
        raise StoreError(f"{path} is a folder, not a best-known store file; pass a file path")
    # A zero-byte file is an empty database to SQLite; anything else must start with
    # the SQLite header, checked by hand so that a text file gets a clear message.
    if path.exists() and path.stat().st_size > 0:
        with open(path, "rb") as handle:
            header = handle.read(len(SQLITE_MAGIC))
        if header != SQLITE_MAGIC:
            raise StoreError(
                f"{path} is not an SQLite database (it does not start with the SQLite "
                "header), so it is not a best-known store; it was left untouched. "
                "Move it away or pass another path."
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        # isolation_level=None: autocommit, so each statement is its own transaction
        # and explicit BEGIN IMMEDIATE works without the module's implicit BEGINs.
        conn = sqlite3.connect(path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
    except sqlite3.Error as err:
        raise StoreError(f"cannot open the best-known store {path}: {err}") from err
    try:
        with translate_errors(path):
            # Read-only checks first: nothing may be written until the file is known
            # to be ours or blank. They run in one read transaction so that they all
            # see the same snapshot: read one by one, another process could create
            # the schema between them, and the file would look half-made and foreign.
            conn.execute("BEGIN DEFERRED")
            try:
                blank = _needs_schema(conn, path)
            finally:
                rollback(conn)
            if blank:
                _create_schema(conn, path)
            _enable_wal(conn)
    except BaseException:
        conn.close()
        raise
    return conn


def _needs_schema(conn: sqlite3.Connection, path: Path) -> bool:
    """True for a blank database, False for a valid store; raises for anything else."""
    app_id = conn.execute("PRAGMA application_id").fetchone()[0]
    if app_id == APPLICATION_ID:
        _check_schema(conn, path)
        return False
    has_objects = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] > 0
    if app_id == 0 and not has_objects:
        return True
    what = f"application_id {app_id:#010x}" + (" and its own tables" if has_objects else "")
    raise StoreError(
        f"{path} is an SQLite database of another application ({what}; a best-known "
        f"store has application_id {APPLICATION_ID:#010x}); it was left untouched. "
        "Pass a different path for the store, or move that file away."
    )


def _check_schema(conn: sqlite3.Connection, path: Path) -> None:
    """Raise StoreError unless a file marked as ours has the layout this code expects
    (a version-1 file is first migrated, under the write lock)."""
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version == 1 and _episode_columns(conn) == EPISODE_COLUMNS_V1:
        _migrate_from_v1(conn, path)
        version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > SCHEMA_VERSION:
        raise StoreError(
            f"{path} is a best-known store of schema version {version}, newer than the "
            f"version {SCHEMA_VERSION} this code reads; upgrade combrl to use it."
        )
    if version != SCHEMA_VERSION:
        raise StoreError(
            f"{path} is marked as a best-known store but has schema version {version} "
            f"(expected {SCHEMA_VERSION}); it is damaged. Restore it from an export or "
            "delete it to start a new store."
        )
    for table, expected in (("best_known", BEST_KNOWN_COLUMNS), ("episodes", EPISODE_COLUMNS)):
        columns = tuple(row[1] for row in conn.execute(f"PRAGMA table_info({table})"))
        if columns != expected:
            raise StoreError(
                f"{path} is marked as a best-known store but its {table} table has "
                f"columns {list(columns)} instead of {list(expected)}; it is damaged. "
                "Restore it from an export or delete it to start a new store."
            )


EPISODE_COLUMNS_V1 = tuple(c for c in EPISODE_COLUMNS if c != "eval_seed")


def _episode_columns(conn: sqlite3.Connection) -> tuple[str, ...]:
    return tuple(row[1] for row in conn.execute("PRAGMA table_info(episodes)"))


def _migrate_from_v1(conn: sqlite3.Connection, path: Path) -> None:
    """Version 1 keyed episodes without the evaluation seed: rebuild the table with it (the
    old rows were all recorded as seed 0 for lack of a better value; SQLite cannot change a
    primary key in place). One transaction: a crash leaves the version-1 file as it was."""
    in_transaction = conn.in_transaction
    if in_transaction:  # the caller's read snapshot: the migration needs the write lock
        rollback(conn)
    with write_transaction(conn):
        if conn.execute("PRAGMA user_version").fetchone()[0] == 1:  # nobody migrated it meanwhile
            conn.execute(EPISODES_SCHEMA.replace("CREATE TABLE episodes", "CREATE TABLE episodes_v2"))
            old = ", ".join(EPISODE_COLUMNS_V1)
            conn.execute(f"INSERT INTO episodes_v2 ({old}, eval_seed) SELECT {old}, 0 FROM episodes")
            conn.execute("DROP TABLE episodes")
            conn.execute("ALTER TABLE episodes_v2 RENAME TO episodes")
            conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    if in_transaction:
        conn.execute("BEGIN DEFERRED")


def _create_schema(conn: sqlite3.Connection, path: Path) -> None:
    """Create the table and mark the file, unless another process got there first."""
    with write_transaction(conn):
        # Re-check under the write lock: several processes may find the same blank
        # file, and only the first one to get the lock may create the table.
        if _needs_schema(conn, path):
            conn.execute(BEST_KNOWN_SCHEMA)
            conn.execute(EPISODES_SCHEMA)
            # Both pragmas are part of this transaction, so a file is never left
            # marked as ours without its table, or the reverse.
            conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def _enable_wal(conn: sqlite3.Connection) -> None:
    """Switch the file to WAL mode: readers then never block writers, and vice versa.

    The mode is stored in the file, so this is a no-op on every open but those just
    after creation. Switching needs an exclusive lock, and SQLite reports BUSY at once
    instead of calling the busy handler when others are reading (waiting there could
    deadlock), so several processes opening a new store retry here with jitter.
    """
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    delay = 0.001
    while True:
        try:
            conn.execute("PRAGMA journal_mode = WAL")
            return
        except sqlite3.OperationalError as err:
            if not _is_busy(err) or time.monotonic() > deadline:
                raise
        time.sleep(delay * random.uniform(0.5, 1.5))
        delay = min(2 * delay, 0.05)


def _is_busy(err: sqlite3.Error) -> bool:
    # Extended codes (SQLITE_BUSY_SNAPSHOT, ...) keep the primary code in the low byte.
    return (getattr(err, "sqlite_errorcode", 0) or 0) & 0xFF == sqlite3.SQLITE_BUSY


@contextlib.contextmanager
def write_transaction(conn: sqlite3.Connection) -> Iterator[None]:
    """One write transaction: ``BEGIN IMMEDIATE`` (the write lock up front: a deferred
    transaction that starts as a reader can fail with SQLITE_BUSY when it tries to upgrade),
    ``COMMIT`` at the end, and a rollback on any error, Ctrl-C included. A body that has rolled
    back itself (nothing to write after all) leaves nothing to commit."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield
    except BaseException:
        rollback(conn)
        raise
    if conn.in_transaction:
        conn.execute("COMMIT")


def rollback(conn: sqlite3.Connection) -> None:
    """Roll back the open transaction, if any: after a read-only one, or after an error.

    Guarded because SQLite rolls back by itself after some errors, and a ROLLBACK
    with no transaction open would raise and hide the original error.
    """
    if conn.in_transaction:
        conn.execute("ROLLBACK")


class translate_errors:
    """Turn SQLite errors into StoreError naming the file, so callers see one type."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> None:
        return None

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> Literal[False]:
        # Never True: errors are translated (raised anew) or passed on, never swallowed.
        if exc_type is None or not issubclass(exc_type, sqlite3.Error):
            return False
        code = (getattr(exc, "sqlite_errorcode", 0) or 0) & 0xFF
        if code in (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB):
            raise StoreError(
                f"the best-known store {self.path} is damaged ({exc}); restore it from "
                "an export or delete it to start a new store."
            ) from exc
        if code == sqlite3.SQLITE_BUSY:
            raise StoreError(
                f"the best-known store {self.path} is locked by another process ({exc}); "
                f"writers wait up to {BUSY_TIMEOUT_S:g} s, so look for a process stuck "
                "holding it, or retry."
            ) from exc
        raise StoreError(f"the best-known store {self.path} failed: {exc}") from exc


def has_table(conn: sqlite3.Connection, name: str) -> bool:
    return conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)).fetchone() is not None
