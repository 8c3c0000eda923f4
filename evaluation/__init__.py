"""combrl evaluation: best-known scores, the evaluation runner, the store, statistics and reports.

The three uses, from Python (the ``combrl`` commands ``solve``, ``evaluate`` and ``report`` call
exactly these)::

    from combrl.evaluation import BestKnownStore, best_known, evaluate, write_report

    with BestKnownStore("results/best_known.sqlite") as store:
        scores = best_known(["PointTSP"], store=store)       # plan, bound, drive, record
        result = evaluate("scripted", "PointTSP", store=store)
        write_report(store, "results/report")

``evaluation.refine.refine_best_known`` (``combrl refine``) retimes the store's best episodes
through a torch model of the robot; it is not imported here, so ``import evaluation`` does not
import torch.
"""

from .best_known import BASELINE_METHOD, OPTIMISED_METHOD, SoundnessError, TaskScores, best_known, format_summary
from .demo import DemoEpisode, demo_baseline
from .references import Replayed, ensure_references, replay, shipped_references
from .report import ReportError, write_report
from .runner import EvaluationResult, PolicyError, RandomPolicy, evaluate, policy_factory, record_evaluation
from .store import (
    APPLICATION_ID,
    DEFAULT_STORE_PATH,
    SCHEMA_VERSION,
    BestKnown,
    BestKnownStore,
    EpisodeRow,
    StoreError,
)
from .video import VideoResult, record_episode

__all__ = [
    "APPLICATION_ID",
    "BASELINE_METHOD",
    "OPTIMISED_METHOD",
    "DEFAULT_STORE_PATH",
    "SCHEMA_VERSION",
    "BestKnown",
    "BestKnownStore",
    "DemoEpisode",
    "EpisodeRow",
    "EvaluationResult",
    "PolicyError",
    "RandomPolicy",
    "Replayed",
    "ReportError",
    "SoundnessError",
    "StoreError",
    "TaskScores",
    "VideoResult",
    "best_known",
    "demo_baseline",
    "ensure_references",
    "evaluate",
    "format_summary",
    "policy_factory",
    "record_episode",
    "record_evaluation",
    "replay",
    "shipped_references",
    "write_report",
]
