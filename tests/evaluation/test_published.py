"""The reference scores shipped with the package: the paper's reported means and this toolkit's own
study points, every episode of them, which a report shows beside a user's methods and never stores."""

import numpy as np

from combrl import envs
from combrl.envs import EVALUATION_SEEDS
from combrl.evaluation import BestKnownStore
from combrl.evaluation.published import study_scores
from combrl.evaluation.report import reference_table


def test_study_points_hold_every_episode_on_the_evaluation_maps_with_their_provenance():
    points = study_scores("pointtsp")
    assert points, "the package ships the reference learner's PointTSP points"
    for point in points:
        assert point.task == "PointTSP" and point.learner == "reference" and point.network.startswith("paper-")
        assert point.instance_seeds == tuple(EVALUATION_SEEDS) and point.returns.shape == (len(point.seeds), 100, 5)
        assert np.all((point.returns >= 0) & (point.returns <= envs.TASKS["PointTSP"].n_zones + 1))
        assert f"{point.frames / 1e6:.2f} M frames" in point.provenance and point.method.endswith(f"@{point.frames}")


def test_a_report_shows_study_points_labelled_and_normalised_and_stores_none_of_them(tmp_path):
    path = tmp_path / "store.sqlite"
    with BestKnownStore(path) as store:
        for seed in EVALUATION_SEEDS[:10]:  # best-known scores for ten maps only
            store.offer("PointTSP", seed, 20.0, method="scripted", version="test")
        table = reference_table([], "PointTSP", ("studies",), store)
        assert not store.episodes()
    lines = [line for line in table.splitlines()[2:]]
    assert len(lines) == len(study_scores("PointTSP"))
    means = [float(line.split("|")[2]) for line in lines]
    assert means == sorted(means, reverse=True)
    for line in lines:
        assert "combrl study (reference learner" in line and "100 maps × 5 episodes; normalised IQM" in line
    assert "paper (reported mean" not in table  # only what was asked for


def test_the_shipped_study_points_are_the_study_stores(benchmark_script):
    import gzip
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    module = benchmark_script("ship_study_scores")
    shipped = json.loads(gzip.decompress((root / "evaluation" / "data" / "study_scores.json.gz").read_bytes()))
    assert shipped["points"] == module.study_points(), "run: python benchmarks/ship_study_scores.py"
