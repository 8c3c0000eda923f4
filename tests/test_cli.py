"""The command line, end to end (in-process, through ``combrl_cli.main``)."""

import json
import sqlite3
from pathlib import Path

import pytest

import combrl_cli

DATA = Path(__file__).parent / "planners" / "data"


def test_plan_prints_known_optima_as_json(capsys):
    for name, optimum in [("burma14.tsp", 3323), ("ulysses16.tsp", 6859)]:
        assert combrl_cli.main(["plan", str(DATA / name), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["cost"] == optimum and out["optimal"] is True and out["method"] == "exact"
        assert out["tour"][0] == out["tour"][-1] == 1  # TSPLIB numbering, closed from node 1
        assert sorted(out["tour"][:-1]) == list(range(1, len(out["tour"])))
        assert out["runtime_s"] >= 0


def test_plan_with_ortools_is_never_better_than_the_optimum(capsys):
    assert combrl_cli.main(["plan", str(DATA / "burma14.tsp"), "--method", "ortools",
                            "--time-limit", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cost"] >= 3323 and out["method"] == "ortools"


def test_plan_reports_malformed_files_with_the_line(tmp_path, capsys):
    bad = tmp_path / "bad.tsp"
    bad.write_text("NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\n"
                   "NODE_COORD_SECTION\n1 0 0\n2 3\n3 0 4\nEOF\n")
    assert combrl_cli.main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "line 7" in err and "bad.tsp" in err


def test_plan_unknown_file(capsys):
    assert combrl_cli.main(["plan", "/nonexistent/file.tsp"]) == 2
    assert "error" in capsys.readouterr().err


def test_solve_records_best_known_scores(tmp_path, capsys):
    store = tmp_path / "scores.sqlite"
    args = ["solve", "--task", "pointtsp", "--instances", "1000000-1000002", "--store", str(store)]
    assert combrl_cli.main(args) == 0
    out = capsys.readouterr().out
    assert "PointTSP (3 maps" in out and "| mean return |" in out
    with sqlite3.connect(store) as db:
        rows = db.execute("SELECT instance_seed, best_return, upper_bound FROM best_known").fetchall()
    assert len(rows) == 3
    assert all(15 < best <= bound for _, best, bound in rows)
    # Solving again cannot lower a score: the second run sets no new best.
    assert combrl_cli.main(args) == 0
    assert "| 0 |" in capsys.readouterr().out


def test_solve_rejects_bad_seed_lists(capsys):
    assert combrl_cli.main(["solve", "--instances", "ten"]) == 2
    assert "bad seed list" in capsys.readouterr().err


def test_train_reports_bad_input(tmp_path, capsys):
    assert combrl_cli.main(["train", "--task", "snake", "--out", str(tmp_path)]) == 2
    assert "unknown task 'snake'" in capsys.readouterr().err
    assert combrl_cli.main(["train", "--resume", str(tmp_path / "nothing")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
