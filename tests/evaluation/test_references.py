"""The shipped best-known references: written only from episodes that re-play, loaded into a
store once and only raising, and every shipped episode re-plays to its return under its bound."""

import multiprocessing
import sqlite3

import numpy as np
import pytest

import combrl.evaluation.references as references
from combrl import envs
from combrl.evaluation import (
    OPTIMISED_METHOD,
    BestKnownStore,
    SoundnessError,
    StoreError,
    best_known,
    format_summary,
    replay,
)
from combrl.planners.robot import OptimiserOptions, replay_actions
from combrl.planners.robot.optimise import decode_actions, encode_actions
from combrl.planners.robot.robustness import check_robust

SEEDS = (1_000_000, 1_000_001)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """A store with two optimised PointTSP maps and the table written from it."""
    folder = tmp_path_factory.mktemp("references")
    store_path, table = folder / "store.sqlite", folder / "table.json.gz"
    # Module-scoped, so set up before the per-test fixture that keeps the shipped table out.
    with pytest.MonkeyPatch.context() as patch, BestKnownStore(store_path) as store:
        patch.setattr(references, "REFERENCES_FILE", folder / "none.json.gz")
        [scores] = best_known(
            "PointTSP", SEEDS, store=store, optimiser=OptimiserOptions(budget=3_000, samples=4), version="test"
        )
        references.write_references(store, table, tasks=["PointTSP"], seeds=SEEDS)
    return store_path, table, scores


def _record(task="PointTSP", seed=SEEDS[0], value=20.0, bound=None, **extra):
    return {
        "task": task,
        "instance_seed": seed,
        "value": value,
        "method": "m",
        "version": "v",
        "upper_bound": bound,
        **extra,
    }


def test_the_optimiser_run_records_replayable_episodes(solved):
    store_path, _, scores = solved
    assert np.all(scores.returns >= scores.scripted) and np.all(scores.returns <= scores.bounds)
    with BestKnownStore(store_path) as store:
        for seed, value in zip(SEEDS, scores.returns, strict=True):
            record = store.get("PointTSP", seed)
            assert record.best_return == value and record.method == OPTIMISED_METHOD
            assert record.plan["optimiser"]["budget"] == 3_000 and record.plan["order"]
            again = replay("PointTSP", seed, record)
            assert again.matches and again.how == "actions"


def test_the_written_table_loads_into_an_empty_store_once(solved, tmp_path):
    _, table, scores = solved
    shipped = references.shipped_references(table)
    assert [r["best_return"] for r in shipped] == list(scores.returns)
    with BestKnownStore(tmp_path / "user.sqlite") as store:
        assert references.ensure_references(store, table) == 2
        assert references.ensure_references(store, table) == 0  # the same table: skipped
        assert list(store.best_returns("PointTSP", SEEDS)) == list(scores.returns)
        assert all(store.get("PointTSP", s).upper_bound == b for s, b in zip(SEEDS, scores.bounds, strict=True))


def test_loading_only_raises_scores_and_only_tightens_bounds(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        store.offer("PointTSP", SEEDS[0], 30.0, method="better", version="v")
        store.set_upper_bound("PointTSP", SEEDS[0], 31.0)
        raised = store.load_references(
            [_record(value=20.0, bound=40.0), _record(seed=SEEDS[1], value=22.0, bound=29.0)], "digest-1"
        )
        assert raised == 1
        first, second = store.get("PointTSP", SEEDS[0]), store.get("PointTSP", SEEDS[1])
        assert (first.best_return, first.method, first.upper_bound) == (30.0, "better", 31.0)
        assert (second.best_return, second.upper_bound) == (22.0, 29.0)


def test_a_reference_above_its_own_bound_is_refused(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        with pytest.raises(ValueError, match="exceeds its own upper bound"):
            store.load_references([_record(value=30.0, bound=29.0)], "digest")
        assert store.all() == []


def test_a_bad_reference_leaves_the_store_unchanged(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        with pytest.raises(ValueError, match="reference 1"):
            store.load_references([_record(), _record(value=float("nan"))], "digest")
        assert store.all() == []
        assert store.load_references([_record()], "digest") == 1  # the digest was not noted


def _load(path, digest, out):
    with BestKnownStore(path) as store:
        out.put(store.load_references([_record(seed=s, value=20.0 + i) for i, s in enumerate(range(50))], digest))


def test_two_processes_loading_the_same_table_load_it_once(tmp_path):
    path = tmp_path / "s.sqlite"
    BestKnownStore(path).close()
    context = multiprocessing.get_context("spawn")
    out = context.Queue()
    workers = [context.Process(target=_load, args=(path, "same", out)) for _ in range(2)]
    for w in workers:
        w.start()
    counts = sorted(out.get(timeout=60) for _ in workers)
    for w in workers:
        w.join(timeout=60)
    assert counts == [0, 50]
    with sqlite3.connect(path) as db:
        assert db.execute("SELECT count(*) FROM loaded_references").fetchone()[0] == 1


def test_a_table_is_written_only_from_episodes_that_replay(solved, tmp_path):
    store_path, _, _ = solved
    copy = tmp_path / "copy.sqlite"
    with BestKnownStore(store_path) as store, BestKnownStore(copy) as other:
        record = store.get("PointTSP", SEEDS[0])
        actions = decode_actions(record.plan["actions"])
        actions[200:500] = 0.0  # no longer the episode that scored: it has not ended after them
        with pytest.raises(ValueError, match="had not ended"):
            replay_actions([envs.make_instance("PointTSP", SEEDS[0])], [actions])
        other.offer(
            "PointTSP",
            SEEDS[0],
            record.best_return,
            method=OPTIMISED_METHOD,
            version="v",
            plan={**record.plan, "actions": encode_actions(actions)},
        )
        with pytest.raises(StoreError, match="do not re-play"):
            references.write_references(other, tmp_path / "t.json.gz", tasks=["PointTSP"], seeds=SEEDS[:1])
        other.offer("PointTSP", SEEDS[1], 25.0, method="ppo", version="v", plan=None)
        with pytest.raises(StoreError, match="nothing to replay"):
            references.write_references(other, tmp_path / "t.json.gz", tasks=["PointTSP"], seeds=SEEDS[1:])
    assert not (tmp_path / "t.json.gz").exists()


def test_a_record_without_actions_or_a_scripted_plan_has_nothing_to_replay():
    with pytest.raises(StoreError, match="nothing to replay"):
        replay("PointTSP", SEEDS[0], {"best_return": 20.0, "method": "ppo", "plan": None})


@pytest.mark.shipped_references
def test_shipped_episodes_have_actions_and_replay_to_their_return_within_their_bound():
    """Every map of every task has a record with actions under its bound; the first 10 maps of each
    task re-play in the env (all 300, under perturbations too, in the slow test below)."""
    shipped = references.shipped_references()
    assert len(shipped) == 3 * len(envs.EVALUATION_SEEDS)
    for task in envs.TASKS:
        rows = [r for r in shipped if r["task"] == task]
        assert sorted(r["instance_seed"] for r in rows) == list(envs.EVALUATION_SEEDS)
        assert all(r["plan"].get("actions") for r in rows), "a shipped episode without actions"
        assert all(r["best_return"] <= r["upper_bound"] + 1e-9 for r in rows)
        sample = rows[:10]
        instances = [envs.make_instance(task, r["instance_seed"]) for r in sample]
        replayed = replay_actions(instances, [decode_actions(r["plan"]["actions"]) for r in sample])
        assert [v for v, _ in replayed] == [r["best_return"] for r in sample]


@pytest.mark.slow
@pytest.mark.shipped_references
def test_every_shipped_episode_gives_its_return_under_every_perturbation():
    """Issue 26: the start moved by ±1e-9 m in x and y, the slides rotated by the start heading
    (planners.check_robust, an independent replay through mujoco.rollout and the rules): the
    recorded return, every time, for all 300 shipped episodes."""
    shipped = references.shipped_references()
    for task in envs.TASKS:
        rows = [r for r in shipped if r["task"] == task]
        instances = [envs.make_instance(task, r["instance_seed"]) for r in rows]
        checks = check_robust(instances, [decode_actions(r["plan"]["actions"]) for r in rows])
        for row, check in zip(rows, checks, strict=True):
            assert check.returns[0] == row["best_return"], (task, row["instance_seed"])
            assert check.robust, (task, row["instance_seed"], check.differing())


@pytest.mark.shipped_references
def test_a_new_store_starts_with_the_shipped_references(tmp_path):
    shipped = references.shipped_references()
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        [scores] = best_known("PointTSP", SEEDS[:1], store=store)
        record = store.get("PointTSP", SEEDS[0])
        [row] = [r for r in shipped if r["task"] == "PointTSP" and r["instance_seed"] == SEEDS[0]]
        assert record.best_return >= row["best_return"] > scores.scripted[0]
        assert scores.stored[0] == record.best_return  # what combrl solve's table reports
        assert len(store.all("PointTSP")) == len(envs.EVALUATION_SEEDS)


def test_the_solve_table_reports_both_bounds(solved):
    *_, scores = solved
    assert np.all(scores.bounds < scores.straight_bounds)  # the inertial proof is the tighter one
    table = format_summary(scores)
    assert "| straight-line bound |" in table
    assert f"| {scores.straight_bounds.mean():.3f} |" in table


def test_a_new_bound_below_a_stored_return_is_a_soundness_error(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        # A return no trajectory can reach (above the inertial bound, 29.16, below the
        # straight-line one, 30.29), as a store of an unsound earlier version might hold.
        store.offer("PointTSP", SEEDS[0], 29.9, method="m", version="v", plan=None)
        with pytest.raises(SoundnessError, match="29.900000 exceeds its certified upper bound"):
            best_known("PointTSP", SEEDS[:1], store=store)
        assert store.get("PointTSP", SEEDS[0]).upper_bound is None  # nothing was recorded
