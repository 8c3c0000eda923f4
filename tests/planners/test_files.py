"""Readers of instance files: TSPLIB ``.tsp`` and López-Ibáñez–Blum TSPTW text files."""

from __future__ import annotations

import itertools
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from combrl.planners.files import FormatError, read_problem, read_tsplib, read_tsptw
from combrl.planners.problems import PlanError, TSPProblem, TSPTWProblem

DATA = Path(__file__).parent / "data"


def tour_length(cost: np.ndarray, tour_1based: list[int]) -> float:
    nodes = [k - 1 for k in tour_1based]
    return sum(cost[a, b] for a, b in zip(nodes, nodes[1:] + nodes[:1], strict=True))


# ---------------------------------------------------------------------------------------------
# Hand-made files, one per edge weight type, with matrices worked out by hand
# ---------------------------------------------------------------------------------------------


def test_euc_2d_by_hand():
    # (0,0) (3,0) (0,4): the 3-4-5 triangle; (1.5,2) is 2.5 from all three (nint(2.5) = 3, not
    # Python's round-half-even 2); (1,1) is sqrt2, sqrt5, sqrt10 and sqrt1.25 from the others.
    p = read_tsplib(DATA / "euc2d_5.tsp")
    assert isinstance(p, TSPProblem)
    assert (p.name, p.n, p.start, p.closed) == ("tiny_euc", 5, 0, True)
    expected = [
        [0, 3, 4, 3, 1],
        [3, 0, 5, 3, 2],
        [4, 5, 0, 3, 3],
        [3, 3, 3, 0, 1],
        [1, 2, 3, 1, 0],
    ]
    np.testing.assert_array_equal(p.cost, expected)


def test_ceil_2d_by_hand():
    p = read_tsplib(DATA / "ceil2d_5.tsp")
    # ceil: 3-4-5 stay exact, 2.5 -> 3, sqrt2 = 1.41 -> 2, sqrt5 = 2.24 -> 3, sqrt10 = 3.16 -> 4,
    # sqrt1.25 = 1.12 -> 2.
    expected = [
        [0, 3, 4, 3, 2],
        [3, 0, 5, 3, 3],
        [4, 5, 0, 3, 4],
        [3, 3, 3, 0, 2],
        [2, 3, 4, 2, 0],
    ]
    np.testing.assert_array_equal(p.cost, expected)


def test_att_by_hand():
    # r = sqrt((dx² + dy²) / 10); t = nint(r); d = t + 1 if t < r else t.
    #   (0,0)-(10,0):  r = sqrt(10)   = 3.162 -> t = 3 < r -> 4
    #   (0,0)-(0,30):  r = sqrt(90)   = 9.487 -> t = 9 < r -> 10
    #   (0,0)-(0,25):  r = sqrt(62.5) = 7.906 -> t = 8 > r -> 8
    #   (10,0)-(0,30): r = sqrt(100)  = 10    -> t = 10   -> 10
    #   (10,0)-(0,25): r = sqrt(72.5) = 8.515 -> t = 9 > r -> 9
    #   (0,30)-(0,25): r = sqrt(2.5)  = 1.581 -> t = 2 > r -> 2
    p = read_tsplib(DATA / "att_4.tsp")
    expected = [
        [0, 4, 10, 8],
        [4, 0, 10, 9],
        [10, 10, 0, 2],
        [8, 9, 2, 0],
    ]
    np.testing.assert_array_equal(p.cost, expected)
    for (a, b), d in {(0, 1): 10, (0, 2): 90, (0, 3): 62.5, (1, 3): 72.5}.items():
        r = math.sqrt(d)
        t = int(r + 0.5)
        assert p.cost[a, b] == (t + 1 if t < r else t)


def geo_by_hand(c1: tuple[float, float], c2: tuple[float, float]) -> int:
    """TSPLIB 95's GEO distance, written out scalar by scalar from its documentation."""
    PI, RRR = 3.141592, 6378.388

    def radians(v):
        deg = int(v)  # truncates toward zero, like C's (int)
        minutes = v - deg
        return PI * (deg + 5.0 * minutes / 3.0) / 180.0

    lat1, lon1 = radians(c1[0]), radians(c1[1])
    lat2, lon2 = radians(c2[0]), radians(c2[1])
    q1 = math.cos(lon1 - lon2)
    q2 = math.cos(lat1 - lat2)
    q3 = math.cos(lat1 + lat2)
    return int(RRR * math.acos(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3)) + 1.0)


def test_geo_by_hand():
    coords = [(0.00, 0.00), (0.00, 1.00), (0.30, 0.00), (-0.30, 0.00), (10.30, -20.45)]
    p = read_tsplib(DATA / "geo_5.tsp")
    # One degree of arc on the equator: RRR · PI / 180 = 111.32 km, + 1, truncated: 112.
    assert 6378.388 * 3.141592 / 180 == pytest.approx(111.32, abs=0.01)
    assert p.cost[0, 1] == 112
    # 0.30 is 0° 30' = half a degree: int(55.66 + 1) = 56.
    assert p.cost[0, 2] == 56
    # -0.30 is minus 30 minutes (deg = int(-0.30) = 0, min = -0.30), so 0.30 to -0.30 is 1°.
    assert p.cost[0, 3] == 56 and p.cost[2, 3] == 112
    for i, j in itertools.product(range(5), repeat=2):
        assert p.cost[i, j] == (0 if i == j else geo_by_hand(coords[i], coords[j])), (i, j)


SYMMETRIC_4 = [
    [0, 10, 20, 30],
    [10, 0, 40, 50],
    [20, 40, 0, 60],
    [30, 50, 60, 0],
]


@pytest.mark.parametrize("fmt", ["upper_row", "lower_row", "upper_diag_row", "lower_diag_row"])
def test_explicit_formats(fmt):
    p = read_tsplib(DATA / f"explicit_{fmt}.tsp")
    assert p.name == f"tiny_{fmt}"
    np.testing.assert_array_equal(p.cost, SYMMETRIC_4)


@pytest.mark.parametrize(
    "col_format, same_as_row_file",
    [
        ("UPPER_COL", "lower_row"),
        ("LOWER_COL", "upper_row"),
        ("UPPER_DIAG_COL", "lower_diag_row"),
        ("LOWER_DIAG_COL", "upper_diag_row"),
    ],
)
def test_explicit_column_formats(tmp_path, col_format, same_as_row_file):
    # Column j of the upper triangle lists d(0,j) … d(j-1,j): the lower triangle's row j.
    text = (DATA / f"explicit_{same_as_row_file}.tsp").read_text()
    text = text.replace(f"EDGE_WEIGHT_FORMAT: {same_as_row_file.upper()}", f"EDGE_WEIGHT_FORMAT: {col_format}")
    path = tmp_path / "cols.tsp"
    path.write_text(text)
    np.testing.assert_array_equal(read_tsplib(path).cost, SYMMETRIC_4)


def test_atsp_full_matrix():
    p = read_tsplib(DATA / "explicit_full_matrix.atsp")
    # The 9999 diagonal becomes 0; the matrix stays asymmetric.
    np.testing.assert_array_equal(p.cost, [[0, 1, 2], [3, 0, 4], [5, 6, 0]])
    assert tour_length(p.cost, [1, 2, 3]) == 1 + 4 + 5
    assert tour_length(p.cost, [1, 3, 2]) == 2 + 6 + 3


def test_keywords_and_blank_lines_and_eof(tmp_path):
    path = tmp_path / "spaces.tsp"
    path.write_text(
        "\n  NAME:a\nTYPE:TSP\nDIMENSION  :  3\n\nEDGE_WEIGHT_TYPE :EUC_2D\n"
        "NODE_COORD_SECTION:\n 3 0 4\n\n1 0 0\n2 3 0\nEOF\nwhatever follows EOF is ignored\n"
    )
    p = read_tsplib(path)
    assert p.name == "a"
    np.testing.assert_array_equal(p.cost, [[0, 3, 4], [3, 0, 5], [4, 5, 0]])
    # No EOF line at all, and no NAME: the name is the file stem.
    path = tmp_path / "noeof.tsp"
    path.write_text("TYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\n2 0 1")
    p = read_tsplib(path)
    assert p.name == "noeof" and p.cost[0, 1] == 1


# ---------------------------------------------------------------------------------------------
# Known optima from the literature (TSPLIB 95's published optimal tour lengths)
# ---------------------------------------------------------------------------------------------

# TSPLIB's optimal tours (.opt.tour), 1-based. Each instance's data was checked when it was added:
# its matrix equals an independent reader's (tsplib95), and its optimum was recomputed
# independently of this tour (Held-Karp for n <= 22, CP-SAT's circuit constraint for att48).
KNOWN = {
    "burma14": (14, 3323, [1, 2, 14, 3, 4, 5, 6, 12, 7, 13, 8, 11, 9, 10]),
    "ulysses16": (16, 6859, [1, 14, 13, 12, 7, 6, 15, 5, 11, 9, 10, 16, 3, 2, 4, 8]),
    "ulysses22": (22, 7013, [1, 14, 13, 12, 7, 6, 15, 5, 11, 9, 10, 19, 20, 21, 16, 3, 2, 17, 22, 4, 18, 8]),
    "att48": (
        48,
        10628,
        [
            1,
            8,
            38,
            31,
            44,
            18,
            7,
            28,
            6,
            37,
            19,
            27,
            17,
            43,
            30,
            36,
            46,
            33,
            20,
            47,
            21,
            32,
            39,
            48,
            5,
            42,
            24,
            10,
            45,
            35,
            4,
            26,
            2,
            29,
            34,
            41,
            16,
            22,
            3,
            23,
            14,
            25,
            13,
            11,
            12,
            15,
            40,
            9,
        ],
    ),
}


@pytest.mark.parametrize("name", sorted(KNOWN))
def test_known_optimal_tour_length(name):
    n, optimum, tour = KNOWN[name]
    p = read_tsplib(DATA / f"{name}.tsp")
    assert p.n == n and (p.start, p.closed) == (0, True)
    assert sorted(tour) == list(range(1, n + 1))
    np.testing.assert_array_equal(p.cost, p.cost.T)
    assert np.all(np.diag(p.cost) == 0) and np.all(p.cost[~np.eye(n, dtype=bool)] > 0)
    assert tour_length(p.cost, tour) == optimum


@pytest.mark.parametrize("name", ["burma14", "ulysses16", "ulysses22"])
def test_geo_instances_match_scalar_formula(name):
    lines = (DATA / f"{name}.tsp").read_text().split("NODE_COORD_SECTION")[1].split("EOF")[0]
    coords = [(float(x), float(y)) for _, x, y in (line.split() for line in lines.strip().splitlines())]
    p = read_tsplib(DATA / f"{name}.tsp")
    for i, j in itertools.combinations(range(len(coords)), 2):
        assert p.cost[i, j] == p.cost[j, i] == geo_by_hand(coords[i], coords[j])


@pytest.mark.parametrize("name", [k for k, (n, _, _) in KNOWN.items() if n <= 16])
def test_exact_solver_finds_known_optimum(name):
    from combrl.planners import SolverOptions, solve

    n, optimum, _ = KNOWN[name]
    plan = solve(read_tsplib(DATA / f"{name}.tsp"), SolverOptions(method="exact"))
    assert plan.cost == optimum
    assert plan.closed and plan.tour[0] == plan.tour[-1] == 0
    assert sorted(plan.order) == list(range(1, n))


# ---------------------------------------------------------------------------------------------
# TSPTW (López-Ibáñez–Blum format)
# ---------------------------------------------------------------------------------------------


def tsptw_travel(p: TSPTWProblem, order) -> float | None:
    """Travel time of the closed tour 0 → order → 0, or None if a window is missed."""
    t, travel, prev = 0.0, 0.0, 0
    for j in [*order, 0]:
        t += p.travel[prev, j]
        travel += p.travel[prev, j]
        if t > p.due[j]:
            return None
        t = max(t, p.ready[j])
        prev = j
    return travel


def test_tsptw_tiny():
    p = read_tsptw(DATA / "tsptw_tiny5.txt")
    assert isinstance(p, TSPTWProblem)
    assert (p.name, p.n, p.start, p.closed, p.objective) == ("tsptw_tiny5", 5, 0, True, "travel")
    assert p.travel[0, 3] == 6 and p.travel[4, 2] == 6
    np.testing.assert_array_equal(p.ready, [0, 10, 20, 0, 0])
    np.testing.assert_array_equal(p.due, [30, 14, 25, 100, 4])
    costs = {o: tsptw_travel(p, o) for o in itertools.permutations(range(1, 5))}
    feasible = {o: c for o, c in costs.items() if c is not None}
    # Node 4 (due 4) must come first, node 1 (due 14) before node 2 (ready 20): three orders
    # remain; 4 3 1 2 travels 3 + 3 + 4 + 2 + 4 = 16 (waiting at 1 and 2 is not counted).
    assert feasible == {(4, 1, 2, 3): 18, (4, 1, 3, 2): 18, (4, 3, 1, 2): 16}
    # Without windows the best tour would be 0 1 2 3 4 0, of length 12.
    assert min(tour_length(p.travel, [1, *(k + 1 for k in o)]) for o in costs) == 12


def test_exact_solver_tsptw_tiny():
    from combrl.planners import SolverOptions, solve

    plan = solve(read_tsptw(DATA / "tsptw_tiny5.txt"), SolverOptions(method="exact"))
    assert plan.cost == 16
    assert plan.order == (4, 3, 1, 2)


# ---------------------------------------------------------------------------------------------
# Dispatch
# ---------------------------------------------------------------------------------------------


def test_read_problem_dispatch(tmp_path):
    assert isinstance(read_problem(DATA / "burma14.tsp"), TSPProblem)
    assert isinstance(read_problem(DATA / "explicit_full_matrix.atsp"), TSPProblem)
    assert isinstance(read_problem(DATA / "tsptw_tiny5.txt"), TSPTWProblem)
    # By content, whatever the extension.
    shutil.copy(DATA / "att_4.tsp", tmp_path / "att.dat")
    assert read_problem(tmp_path / "att.dat").cost[0, 1] == 4
    shutil.copy(DATA / "tsptw_tiny5.txt", tmp_path / "rc_201.1")
    assert read_problem(tmp_path / "rc_201.1").n == 5
    (tmp_path / "junk.txt").write_text("\n\nhello world\n")
    with pytest.raises(FormatError, match=r"junk\.txt, line 3: cannot tell"):
        read_problem(tmp_path / "junk.txt")


# ---------------------------------------------------------------------------------------------
# Malformed files: every error names the file and the line
# ---------------------------------------------------------------------------------------------

HEADER = "NAME: berlin\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n"  # lines 1-5


def write(tmp_path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_format_error_message_exact(tmp_path):
    path = write(tmp_path, "berlin.tsp", HEADER + "1 0 0\n2 1\n3 5 5\nEOF\n")
    with pytest.raises(FormatError) as info:
        read_tsplib(path)
    assert str(info.value) == "berlin.tsp, line 7: expected 3 numbers in NODE_COORD_SECTION, got 2"
    assert info.value.line == 7 and info.value.path == path
    assert isinstance(info.value, PlanError)


TSPLIB_BAD = {
    # name: (text, line, words that must be in the message)
    "non-numeric coordinate": (HEADER + "1 0 0\n2 1 0\n3 1.0 abc\nEOF\n", 8, ["'abc'", "not a number"]),
    "non-numeric node id": (HEADER + "1 0 0\n2x 1 0\n3 1 1\n", 7, ["'2x'"]),
    "infinite coordinate": (HEADER + "1 0 0\n2 1 inf\n3 1 1\n", 7, ["finite"]),
    "fewer nodes than DIMENSION": (HEADER + "1 0 0\n\n2 1 0\nEOF\n", 8, ["DIMENSION is 3", "node 3 missing"]),
    "more nodes than DIMENSION": (HEADER + "1 0 0\n2 1 0\n3 1 1\n4 2 2\nEOF\n", 9, ["DIMENSION 3"]),
    "duplicate node": (HEADER + "1 0 0\n2 1 0\n2 1 1\nEOF\n", 8, ["node 2 appears twice", "line 7"]),
    "unknown edge weight type": (
        "NAME: x\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EUC_3D\nNODE_COORD_SECTION\n1 0 0 0\n",
        4,
        ["EUC_3D", "not supported"],
    ),
    "no coordinates": ("NAME: x\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: GEO\nEOF\n", 5, ["NODE_COORD_SECTION"]),
    "no DIMENSION": ("NAME: x\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\n", 4, ["DIMENSION"]),
    "DIMENSION not an integer": ("NAME: x\nDIMENSION: four\nEDGE_WEIGHT_TYPE: ATT\n", 2, ["'four'"]),
    "no EDGE_WEIGHT_TYPE": ("NAME: x\nDIMENSION: 2\nNODE_COORD_SECTION\n1 0 0\n2 0 1\n", 5, ["EDGE_WEIGHT_TYPE"]),
    "unsupported TYPE": ("NAME: x\nTYPE: CVRP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\n", 2, ["CVRP"]),
    "unknown keyword": ("NAME: x\nFOO\nDIMENSION: 2\n", 2, ["unknown keyword 'FOO'"]),
    "data outside a section": ("NAME: x\nDIMENSION: 2\n1 0 0\n", 3, ["outside any section"]),
    "keyword given twice": ("NAME: x\nDIMENSION: 2\nDIMENSION: 3\n", 3, ["DIMENSION appears twice"]),
    "empty file": ("\n\n", 1, ["empty"]),
    "explicit without format": (
        "NAME: x\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_SECTION\n0 1 1 0\n",
        3,
        ["EDGE_WEIGHT_FORMAT"],
    ),
    "unknown matrix format": (
        "NAME: x\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: DIAG_ONLY\n"
        "EDGE_WEIGHT_SECTION\n0 1 1 0\n",
        4,
        ["DIAG_ONLY"],
    ),
    "too few weights": (
        "NAME: x\nDIMENSION: 4\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: UPPER_ROW\n"
        "EDGE_WEIGHT_SECTION\n1 2 3\n4 5\nEOF\n",
        7,
        ["5 of the 6 weights"],
    ),
    "too many weights": (
        "NAME: x\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: UPPER_ROW\n"
        "EDGE_WEIGHT_SECTION\n1 2\n3\n4\nEOF\n",
        8,
        ["more than the 3 weights"],
    ),
    "non-numeric weight": (
        "NAME: x\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: LOWER_DIAG_ROW\n"
        "EDGE_WEIGHT_SECTION\n0\n1 0\n2 3,5 0\nEOF\n",
        8,
        ["'3,5'"],
    ),
    "negative weight": (
        "NAME: x\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: FULL_MATRIX\n"
        "EDGE_WEIGHT_SECTION\n0 1\n-1 0\n",
        7,
        ["negative"],
    ),
    "no weights section": (
        "NAME: x\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: FULL_MATRIX\nEOF\n",
        5,
        ["EDGE_WEIGHT_SECTION"],
    ),
    "ATSP needs a full matrix": (
        "NAME: x\nTYPE: ATSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: UPPER_ROW\n"
        "EDGE_WEIGHT_SECTION\n1 2 3\n",
        5,
        ["FULL_MATRIX"],
    ),
    "coordinates with a matrix format": (
        "NAME: x\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\nEDGE_WEIGHT_FORMAT: FULL_MATRIX\n",
        4,
        ["FUNCTION"],
    ),
    "fixed edges": (HEADER + "1 0 0\n2 1 0\n3 1 1\nFIXED_EDGES_SECTION\n1 2\n-1\n", 9, ["FIXED_EDGES_SECTION"]),
}


@pytest.mark.parametrize("case", sorted(TSPLIB_BAD))
def test_tsplib_malformed(tmp_path, case):
    text, line, words = TSPLIB_BAD[case]
    path = write(tmp_path, "bad.tsp", text)
    with pytest.raises(FormatError) as info:
        read_tsplib(path)
    message = str(info.value)
    assert message.startswith(f"bad.tsp, line {line}: "), message
    for word in words:
        assert word in message, message


TSPTW_BAD = {
    "count line has two numbers": ("3 3\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9\n0 9\n", 1, ["node count"]),
    "count not an integer": ("\nthree\n", 2, ["'three'"]),
    "short matrix row": (
        "3\n0 1 1\n1 0\n1 1 0\n0 9\n0 9\n0 9\n",
        3,
        ["expected 3 travel times in matrix row 1, got 2"],
    ),
    "non-numeric travel time": ("3\n0 1 1\n1 0 1\n1 x 0\n0 9\n0 9\n0 9\n", 4, ["'x'", "not a number"]),
    "negative travel time": ("3\n0 1 1\n1 0 -1\n1 1 0\n0 9\n0 9\n0 9\n", 3, ["negative"]),
    "due before ready": ("3\n0 1 1\n1 0 1\n1 1 0\n0 9\n\n5 4\n0 9\n", 7, ["node 1", "before its ready"]),
    "window with three numbers": ("3\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9 1\n0 9\n", 6, ["'ready due'", "node 1"]),
    "non-numeric window": ("3\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9\n0 soon\n", 7, ["'soon'"]),
    "missing windows": ("3\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9\n\n", 6, ["2 of the 3 time windows"]),
    "missing matrix rows": ("3\n0 1 1\n1 0 1\n", 3, ["2 of the 3 rows"]),
    "extra data": ("3\n0 1 1\n1 0 1\n1 1 0\n0 9\n0 9\n0 9\n\n1 2\n", 9, ["unexpected data"]),
    "empty": ("", 1, ["empty"]),
}


@pytest.mark.parametrize("case", sorted(TSPTW_BAD))
def test_tsptw_malformed(tmp_path, case):
    text, line, words = TSPTW_BAD[case]
    path = write(tmp_path, "n3w9.001.txt", text)
    with pytest.raises(FormatError) as info:
        read_tsptw(path)
    message = str(info.value)
    assert message.startswith(f"n3w9.001.txt, line {line}: "), message
    for word in words:
        assert word in message, message
