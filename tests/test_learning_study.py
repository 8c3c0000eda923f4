"""The learning study's script on a tiny budget: points per seed, a resume that skips what it has,
weights-only points in the study store's protocol, CIs over seeds, and a finished run that keeps
no resume state (the study itself is far too long for the suite)."""

from __future__ import annotations

import csv
import dataclasses
import sys

import pytest

from combrl import envs
from combrl.evaluation import BestKnownStore

TINY = dict(steps_per_update=256, num_envs=16, minibatch_size=128, epochs=1, hidden=16)


@pytest.fixture
def study(tmp_path, monkeypatch, benchmark_script):
    """The script as a module, with tiny presets, 3 evaluation maps and its results in tmp_path."""
    module = benchmark_script("learning_study")
    real = module.preset
    monkeypatch.setattr(module, "preset", lambda name, task, **kw: dataclasses.replace(real(name, task, **kw), **TINY))
    monkeypatch.setattr(module, "RESULTS", tmp_path)
    monkeypatch.setattr(envs, "EVALUATION_SEEDS", envs.EVALUATION_SEEDS[:3])
    return module


def _run(module, tmp_path, *args):
    argv = ["learning_study.py", "--runs", str(tmp_path / "runs"), "--stores", str(tmp_path), *args]
    old, sys.argv = sys.argv, argv
    try:
        module.main()
    finally:
        sys.argv = old


def _rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_study_over_seeds_resumes_and_keeps_its_evidence(study, tmp_path):
    common = ["--task", "TimedTSP", "--methods", "ppo-0.99", "--episodes", "2", "--eval-every", "2", "--eval-maps", "2"]
    _run(study, tmp_path, *common, "--seeds", "0", "1", "--frames", "256", "512", "--until", "1=256", "--finish")
    rows = _rows(tmp_path / "learning_study_TimedTSP.csv")
    assert [(r["seed"], r["frames"], r["learner"]) for r in rows] == [
        ("0", "256", "reference"), ("0", "512", "reference"), ("1", "256", "reference"),
    ]  # fmt: skip
    run0, run1 = (
        tmp_path / "runs" / "TimedTSP" / "ppo-0.99" / "seed0",
        tmp_path / "runs" / "TimedTSP" / "ppo-0.99" / "seed1",
    )
    # Finished runs keep their points and logs, not their resume state.
    assert sorted(p.name for p in (run0 / "points").iterdir()) == ["256.pt", "512.pt"]
    assert not (run0 / "checkpoint.pt").exists() and not (run1 / "checkpoint.pt").exists()
    # The study passes its curve settings on: seed 0 evaluated at its second update only.
    assert [r["eval_return_mean"] != "" for r in _rows(run0 / "progress.csv")] == [False, True]
    with BestKnownStore(tmp_path / "study_store_TimedTSP.sqlite") as store:
        assert {(e.train_seed, e.method) for e in store.episodes(task="TimedTSP")} == {
            (0, "ppo-0.99@256"), (0, "ppo-0.99@512"), (1, "ppo-0.99@256"),
        }  # fmt: skip
        assert store.traces("TimedTSP") == []  # returns and entries only: the stores stay small
    seeds = _rows(tmp_path / "learning_study_TimedTSP_seeds.csv")
    first = next(r for r in seeds if r["frames"] == "256")
    assert first["seeds"] == "0 1" and float(first["ci_low"]) <= float(first["eval_return_mean"]) <= float(
        first["ci_high"]
    )
    assert int(first["episodes"]) == 2 * 3 * 2  # seeds × maps × episodes
    assert (first["learner"], first["network"]) == (rows[0]["learner"], rows[0]["network"])  # each table names them
    assert (tmp_path / "learning_study_TimedTSP.png").stat().st_size > 0
    # A method with one row of the earlier learner put back is another method, learner custom: also
    # when the row is a coefficient (the value loss's weight), which the learner's own rules allow.
    _run(study, tmp_path, "--task", "TimedTSP", "--methods", "ppo-0.99+value_coef=0.25", "--episodes", "1",
         "--seeds", "0", "--frames", "256")  # fmt: skip
    custom = [r for r in _rows(tmp_path / "learning_study_TimedTSP.csv") if r["method"] == "ppo-0.99+value_coef=0.25"]
    assert [(r["learner"], r["frames"]) for r in custom] == [("custom", "256")]
    # ... whose episodes go to the ablations' store, so the main store holds the study's own points.
    with BestKnownStore(tmp_path / "study_store_TimedTSP_ablation.sqlite") as store:
        assert {e.method for e in store.episodes()} == {"ppo-0.99+value_coef=0.25@256"}
    with BestKnownStore(tmp_path / "study_store_TimedTSP.sqlite") as store:
        assert all("+" not in e.method for e in store.episodes())
    custom_seeds = [r for r in _rows(tmp_path / "learning_study_TimedTSP_seeds.csv") if "+" in r["method"]]
    assert [int(r["episodes"]) for r in custom_seeds] == [3]  # its CI read from that store
    rows = [r for r in _rows(tmp_path / "learning_study_TimedTSP.csv") if r["method"] == "ppo-0.99"]
    with pytest.raises(SystemExit, match="bad override"):
        _run(study, tmp_path, "--methods", "ppo-0.99+entropi=sum")
    # Run again: every point is there, nothing is trained or evaluated twice.
    _run(study, tmp_path, *common, "--seeds", "0", "1", "--frames", "256", "512", "--until", "1=256", "--finish")
    assert [r for r in _rows(tmp_path / "learning_study_TimedTSP.csv") if r["method"] == "ppo-0.99"] == rows


@pytest.mark.slow  # a Zone-goals point is evaluated four times: its high level and three rules
def test_a_zone_goals_point_keeps_its_rule_based_high_levels_in_a_store_of_their_own(study, tmp_path):
    _run(study, tmp_path, "--task", "TimedTSP", "--methods", "zone-goals", "--episodes", "1", "--eval-every", "0",
         "--seeds", "0", "--frames", "256")  # fmt: skip
    with BestKnownStore(tmp_path / "study_store_TimedTSP.sqlite") as store:
        assert {e.method for e in store.episodes()} == {"zone-goals@256"}
    with BestKnownStore(tmp_path / "study_store_TimedTSP_high_level.sqlite") as store:
        assert {e.method for e in store.episodes()} == {
            "zone-goals@256[uniform]", "zone-goals@256[nearest]", "zone-goals@256[earliest-deadline]",
        }  # fmt: skip
        assert store.traces("TimedTSP") == []
    (row,) = _rows(tmp_path / "learning_study_TimedTSP.csv")
    assert all(row[k] != "" for k in ("high_uniform", "high_nearest", "high_earliest_deadline"))
