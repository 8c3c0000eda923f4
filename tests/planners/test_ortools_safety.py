"""OR-Tools' integer scaling and its stop rules: each reported case, named after it.

Case 4: a fixed ×1000 scale rounded weights of 1e-4 to zeros (a tour +50-67 % over the optimum,
labelled optimal), overflowed int64 on coordinates of 4e15 (+10-20 %, no warning) and turned
1e17 into "found no tour (status 3)". Case 7: Ctrl-C waited out the time limit, unchecked limits
(inf, 1e30, 1e12) crashed or ran for hours, and guided local search used the whole limit even on
14 nodes.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from combrl import cli, envs
from combrl.planners import PlanError, SolverOptions, TSPProblem, TSPTWProblem, _ortools, read_problem, solve
from combrl.planners.problems import DeadlineTSPProblem
from combrl.planners.solve import PlanInterrupted

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[2]
FAST = SolverOptions(method="ortools", time_limit_s=0.3)
EXACT = SolverOptions(method="exact")


@pytest.fixture(autouse=True)
def _ctrl_c_delivered():
    """Ctrl-C as at a terminal: a shell starts background jobs (CI's too) with SIGINT ignored,
    which Python then leaves ignored, and a test of Ctrl-C would test nothing."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def write_explicit(path: Path, matrix: np.ndarray, digits: int) -> Path:
    rows = "\n".join(" ".join(f"{x:.{digits}f}" for x in row) for row in matrix)
    path.write_text(
        f"NAME: {path.stem}\nTYPE: ATSP\nDIMENSION: {len(matrix)}\nEDGE_WEIGHT_TYPE: EXPLICIT\n"
        f"EDGE_WEIGHT_FORMAT: FULL_MATRIX\nEDGE_WEIGHT_SECTION\n{rows}\nEOF\n"
    )
    return path


def write_euc2d(path: Path, xy: np.ndarray) -> Path:
    rows = "\n".join(f"{i + 1} {x:.0f} {y:.0f}" for i, (x, y) in enumerate(xy))
    path.write_text(
        f"NAME: {path.stem}\nTYPE: TSP\nDIMENSION: {len(xy)}\nEDGE_WEIGHT_TYPE: EUC_2D\n"
        f"NODE_COORD_SECTION\n{rows}\nEOF\n"
    )
    return path


def tiny_weights(seed: int) -> np.ndarray:
    w = np.random.default_rng(seed).uniform(0.5e-4, 1.5e-4, (8, 8))
    np.fill_diagonal(w, 0.0)
    return w


def euclidean(n: int, seed: int, size: float = 100.0) -> np.ndarray:
    xy = np.random.default_rng(seed).uniform(0, size, (n, 2))
    return np.linalg.norm(xy[:, None] - xy[None], axis=-1)


# --------------------------------------------------------------------------- case 4


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_case4_explicit_weights_of_1e_4_give_the_exact_optimum(tmp_path, seed):
    # As a file gives them: decimals (7 places). Grid data, so an exact scale (10^7) is used.
    problem = read_problem(write_explicit(tmp_path / "tiny.atsp", tiny_weights(seed), 7))
    best = solve(problem, EXACT).cost
    plan = solve(problem, FAST)
    assert plan.cost == pytest.approx(best, rel=1e-12), "the old ×1000 gave +25 … 67 % here"
    assert _ortools.tsp_scale(problem, FAST).exact


def test_case4_float_weights_of_1e_4_give_the_exact_optimum_and_no_false_proof():
    problem = TSPProblem(tiny_weights(7), closed=True)
    scale = _ortools.tsp_scale(problem, FAST)
    assert not scale.exact and scale.factor >= 1e10  # float data, scaled from its own range
    plan = solve(problem, FAST)
    assert plan.cost == pytest.approx(solve(problem, EXACT).cost, rel=1e-9)
    assert not plan.optimal  # a rounded model proves nothing


def test_case4_a_proof_on_a_rounded_model_is_not_reported_optimal():
    # Forcing the old ×1000: every weight rounds to 0, OR-Tools reports ROUTING_OPTIMAL (the
    # objective meets its trivial bound) for an arbitrary tour. It must not be called optimal.
    problem = TSPProblem(tiny_weights(4), closed=True)
    forced = SolverOptions(method="ortools", time_limit_s=0.3, cost_scale=1000, auto_scale=False)
    plan = solve(problem, forced)
    assert not plan.optimal
    assert plan.cost > solve(problem, EXACT).cost  # indeed wrong: why the flag matters


def test_case4_integer_costs_keep_the_historic_scale_and_may_be_proved():
    # Integers (TSPLIB) are exact at ×1000: the model OR-Tools sees is bit-for-bit the old one.
    problem = read_problem(DATA / "burma14.tsp")
    assert _ortools.tsp_scale(problem, FAST) == _ortools._Scale(1000.0, True)
    zeros = TSPProblem(np.zeros((5, 5)), closed=True)  # the trivial bound is met: a real proof
    assert solve(zeros, FAST).optimal


def test_case4_coordinates_of_4e15_solve_exactly(tmp_path):
    xy = np.random.default_rng(1).uniform(0, 4e15, (14, 2))
    problem = read_problem(write_euc2d(tmp_path / "big.tsp", xy))
    assert _ortools.tsp_scale(problem, FAST) == _ortools._Scale(1.0, True)  # whole units, no overflow
    # The same tour (maybe reversed: float sums then differ in the last bit); the old ×1000: +10 %.
    assert solve(problem, FAST).cost == pytest.approx(solve(problem, EXACT).cost, rel=1e-15)


def test_case4_coordinates_of_1e17_are_refused_for_their_magnitude(tmp_path, monkeypatch):
    xy = np.random.default_rng(2).uniform(0, 1e17, (14, 2))
    problem = read_problem(write_euc2d(tmp_path / "huge.tsp", xy))

    def no_model(*args, **kwargs):
        raise AssertionError("a model was built before the sums were checked")

    monkeypatch.setattr(_ortools.pywrapcp, "RoutingModel", no_model)
    with pytest.raises(PlanError, match="too large in magnitude") as refused:
        solve(problem, FAST)
    message = str(refused.value)
    assert "2^53" in message and "method='exact'" in message and "status" not in message


def test_case4_a_fixed_scale_that_would_overflow_is_refused():
    problem = TSPProblem(euclidean(10, 3, size=4e15), closed=True)
    forced = SolverOptions(method="ortools", cost_scale=1000, auto_scale=False)
    with pytest.raises(PlanError, match=r"cost_scale=1000 is too large .* auto_scale=True"):
        solve(problem, forced)


def test_case4_costs_spanning_too_many_orders_of_magnitude_are_refused():
    # Floats: a cycle of arcs ~1e-9 (the optimum costs ~1e-8) among arcs ~1e3 … 1e4. Rounding
    # to 1e-6 of the optimum needs a scale whose sums would leave int64.
    rng = np.random.default_rng(8)
    cost = rng.uniform(1e3, 1e4, (8, 8))
    for i in range(8):
        cost[i, (i + 1) % 8] = rng.uniform(0.5e-9, 1.5e-9)
    with pytest.raises(PlanError, match="orders of magnitude.*method='exact'"):
        solve(TSPProblem(cost, closed=True), FAST)


def test_case4_tsptw_and_deadline_times_far_beyond_any_route_are_clipped_not_overflowed():
    travel = np.rint(euclidean(7, 9))
    # "Open" windows written as 1e30: the old code scaled them to int64 garbage.
    open_windows = TSPTWProblem(travel, ready=np.zeros(7), due=np.full(7, 1e30), closed=True)
    plan = solve(open_windows, FAST)
    assert plan.cost == pytest.approx(solve(open_windows, EXACT).cost)
    loose = DeadlineTSPProblem(travel, np.full(7, 1e30))
    assert solve(loose, FAST).visits == 6


def test_case4_time_magnitudes_are_checked_like_costs():
    travel = np.rint(euclidean(6, 10) * 1e14)  # whole units up to ~1e16: beyond 2^48
    problem = TSPTWProblem(travel, ready=np.zeros(6), due=np.full(6, 1e18))
    with pytest.raises(PlanError, match="travel and window times are too large in magnitude"):
        solve(problem, FAST)


def test_eval_map_problems_keep_their_results():
    # Calibrated travel times (floats, ~10-100 steps): OR-Tools still finds the exact optimum.
    for seed in envs.EVALUATION_SEEDS[:3]:
        problem = _problem_for("PointTSP", seed)
        assert solve(problem, FAST).cost == pytest.approx(solve(problem, EXACT).cost, rel=1e-9)


def _problem_for(task: str, seed: int):
    from combrl.planners.robot import problem_for

    return problem_for(envs.make_instance(task, seed))


# --------------------------------------------------------------------------- case 7


@pytest.mark.parametrize("limit", [math.inf, 1e30, 1e12, 86400.5, 0, -1, math.nan])
def test_case7_time_limit_is_finite_positive_and_at_most_a_day(limit):
    with pytest.raises(PlanError, match=r"time_limit_s must be a finite number of seconds in \(0, 86400\]"):
        SolverOptions(method="ortools", time_limit_s=limit)


def test_case7_cli_refuses_an_infinite_time_limit_without_a_traceback(capsys):
    assert cli.main(["plan", str(DATA / "burma14.tsp"), "--method", "ortools", "--time-limit", "inf"]) == 2
    assert "at most 24 h" in capsys.readouterr().err


def test_case7_fourteen_nodes_with_a_10_s_limit_stop_once_converged():
    problem = read_problem(DATA / "burma14.tsp")
    began = time.perf_counter()
    plan = solve(problem, SolverOptions(method="ortools", time_limit_s=10))
    elapsed = time.perf_counter() - began
    assert plan.cost == 3323  # the known optimum
    assert elapsed < 3.0, f"took {elapsed:.2f} s: the default stall window is 1 s at 14 nodes"


def test_case7_stagnation_window_is_honoured_and_can_be_switched_off():
    problem = read_problem(DATA / "burma14.tsp")
    began = time.perf_counter()
    solve(problem, SolverOptions(method="ortools", time_limit_s=5, stagnation_s=0.2))
    assert time.perf_counter() - began < 1.5
    began = time.perf_counter()
    solve(problem, SolverOptions(method="ortools", time_limit_s=0.6, stagnation_s=math.inf))
    assert time.perf_counter() - began >= 0.5  # the whole limit, as before


def _sigint_on_solution(monkeypatch, after: int) -> None:
    """Send ourselves SIGINT at the ``after``-th solution OR-Tools reports."""
    seen = {"n": 0}
    original = _ortools._Watch._on_solution

    def on_solution(self):
        original(self)
        seen["n"] += 1
        if seen["n"] == after:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(_ortools._Watch, "_on_solution", on_solution)


def test_case7_ctrl_c_returns_the_best_tour_so_far_in_process(monkeypatch):
    problem = TSPProblem(euclidean(60, 11), closed=True)
    _sigint_on_solution(monkeypatch, after=3)
    began = time.perf_counter()
    with pytest.raises(PlanInterrupted) as stopped:
        solve(problem, SolverOptions(method="ortools", time_limit_s=20, stagnation_s=math.inf))
    assert time.perf_counter() - began < 2.0
    plan = stopped.value.plan
    assert plan.interrupted and not plan.optimal
    assert sorted(plan.order) == list(range(1, 60))
    assert plan.cost == pytest.approx(_ortools.path_cost(problem.cost, 0, plan.order, True))
    assert plan.to_dict()["interrupted"] is True
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_ctrl_c_before_any_tour_is_a_plain_keyboard_interrupt(monkeypatch):
    original = _ortools._model

    def model_then_sigint(*args):
        built = original(*args)
        os.kill(os.getpid(), signal.SIGINT)  # lands on our handler: the search stops at once
        return built

    monkeypatch.setattr(_ortools, "_model", model_then_sigint)
    with pytest.raises(KeyboardInterrupt) as stopped:
        solve(TSPProblem(euclidean(30, 12)), SolverOptions(method="ortools", time_limit_s=20))
    assert not isinstance(stopped.value, PlanInterrupted)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_case7_ctrl_c_in_timedtsp_keeps_the_models_solved_so_far(monkeypatch):
    problem = DeadlineTSPProblem(np.rint(euclidean(10, 13)), [0, 60, 70, 80, 90, 400, 400, 400, 400, 400])
    calls = {"n": 0}
    original = _ortools._deadline_route

    def route_then_sigint(*args):
        calls["n"] += 1
        if calls["n"] == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return original(*args)

    monkeypatch.setattr(_ortools, "_deadline_route", route_then_sigint)
    with pytest.raises(PlanInterrupted) as stopped:
        solve(problem, SolverOptions(method="ortools", time_limit_s=20, stagnation_s=0.2))
    assert calls["n"] == 2  # no model after the interrupt
    plan = stopped.value.plan
    assert plan.interrupted and plan.visits == len(plan.order) and plan.visits >= 1


def test_case7_a_callers_own_sigint_handler_is_still_called(monkeypatch):
    calls = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: calls.append(signum))
    try:
        _sigint_on_solution(monkeypatch, after=2)
        plan = solve(TSPProblem(euclidean(40, 14)), SolverOptions(method="ortools", time_limit_s=20))
    finally:
        signal.signal(signal.SIGINT, previous)
    assert calls == [signal.SIGINT]  # once, after the search stopped; it chose not to raise
    assert plan.interrupted and sorted(plan.order) == list(range(1, 40))


CHILD = """
import json, math, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal (see _ctrl_c_delivered)
import numpy as np
from combrl.planners import SolverOptions, TSPProblem, solve
from combrl.planners.solve import PlanInterrupted
xy = np.random.default_rng(0).uniform(0, 100, (100, 2))
problem = TSPProblem(np.linalg.norm(xy[:, None] - xy[None], axis=-1), closed=True)
print("solving", flush=True)
try:
    solve(problem, SolverOptions(method="ortools", time_limit_s=30, stagnation_s=math.inf))
except PlanInterrupted as stop:
    print(json.dumps(stop.plan.to_dict()), flush=True)
    sys.exit(130)
sys.exit(0)
"""


def test_case7_ctrl_c_stops_a_30_s_search_of_100_nodes_within_a_second():
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "solving"
        time.sleep(2.0)
        sent = time.perf_counter()
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=10)
        latency = time.perf_counter() - sent
    finally:
        child.kill()
    assert child.returncode == 130, err[-2000:]
    assert latency < 1.0, f"stopped {latency:.2f} s after Ctrl-C"
    plan = json.loads(out)
    assert plan["interrupted"] is True and plan["optimal"] is False
    assert sorted(plan["tour"][:-1]) == list(range(100)) and plan["tour"][0] == plan["tour"][-1] == 0
