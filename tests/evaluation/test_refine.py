"""combrl refine's library half: which maps it retimes, and what it refuses."""

import pytest

from combrl.evaluation import BestKnownStore
from combrl.evaluation.refine import refine_best_known


def test_a_score_without_actions_is_skipped_and_the_store_unchanged(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        store.offer("PointTSP", 6, 20.0, method="hand", version="test", plan=None)
        [scores] = refine_best_known("PointTSP", [6], store=store)
        assert scores.skipped == (6,) and scores.seeds == () and scores.raised == 0
        assert store.get("PointTSP", 6).best_return == 20.0


def test_only_the_tsp_tasks_are_retimed(tmp_path):
    with pytest.raises(ValueError, match="cooldowns"):
        refine_best_known(["PointTSP", "ColourMatch"], [6], store=tmp_path / "s.sqlite")
    with pytest.raises(ValueError, match="no instance seeds"):
        refine_best_known("PointTSP", [], store=tmp_path / "s.sqlite")


def test_the_summary_names_the_maps_it_could_not_retime(tmp_path):
    from combrl.evaluation.refine import format_refine_summary

    with BestKnownStore(tmp_path / "s.sqlite") as store:
        store.offer("TimedTSP", 7, 20.0, method="hand", version="test", plan=None)
        [scores] = refine_best_known("timedtsp", [7], store=store)
    assert (
        format_refine_summary(scores) == "TimedTSP (0 maps retimed, margin 0.02 m; 1 without an episode to retime: 7)"
    )
