"""Bad input to the planners: each reported case fails with a PlanError/FormatError that says what
to change, never a traceback, a MemoryError or a run without end."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from combrl import cli
from combrl.planners import FormatError, PlanError, SolverOptions, TSPProblem, _pythontsp, read_problem, solve
from combrl.planners.files import MAX_NODES, read_tsplib, read_tsptw

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[2]


def random_tsp(n: int, seed: int = 0) -> TSPProblem:
    xy = np.random.default_rng(seed).uniform(0, 100, (n, 2))
    return TSPProblem(np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1)), closed=True)


@pytest.fixture
def dp_must_not_run(monkeypatch):
    """Without the guard the DP on these sizes never returns: fail at once instead of hanging."""

    def refuse(*args, **kwargs):
        raise AssertionError("python-tsp's DP was called on a problem beyond its size limit")

    monkeypatch.setattr(_pythontsp, "solve_tsp_dynamic_programming", refuse)


# --- 1. python-tsp's exact DP has a size guard ------------------------------------------------


def test_case5_plan_att48_with_python_tsp_is_refused_naming_other_backends(dp_must_not_run, capsys):
    assert cli.main(["plan", str(DATA / "att48.tsp"), "--method", "python-tsp"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("combrl plan: error: python-tsp's exact DP handles up to"), err
    assert "this problem has 48" in err
    assert "ortools" in err and "python-tsp-heuristic" in err


def test_python_tsp_just_above_its_limit_points_to_method_exact(dp_must_not_run):
    n = _pythontsp.PYTHON_TSP_MAX_NODES + 1  # still within max_exact_nodes (18)
    expected = r"up to 16 nodes .*; this problem has 17: use method 'exact' \(--method exact\)"
    with pytest.raises(PlanError, match=expected):
        solve(random_tsp(n), SolverOptions(method="python-tsp"))
    # Our Held–Karp does solve it, as the message promises.
    assert solve(random_tsp(n), SolverOptions(method="exact")).optimal


def test_python_tsp_honours_max_exact_nodes_like_the_exact_backend(dp_must_not_run):
    with pytest.raises(PlanError, match="up to 5 nodes.*has 7: use method 'ortools' or 'python-tsp-heuristic'"):
        solve(random_tsp(7), SolverOptions(method="python-tsp", max_exact_nodes=5))


def test_python_tsp_within_its_limit_still_solves():
    _pythontsp.check_exact_size(_pythontsp.PYTHON_TSP_MAX_NODES, SolverOptions())  # no error
    problem = random_tsp(6)
    plan = solve(problem, SolverOptions(method="python-tsp", max_exact_nodes=6))
    assert plan.optimal and plan.cost == pytest.approx(solve(problem).cost)


def test_python_tsp_heuristic_has_no_size_limit():
    plan = solve(read_problem(DATA / "att48.tsp"), SolverOptions(method="python-tsp-heuristic", time_limit_s=0.2))
    assert sorted(plan.order) == list(range(1, 48))


# --- 2. header counts are checked against the data before anything is allocated -------------


def _with_dimension(text: str, dimension: int) -> str:
    return (
        "\n".join(f"DIMENSION : {dimension}" if line.startswith("DIMENSION") else line for line in text.splitlines())
        + "\n"
    )


def _peak_bytes(read, path) -> tuple[int, Exception | None]:
    """Peak traced allocation (numpy's arrays included) while ``read(path)`` runs."""
    tracemalloc.start()
    try:
        read(path)
        error = None
    except Exception as caught:  # noqa: BLE001 - the caller checks which
        error = caught
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak, error


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


def test_case8_typo_dimension_1e9_is_a_format_error_at_its_line(tmp_path):
    path = tmp_path / "att48.tsp"
    path.write_text(_with_dimension((DATA / "att48.tsp").read_text(), 1_000_000_000))
    # In a child under a 4 GiB address-space limit: the old reader allocated a 16 GB array and
    # then a set of 10^9 ints, which here fails fast with a MemoryError instead of swamping the host.
    code = (
        "import sys\n"
        "from combrl.planners import FormatError, read_problem\n"
        "try:\n"
        "    read_problem(sys.argv[1])\n"
        "except FormatError as error:\n"
        "    print(error)\n"
    )
    child = subprocess.run(
        [sys.executable, "-c", code, str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limit_memory,
        # One BLAS thread: each reserves address space, and a many-core host would reach the limit.
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    )
    assert child.returncode == 0, child.stderr[-2000:]
    assert child.stdout.strip() == (
        "att48.tsp, line 4: DIMENSION 1000000000 is more than the 10000 nodes these readers "
        "support (the cost matrix is dense, n × n); check the value"
    )


def test_dimension_above_max_nodes_is_refused_before_reading_data(tmp_path):
    path = tmp_path / "big.tsp"
    path.write_text(
        f"NAME: big\nTYPE: TSP\nDIMENSION: {MAX_NODES + 1}\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\n"
    )
    with pytest.raises(FormatError, match=rf"big\.tsp, line 3: DIMENSION {MAX_NODES + 1} is more than"):
        read_tsplib(path)


def test_dimension_larger_than_the_coordinates_fails_on_the_data_without_allocating(tmp_path):
    path = tmp_path / "att48.tsp"
    path.write_text(_with_dimension((DATA / "att48.tsp").read_text(), MAX_NODES))
    peak, error = _peak_bytes(read_tsplib, path)
    assert isinstance(error, FormatError), error
    assert str(error) == (
        f"att48.tsp, line 54: NODE_COORD_SECTION lists 48 nodes but DIMENSION is {MAX_NODES} on "
        "line 4 (node 49 missing)"
    )
    assert peak < 2 << 20, peak


def test_dimension_larger_than_the_weights_counts_them_before_allocating(tmp_path):
    path = tmp_path / "x.tsp"
    path.write_text(
        "NAME: x\nDIMENSION: 9000\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: UPPER_ROW\n"
        "EDGE_WEIGHT_SECTION\n1 2 3\n4 5 6\nEOF\n"
    )
    peak, error = _peak_bytes(read_tsplib, path)
    assert isinstance(error, FormatError), error
    assert str(error) == (
        "x.tsp, line 7: EDGE_WEIGHT_SECTION ends after 6 of the 40495500 weights of a 9000-node "
        "UPPER_ROW (DIMENSION 9000 on line 2)"
    )
    assert peak < 2 << 20, peak  # the old reader built 9000² cell indices first (~1.3 GB)


def test_tsptw_node_count_1e9_is_a_format_error_at_line_1(tmp_path):
    path = tmp_path / "n3.txt"
    path.write_text("1000000000\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9\n0 9\n")
    with pytest.raises(FormatError, match=r"n3\.txt, line 1: the node count 1000000000 is more than the 10000"):
        read_tsptw(path)


def test_tsptw_node_count_typo_fails_on_the_first_row_without_allocating(tmp_path):
    path = tmp_path / "n3.txt"
    path.write_text("9000\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9\n0 9\n")
    peak, error = _peak_bytes(read_tsptw, path)
    assert isinstance(error, FormatError), error
    assert str(error) == "n3.txt, line 2: expected 9000 travel times in matrix row 0, got 3"
    assert peak < 2 << 20, peak  # the old reader made a 9000 × 9000 matrix first (648 MB)


def test_a_plan_validates_itself_as_its_docstring_promises():
    from combrl.planners import Plan, PlanError

    good = dict(cost=3.0, objective="length", optimal=True, method="exact", runtime_s=0.0)
    Plan(order=(1, 2, 3), **good)
    with pytest.raises(PlanError, match="visits a node twice"):
        Plan(order=(1, 2, 1), **good)
    with pytest.raises(PlanError, match="other than the start"):
        Plan(order=(0, 1), **good)
    with pytest.raises(PlanError, match="non-negative"):
        Plan(order=(1, -2), **good)
    assert Plan(order=(1, 2, 1), revisits=True, **good).order == (1, 2, 1)  # ColourMatch plans
    with pytest.raises(PlanError, match="one arrival time per visit"):
        Plan(order=(1, 2), arrivals=(1.0,), **good)
    with pytest.raises(PlanError, match="cannot be optimal"):
        Plan(order=(1,), interrupted=True, **good)
