import csv
import dataclasses
import json
import math
import multiprocessing
import os
import sqlite3
import time
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest

from combrl.evaluation import APPLICATION_ID, SCHEMA_VERSION, BestKnown, BestKnownStore, StoreError

OFFER = {"method": "greedy", "version": "0.1.0"}


@pytest.fixture
def store(tmp_path):
    with BestKnownStore(tmp_path / "best.sqlite") as s:
        yield s


# ------------------------------------------------------------------- creation


def test_new_store_creates_folder_and_marks_the_file(tmp_path):
    path = tmp_path / "deep" / "er" / "best.sqlite"
    BestKnownStore(path).close()
    conn = sqlite3.connect(path)
    try:
        assert conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        columns = [row[1] for row in conn.execute("PRAGMA table_info(best_known)")]
    finally:
        conn.close()
    assert columns == [
        "task",
        "instance_seed",
        "best_return",
        "method",
        "version",
        "plan",
        "date",
        "upper_bound",
    ]


def test_default_path_is_under_results_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with BestKnownStore() as s:
        s.offer("PointTSP", 0, 1.0, **OFFER)
    assert (tmp_path / "results" / "best_known.sqlite").is_file()


def test_reopening_keeps_the_records(tmp_path):
    path = tmp_path / "best.sqlite"
    with BestKnownStore(path) as s:
        s.offer("PointTSP", 3, 4.5, **OFFER)
        s.set_upper_bound("PointTSP", 3, 9.0)
    with BestKnownStore(path) as s:
        rec = s.get("PointTSP", 3)
    assert (rec.best_return, rec.upper_bound) == (4.5, 9.0)


def test_closed_store_refuses_use(tmp_path):
    s = BestKnownStore(tmp_path / "best.sqlite")
    s.close()
    s.close()  # twice is harmless
    with pytest.raises(StoreError, match="closed"):
        s.get("PointTSP", 0)


# ------------------------------------------------------------------- scores


def test_scores_only_rise(store):
    assert store.offer("PointTSP", 7, 1.0, **OFFER) is True
    assert store.offer("PointTSP", 7, 0.5, **OFFER) is False
    assert store.offer("PointTSP", 7, 1.0, **OFFER) is False  # a tie is not an improvement
    assert store.get("PointTSP", 7).best_return == 1.0
    assert store.offer("PointTSP", 7, 2.25, **OFFER) is True
    assert store.offer("PointTSP", 7, -3.0, **OFFER) is False
    assert store.get("PointTSP", 7).best_return == 2.25


def test_instances_and_tasks_are_kept_apart(store):
    store.offer("PointTSP", 1, 5.0, **OFFER)
    store.offer("PointTSP", 2, 1.0, **OFFER)
    store.offer("TimedTSP", 1, 3.0, **OFFER)
    assert store.get("PointTSP", 2).best_return == 1.0
    assert store.get("TimedTSP", 1).best_return == 3.0
    assert store.get("TimedTSP", 2) is None


def test_provenance_belongs_to_the_best_run(store):
    first = datetime(2024, 5, 1, 12, 0, tzinfo=UTC)
    store.offer("PointTSP", 0, 10.0, method="astar", version="1", plan=[2, 0, 1], date=first)
    store.offer("PointTSP", 0, 9.0, method="random", version="2", plan=[0, 1, 2], date=first + timedelta(days=1))
    rec = store.get("PointTSP", 0)
    assert (rec.method, rec.version, rec.plan, rec.date) == ("astar", "1", [2, 0, 1], first.isoformat())

    later = datetime(2024, 6, 2, 8, 30, tzinfo=timezone(timedelta(hours=2)))
    store.offer("PointTSP", 0, 11.0, method="ppo", version="3", plan={"targets": np.arange(3)}, date=later)
    rec = store.get("PointTSP", 0)
    assert rec == BestKnown(
        task="PointTSP",
        instance_seed=0,
        best_return=11.0,
        method="ppo",
        version="3",
        plan={"targets": [0, 1, 2]},
        date="2024-06-02T06:30:00+00:00",
        upper_bound=None,
    )


def test_default_date_is_now_in_utc(store):
    before = datetime.now(UTC).replace(microsecond=0)
    store.offer("PointTSP", 0, 1.0, **OFFER)
    stamp = datetime.fromisoformat(store.get("PointTSP", 0).date)
    assert stamp.utcoffset() == timedelta(0)
    assert before <= stamp <= datetime.now(UTC)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_scores_are_rejected(store, bad):
    with pytest.raises(ValueError, match="finite"):
        store.offer("PointTSP", 0, bad, **OFFER)
    assert store.get("PointTSP", 0) is None


def test_naive_dates_and_bad_seeds_are_rejected(store):
    with pytest.raises(ValueError, match="time zone"):
        store.offer("PointTSP", 0, 1.0, **OFFER, date=datetime(2024, 1, 1))
    with pytest.raises(TypeError, match="instance_seed"):
        store.offer("PointTSP", 1.0, 1.0, **OFFER)
    with pytest.raises(ValueError, match="64-bit"):
        store.offer("PointTSP", 2**63, 1.0, **OFFER)
    assert store.all() == []


def test_offer_many_counts_new_bests(store):
    records = [
        {"task": "PointTSP", "instance_seed": 0, "value": 1.0, **OFFER},
        {"task": "PointTSP", "instance_seed": 0, "value": 3.0, **OFFER},  # beats the one above
        {"task": "PointTSP", "instance_seed": 0, "value": 2.0, **OFFER},  # does not
        {"task": "PointTSP", "instance_seed": np.int64(1), "value": np.float32(0.5), **OFFER},
    ]
    assert store.offer_many(records) == 3
    assert store.best_returns("PointTSP", [0, 1]).tolist() == [3.0, 0.5]
    assert store.offer_many([]) == 0


def test_offer_many_with_a_bad_record_writes_nothing(store):
    records = [
        {"task": "PointTSP", "instance_seed": 0, "value": 1.0, **OFFER},
        {"task": "PointTSP", "instance_seed": 1, "value": math.nan, **OFFER},
    ]
    with pytest.raises(ValueError, match="record 1"):
        store.offer_many(records)
    assert store.all() == []


class _FailingSecondInsert:
    """Stands in for the store's connection and fails on the second INSERT it sees."""

    def __init__(self, conn):
        self._conn = conn
        self.inserts = 0

    @property
    def in_transaction(self):
        return self._conn.in_transaction

    def execute(self, sql, *args):
        if "INSERT" in sql:
            self.inserts += 1
            if self.inserts == 2:
                raise RuntimeError("injected failure")
        return self._conn.execute(sql, *args)


def test_offer_many_rolls_back_when_a_write_fails_midway(store, monkeypatch):
    store.offer("PointTSP", 0, 1.0, **OFFER)
    failing = _FailingSecondInsert(store._connection)
    monkeypatch.setattr(store, "_connection", failing)
    records = [{"task": "PointTSP", "instance_seed": s, "value": 5.0, **OFFER} for s in range(3)]
    with pytest.raises(RuntimeError, match="injected"):
        store.offer_many(records)
    assert failing.inserts == 2
    monkeypatch.undo()
    assert not store._connection.in_transaction
    np.testing.assert_array_equal(store.best_returns("PointTSP", range(3)), [1.0, np.nan, np.nan])


# --------------------------------------------------------------- upper bounds


def test_upper_bound_only_falls(store):
    assert store.set_upper_bound("PointTSP", 4, 10.0) is True
    assert store.set_upper_bound("PointTSP", 4, 12.0) is False
    assert store.get("PointTSP", 4).upper_bound == 10.0
    assert store.set_upper_bound("PointTSP", 4, 8.5) is True
    assert store.set_upper_bound("PointTSP", 4, 8.5) is False
    assert store.get("PointTSP", 4).upper_bound == 8.5
    with pytest.raises(ValueError, match="finite"):
        store.set_upper_bound("PointTSP", 4, math.nan)
    assert store.get("PointTSP", 4).upper_bound == 8.5


def test_upper_bound_and_score_are_independent(store):
    store.set_upper_bound("PointTSP", 0, 20.0)
    rec = store.get("PointTSP", 0)
    assert (rec.best_return, rec.method, rec.upper_bound) == (None, None, 20.0)
    assert math.isnan(store.best_returns("PointTSP", [0])[0])

    store.offer("PointTSP", 0, 5.0, method="astar", version="1", plan=[1])
    store.set_upper_bound("PointTSP", 0, 15.0)
    rec = store.get("PointTSP", 0)
    assert (rec.best_return, rec.method, rec.plan, rec.upper_bound) == (5.0, "astar", [1], 15.0)


def test_a_bound_below_a_recorded_return_is_refused_and_changes_nothing(store):
    store.offer("PointTSP", 0, 25.0, method="astar", version="1", plan=[1])
    store.set_upper_bound("PointTSP", 0, 30.0)
    with pytest.raises(ValueError, match="below the recorded return 25.0"):
        store.set_upper_bound("PointTSP", 0, 24.0)
    assert store.get("PointTSP", 0).upper_bound == 30.0
    assert store.set_upper_bound("PointTSP", 0, 25.0) is True  # a bound may equal a return


# --------------------------------------------------------------------- reads


def test_best_returns_follow_the_seed_order_with_nan_for_missing(store):
    store.offer("PointTSP", 2, 2.0, **OFFER)
    store.offer("PointTSP", 5, 5.0, **OFFER)
    store.offer("TimedTSP", 3, 99.0, **OFFER)
    got = store.best_returns("PointTSP", [5, 3, 2])
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, [5.0, np.nan, 2.0])
    assert store.best_returns("PointTSP", []).shape == (0,)


def test_all_is_sorted_and_filters_by_task(store):
    for task, seed in [("TimedTSP", 1), ("PointTSP", 9), ("PointTSP", 2)]:
        store.offer(task, seed, float(seed), **OFFER)
    assert [(r.task, r.instance_seed) for r in store.all()] == [
        ("PointTSP", 2),
        ("PointTSP", 9),
        ("TimedTSP", 1),
    ]
    assert [r.instance_seed for r in store.all("PointTSP")] == [2, 9]
    assert store.all("ColourMatch") == []


# ------------------------------------------------------------- foreign files


def _foreign_table(path):
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE foo (x INTEGER)")
    conn.execute("INSERT INTO foo VALUES (42)")
    conn.commit()
    conn.close()


def _foreign_application_id(path):
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA application_id = 1234")
    conn.commit()
    conn.close()


def _newer_schema(path):
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.commit()
    conn.close()


def _random_bytes(path):
    path.write_bytes(np.random.default_rng(0).bytes(4096))


def _text_file(path):
    path.write_text("task,instance_seed,best_return\nPointTSP,0,1.5\n")


def _truncated_store(path):
    # Our own header, then garbage: passes the magic check, fails inside SQLite.
    with BestKnownStore(path) as s:
        s.offer("PointTSP", 0, 1.0, **OFFER)
    good = path.read_bytes()
    path.write_bytes(good[:100] + np.random.default_rng(1).bytes(len(good) - 100))


@pytest.mark.parametrize(
    "make, message",
    [
        (_foreign_table, "another application"),
        (_foreign_application_id, "another application"),
        (_newer_schema, "newer"),
        (_random_bytes, "not an SQLite database"),
        (_text_file, "not an SQLite database"),
        (_truncated_store, "damaged"),
    ],
)
def test_foreign_or_corrupt_file_is_refused_and_left_untouched(tmp_path, make, message):
    path = tmp_path / "best.sqlite"
    make(path)
    before = path.read_bytes()
    siblings = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(StoreError, match=message) as caught:
        BestKnownStore(path)
    assert str(path) in str(caught.value)
    assert path.read_bytes() == before
    # No -wal or -journal files were left behind either.
    assert sorted(p.name for p in tmp_path.iterdir()) == siblings


def test_empty_file_becomes_a_store(tmp_path):
    path = tmp_path / "best.sqlite"
    path.touch()
    with BestKnownStore(path) as s:
        assert s.offer("PointTSP", 0, 1.0, **OFFER)


# ------------------------------------------------------------------- exports


def _fill(store):
    store.offer(
        "PointTSP",
        0,
        12.345678901234567,
        method="astar",
        version="1.2",
        plan=[3, 1, 2],
        date="2024-05-01T12:00:00+00:00",
    )
    store.set_upper_bound("PointTSP", 0, 13.0)
    store.offer("TimedTSP", 5, -0.1, method="ppo", version="0.1", plan={"a, b": 'quoted "x"'})
    store.set_upper_bound("ColourMatch", 2, 4.0)  # a bound with no score yet


def test_export_csv_round_trip(store, tmp_path):
    _fill(store)
    out = store.export_csv(tmp_path / "exports" / "best.csv")
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))

    def parse(row):
        def opt(v, kind):
            return None if v == "" else kind(v)

        return BestKnown(
            task=row["task"],
            instance_seed=int(row["instance_seed"]),
            best_return=opt(row["best_return"], float),
            method=opt(row["method"], str),
            version=opt(row["version"], str),
            plan=opt(row["plan"], json.loads),
            date=opt(row["date"], str),
            upper_bound=opt(row["upper_bound"], float),
        )

    assert [parse(row) for row in rows] == store.all()
    assert len(rows) == 3


def test_export_json_round_trip(store, tmp_path):
    _fill(store)
    out = store.export_json(tmp_path / "best.json")
    document = json.loads(out.read_text())
    assert document["schema_version"] == SCHEMA_VERSION
    assert [BestKnown(**rec) for rec in document["records"]] == store.all()
    assert len(document["records"]) == 3


def test_export_failure_leaves_the_old_file_and_no_temp(store, tmp_path, monkeypatch):
    out = tmp_path / "exports" / "best.json"  # apart from the store's -wal and -shm files
    out.parent.mkdir()
    out.write_text("old contents")

    def refuse(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", refuse)
    store.offer("PointTSP", 0, 1.0, **OFFER)
    with pytest.raises(OSError, match="disk full"):
        store.export_json(out)
    assert out.read_text() == "old contents"
    assert [p.name for p in out.parent.iterdir()] == ["best.json"]
    monkeypatch.undo()

    store.export_json(out)  # overwrites in place, and cleans up after itself
    assert json.loads(out.read_text())["records"][0]["best_return"] == 1.0
    assert [p.name for p in out.parent.iterdir()] == ["best.json"]


# --------------------------------------------------------------- concurrency

N_WORKERS = 4
N_OFFERS = 200
SEEDS = (0, 1, 2, 3, 4)


def _worker_offers(worker):
    """The (seed, value) pairs one worker offers; the test regenerates them to check."""
    rng = np.random.default_rng(1000 + worker)
    return [(int(rng.choice(SEEDS)), float(rng.normal(0.0, 10.0))) for _ in range(N_OFFERS)]


def _run_processes(target, args_per_process):
    """Run ``target`` in one spawned process per argument tuple; return their exit codes.

    A process that fails breaks the others' barrier (it has a timeout), and anything
    still alive at the deadline is terminated, so a bug cannot hang the test run.
    """
    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(len(args_per_process), timeout=10)
    procs = [ctx.Process(target=target, args=(*args, barrier), daemon=True) for args in args_per_process]
    try:
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout=90)  # spawned children import the toolkit: slow on a loaded machine
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
                p.join()
    return [p.exitcode for p in procs]


def _worker(path, worker, barrier):
    barrier.wait()  # start together, so the processes race on the file's creation too
    with BestKnownStore(path) as s:
        for i, (seed, value) in enumerate(_worker_offers(worker)):
            if i % 50 == 49:  # mix in batched transactions beside the single upserts
                s.offer_many(
                    [
                        {
                            "task": "PointTSP",
                            "instance_seed": seed,
                            "value": value,
                            "method": f"worker{worker}",
                            "version": "0",
                        }
                    ]
                )
            else:
                s.offer("PointTSP", seed, value, method=f"worker{worker}", version="0", plan=[worker, i])
            s.set_upper_bound("PointTSP", seed, 100.0 - value)


def test_concurrent_writer_processes_keep_the_maximum(tmp_path):
    path = tmp_path / "shared" / "best.sqlite"  # neither folder nor file exists yet
    exit_codes = _run_processes(_worker, [(path, w) for w in range(N_WORKERS)])
    assert exit_codes == [0] * N_WORKERS

    best = {seed: (-math.inf, None) for seed in SEEDS}
    for w in range(N_WORKERS):
        for seed, value in _worker_offers(w):
            best[seed] = max(best[seed], (value, f"worker{w}"), key=lambda t: t[0])
    with BestKnownStore(path) as s:
        records = {r.instance_seed: r for r in s.all("PointTSP")}
    assert sorted(records) == list(SEEDS)
    for seed in SEEDS:
        value, method = best[seed]
        assert records[seed].best_return == value
        assert records[seed].method == method
        assert records[seed].upper_bound == 100.0 - value


def _opener(folder, rounds, barrier):
    rng = np.random.default_rng(os.getpid())
    for k in range(rounds):
        barrier.wait()  # every process opens the same fresh file at about the same moment
        # A few milliseconds of jitter spread the openings over the first one's
        # creating transaction and the writes that follow it.
        time.sleep(rng.uniform(0.0, 0.005))
        with BestKnownStore(folder / f"{k}.sqlite") as s:
            for seed in range(20):
                s.offer("PointTSP", seed, float(seed), **OFFER)


def test_processes_racing_to_create_the_same_store_all_succeed(tmp_path):
    assert _run_processes(_opener, [(tmp_path, 8)] * N_WORKERS) == [0] * N_WORKERS
    with BestKnownStore(tmp_path / "7.sqlite") as s:
        assert s.best_returns("PointTSP", range(20)).tolist() == [float(x) for x in range(20)]


def test_episode_traces_keep_their_path_and_rewards_with_the_episode(tmp_path):
    from combrl.evaluation.store import EpisodeRow

    rng = np.random.default_rng(0)
    path, rewards = rng.normal(size=(7, 2)), rng.normal(size=6)

    def row(episode, **kw):
        return EpisodeRow("m", 0, "PointTSP", 5, episode, "pid", 1.0, 0.9, 6, False, (2, 4), **kw)

    with BestKnownStore(tmp_path / "s.sqlite") as store:
        assert store.traces("PointTSP") == []  # no trace recorded yet: no table either
        store.record_episodes([row(0, path=path, rewards=rewards), row(1)])
        store.record_episodes([row(4, rewards=rewards)])  # rewards without a path
        first, only_rewards = store.traces("PointTSP")
        assert dataclasses.replace(first, date=None) == row(0)
        np.testing.assert_array_equal(first.path, path.astype(np.float32))  # positions: float32
        np.testing.assert_array_equal(first.rewards, rewards)  # rewards: exact
        assert only_rewards.episode == 4 and only_rewards.path is None
        np.testing.assert_array_equal(only_rewards.rewards, rewards)
        assert len(store.episodes()) == 3 and store.traces("TimedTSP") == [] and store.traces("PointTSP", "x") == []
        # A trace that does not fit its episode is refused, and nothing of the call is written.
        with pytest.raises(ValueError, match="path has shape"):
            store.record_episodes([row(2), row(3, path=path[:-1])])
        assert len(store.episodes()) == 3
        # The same episode recorded again without traces (evaluate(traces=False)) keeps none of
        # the earlier recording's: they would not be this episode's.
        store.record_episodes([dataclasses.replace(row(0), length=3)])
        assert [t.episode for t in store.traces("PointTSP")] == [4]
    with sqlite3.connect(tmp_path / "s.sqlite") as conn:  # the schema version did not move
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
