"""Nothing lost, nothing silently wrong: the reported cases of run folders, episode records,
excluded maps and user policies, each as the test named after it."""

import csv
import json
import sqlite3

import numpy as np
import pytest

from combrl import cli
from combrl.evaluation import BestKnownStore, StoreError, evaluate, write_report
from combrl.evaluation.runner import PolicyError
from combrl.rl import RunFolderError, Trainer, preset, train

SMALL = dict(num_envs=4, steps_per_update=256, minibatch_size=128, epochs=1, hidden=16)
MAPS = [1_000_000, 1_000_001]


def _rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


# --- case 1: training into an existing run folder destroyed the run -------------------------


def test_case1_a_fresh_run_refuses_a_folder_that_holds_a_run(tmp_path):
    config = preset("ppo-1", "PointTSP", **SMALL)
    train("PointTSP", config, frames=256, out=tmp_path, seed=1)
    checkpoint = (tmp_path / "checkpoint.pt").read_bytes()
    log = (tmp_path / "progress.csv").read_text()
    with pytest.raises(RunFolderError, match="--resume .* --overwrite"):
        train("PointTSP", config, frames=256, out=tmp_path, seed=1)
    assert (tmp_path / "checkpoint.pt").read_bytes() == checkpoint
    assert (tmp_path / "progress.csv").read_text() == log
    assert len(list((tmp_path / "tensorboard").iterdir())) == 1  # no second events file
    # --overwrite starts afresh: one run's rows, one events file.
    train("PointTSP", config, frames=256, out=tmp_path, seed=2, overwrite=True)
    assert [r["frames"] for r in _rows(tmp_path / "progress.csv")] == ["256"]
    assert len(list((tmp_path / "tensorboard").iterdir())) == 1
    assert json.loads((tmp_path / "config.json").read_text())["seed"] == 2


# --- case 2: one bad run folder broke the whole report; resume kept a duplicate row -----------


def test_case2_resume_trims_the_log_to_the_checkpoint(tmp_path):
    config = preset("ppo-1", "PointTSP", **SMALL)
    train("PointTSP", config, frames=512, out=tmp_path)
    # A crash between the log append and the checkpoint write: the log is one update ahead.
    rows = _rows(tmp_path / "progress.csv")
    with open(tmp_path / "progress.csv", "a", newline="") as handle:
        csv.DictWriter(handle, fieldnames=list(rows[0])).writerow({**rows[-1], "frames": "768", "update": "3"})
    trainer = Trainer.resume(tmp_path)
    trainer.train(768)
    trainer.close()
    assert [r["frames"] for r in _rows(tmp_path / "progress.csv")] == ["256", "512", "768"]


def _store_with_episodes(tmp_path) -> str:
    store_path = tmp_path / "s.sqlite"
    with BestKnownStore(store_path) as store:
        evaluate("scripted", "ColourMatch", seeds=MAPS, episodes=1, store=store)
    return str(store_path)


def test_case2_one_bad_run_folder_is_skipped_with_a_warning(tmp_path):
    store_path = _store_with_episodes(tmp_path)
    runs = tmp_path / "runs"
    (runs / "good").mkdir(parents=True)
    (runs / "good" / "progress.csv").write_text("frames,episode_return_mean\n100,1.0\n200,2.0\n")
    (runs / "twice").mkdir()
    (runs / "twice" / "progress.csv").write_text("frames,episode_return_mean\n100,1.0\n100,1.5\n200,2.0\n")
    (runs / "garbled").mkdir()
    (runs / "garbled" / "progress.csv").write_bytes(b"frames,episode_return_mean\n\xff\xfe,zz\n")
    with BestKnownStore(store_path) as store:
        index = write_report(store, tmp_path / "report", runs=runs).read_text()
    assert "Warning: 2 training run folder(s) skipped" in index
    assert "twice: its frames do not increase" in index and "garbled" in index
    assert "learning_curves.png" in index  # the good run still has its curve


# --- case 3: episodes silently overwritten ------------------------------------------------------


def test_case3_another_evaluation_seed_adds_episodes_instead_of_replacing_them(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        first = evaluate("random", "PointTSP", seeds=MAPS, episodes=2, seed=0, store=store)
        second = evaluate("random", "PointTSP", seeds=MAPS, episodes=2, seed=7, store=store)
        again = evaluate("random", "PointTSP", seeds=MAPS, episodes=2, seed=7, store=store)
        assert (first.added, first.replaced) == (4, 0)
        assert (second.added, second.replaced) == (4, 0)
        assert (again.added, again.replaced) == (0, 4)  # the same evaluation run twice
        rows = store.episodes()
        assert len(rows) == 8 and sorted({r.eval_seed for r in rows}) == [0, 7]


def test_case3_a_repeated_map_is_refused_up_front(tmp_path, capsys):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        with pytest.raises(ValueError, match="more than once"):
            evaluate("random", "PointTSP", seeds=[1_000_000, 1_000_000, 1_000_001], episodes=2, store=store)
        assert store.episodes() == []
    assert (
        cli.main(
            [
                "evaluate",
                "--policy",
                "random",
                "--task",
                "pointtsp",
                "--instances",
                "1000000,1000000,1000001",
                "--episodes",
                "2",
                "--store",
                str(tmp_path / "s.sqlite"),
            ]
        )
        == 2
    )
    assert "more than once" in capsys.readouterr().err


def test_case3_a_version_1_store_is_migrated_keeping_its_episodes(tmp_path):
    store_path = _store_with_episodes(tmp_path)
    # Turn the file back into the version-1 layout (no eval_seed in the key).
    with sqlite3.connect(store_path) as db:
        cols = [r[1] for r in db.execute("PRAGMA table_info(episodes)") if r[1] != "eval_seed"]
        db.execute("ALTER TABLE episodes RENAME TO new")
        db.execute(f"CREATE TABLE episodes AS SELECT {', '.join(cols)} FROM new")
        db.execute("DROP TABLE new")
        db.execute("PRAGMA user_version = 1")
    with BestKnownStore(store_path) as store:
        rows = store.episodes()
        assert len(rows) == 2 and all(r.eval_seed == 0 for r in rows)
        evaluate("scripted", "ColourMatch", seeds=MAPS, episodes=1, seed=3, store=store)
        assert len(store.episodes()) == 4


# --- case 6: normalised scores quietly computed on fewer maps -----------------------------------


def test_case6_maps_without_a_best_known_score_are_counted_in_index_md(tmp_path):
    store_path = tmp_path / "s.sqlite"
    with BestKnownStore(store_path) as store:
        evaluate("random", "PointTSP", seeds=range(1_000_000, 1_000_010), episodes=1, store=store)
        zero = sum(1 for r in store.all() if r.best_return is not None and r.best_return <= 0)
        index = write_report(store, tmp_path / "report").read_text()
    used = 10 - zero
    assert zero > 0, "the test needs maps where a random policy scores 0"
    assert f"normalised scores on {used} of the 10 maps: {zero} have no positive best-known score" in index
    section = index[index.index("## Normalised return") :]
    assert "Computed on:" in section and f"{zero} have no positive best-known score" in section
    visits = index[index.index("## PointTSP: cumulative time to visit i zones") :]
    assert "Computed on:" in visits and "random on PointTSP: 1 training seed(s) × 10 maps × 1 episodes" in visits


# --- case 8: the smaller ones -------------------------------------------------------------------


def test_case8_report_does_not_write_a_schema_into_an_empty_file(tmp_path, capsys):
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    with pytest.raises(StoreError, match="is empty"):
        BestKnownStore(empty, create=False)
    assert cli.main(["report", "--store", str(empty), "--out", str(tmp_path / "r")]) == 2
    assert "is empty" in capsys.readouterr().err
    assert empty.stat().st_size == 0


def wrong_signature():
    """A module:callable policy factory that takes no env."""
    return lambda obs, env: np.zeros((env.num_envs, 2))


def raises(env):
    def policy(obs, env):
        raise KeyError("zones")

    return policy


def wrong_shape(env):
    return lambda obs, env: np.zeros(3)


@pytest.mark.parametrize(
    "name, message",
    [
        ("wrong_signature", "factory\\(env\\) failed: TypeError"),
        ("raises", "raised KeyError"),
        ("wrong_shape", "returned actions of shape \\(3,\\)"),
    ],
)
def test_case8_a_broken_module_policy_is_a_clear_error(name, message, tmp_path, capsys):
    spec = f"tests.test_nothing_lost:{name}"
    with pytest.raises(PolicyError, match=message):
        evaluate(spec, "PointTSP", seeds=MAPS[:1], episodes=1)
    assert (
        cli.main(
            [
                "evaluate",
                "--policy",
                spec,
                "--task",
                "pointtsp",
                "--instances",
                "1000000",
                "--episodes",
                "1",
                "--store",
                str(tmp_path / "s.sqlite"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_case8_train_frames_0_writes_nothing_and_fails(tmp_path, capsys):
    assert cli.main(["train", "--frames", "0", "--out", str(tmp_path / "run")]) == 2
    assert "frames must be >= 1" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_case8_resume_and_evaluate_take_a_run_folder_or_its_checkpoint(tmp_path):
    train("PointTSP", preset("ppo-1", "PointTSP", **SMALL), frames=256, out=tmp_path / "run")
    by_folder = evaluate(str(tmp_path / "run"), "PointTSP", seeds=MAPS[:1], episodes=1)
    by_file = evaluate(str(tmp_path / "run" / "checkpoint.pt"), "PointTSP", seeds=MAPS[:1], episodes=1)
    assert np.array_equal(by_folder.returns, by_file.returns)
    assert cli.main(["train", "--resume", str(tmp_path / "run" / "checkpoint.pt"), "--frames", "512"]) == 0
    assert cli.main(["train", "--resume", str(tmp_path / "run"), "--frames", "768"]) == 0
    assert [r["frames"] for r in _rows(tmp_path / "run" / "progress.csv")] == ["256", "512", "768"]
