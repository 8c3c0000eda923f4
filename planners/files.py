"""Readers of standard instance files: TSPLIB ``.tsp`` files and López-Ibáñez–Blum TSPTW files.

``read_tsplib`` reads TSPLIB 95 files (G. Reinelt, *TSPLIB 95*, Universität Heidelberg) of TYPE
TSP, and ATSP with an explicit full matrix. Its distances follow that documentation exactly:

* ``EUC_2D``: ``nint(sqrt(dx² + dy²))``, with ``nint(x) = (int)(x + 0.5)``;
* ``CEIL_2D``: ``ceil(sqrt(dx² + dy²))``;
* ``ATT`` (pseudo-Euclidean): ``r = sqrt((dx² + dy²) / 10)``, ``t = nint(r)``, ``t + 1`` if
  ``t < r`` else ``t``;
* ``GEO``: coordinates are ``DDD.MM`` (degrees, minutes); ``PI = 3.141592``, ``RRR = 6378.388``,
  ``(int)(RRR · acos(½((1 + q1) q2 − (1 − q1) q3)) + 1)``;
* ``EXPLICIT``: an ``EDGE_WEIGHT_SECTION`` in any of the TSPLIB matrix formats.

Node ``k`` of the file (1-based) becomes node ``k - 1`` of the problem; the tour starts at TSPLIB
node 1 and is closed, and the cost matrix has a zero diagonal.

``read_tsptw`` reads the plain text format of M. López-Ibáñez and C. Blum's TSPTW benchmark sets:
the node count ``n`` (depot 0 included), ``n`` rows of ``n`` travel times, then ``n`` lines
``ready due``.

Every malformed file raises ``FormatError``, whose message starts ``"<file name>, line <N>: "``.
Nothing is allocated from a header's node count until the data it announces has been read (a
typo'd count fails on the data, not in numpy), and counts above :data:`MAX_NODES` are refused.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from .problems import PlanError, TSPProblem, TSPTWProblem

__all__ = ["MAX_NODES", "FormatError", "read_problem", "read_tsplib", "read_tsptw"]

MAX_NODES = 10_000
"""The most nodes a file may declare. Problems hold dense n × n cost matrices, and reading a
coordinate file holds about six of them at once (measured: +1.2 GB at 5 000 nodes), so 10 000
nodes peak near 5 GB; a larger count (TSPLIB's pla85900 would need ~350 GB) or a typo'd one
would end in a MemoryError or the OOM killer."""


class FormatError(PlanError):
    """An instance file is malformed or uses a feature the readers do not support."""

    def __init__(self, path: str | os.PathLike[str], line: int, message: str) -> None:
        self.path = Path(path)
        self.line = int(line)
        self.reason = message
        super().__init__(f"{self.path.name}, line {self.line}: {message}")


def _read_lines(path: str | os.PathLike[str]) -> list[str]:
    with open(path, encoding="utf-8", errors="replace") as f:
        return f.read().splitlines()


def _number(path: str | os.PathLike[str], line_no: int, token: str, what: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise FormatError(path, line_no, f"{what}: {token!r} is not a number") from None
    if not math.isfinite(value):
        raise FormatError(path, line_no, f"{what}: {token!r} is not a finite number")
    return value


# ---------------------------------------------------------------------------------------------
# TSPLIB
# ---------------------------------------------------------------------------------------------

_SPEC_KEYWORDS = {
    "NAME",
    "TYPE",
    "COMMENT",
    "DIMENSION",
    "CAPACITY",
    "EDGE_WEIGHT_TYPE",
    "EDGE_WEIGHT_FORMAT",
    "EDGE_DATA_FORMAT",
    "NODE_COORD_TYPE",
    "DISPLAY_DATA_TYPE",
}
_SECTIONS = {
    "NODE_COORD_SECTION",
    "EDGE_WEIGHT_SECTION",
    "DISPLAY_DATA_SECTION",
    "FIXED_EDGES_SECTION",
    "DEPOT_SECTION",
    "DEMAND_SECTION",
    "EDGE_DATA_SECTION",
    "TOUR_SECTION",
}
_COORD_TYPES = ("EUC_2D", "CEIL_2D", "GEO", "ATT")
_EDGE_WEIGHT_TYPES = (*_COORD_TYPES, "EXPLICIT")
# Matrix formats, each as the row-wise order it reads in: a symmetric matrix listed column-wise
# by its upper triangle reads like its lower triangle listed row-wise, and so on.
_MATRIX_FORMATS = {
    "FULL_MATRIX": "FULL_MATRIX",
    "UPPER_ROW": "UPPER_ROW",
    "LOWER_ROW": "LOWER_ROW",
    "UPPER_DIAG_ROW": "UPPER_DIAG_ROW",
    "LOWER_DIAG_ROW": "LOWER_DIAG_ROW",
    "UPPER_COL": "LOWER_ROW",
    "LOWER_COL": "UPPER_ROW",
    "UPPER_DIAG_COL": "LOWER_DIAG_ROW",
    "LOWER_DIAG_COL": "UPPER_DIAG_ROW",
}
_KEYWORD_LINE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*(:?)\s*(.*?)\s*$")


def _matrix_size(fmt: str, n: int) -> int:
    """How many entries an EDGE_WEIGHT_SECTION of ``fmt`` holds for n nodes (no arrays made)."""
    return {
        "FULL_MATRIX": n * n,
        "UPPER_ROW": n * (n - 1) // 2,
        "LOWER_ROW": n * (n - 1) // 2,
        "UPPER_DIAG_ROW": n * (n + 1) // 2,
        "LOWER_DIAG_ROW": n * (n + 1) // 2,
    }[fmt]


def _matrix_cells(fmt: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the entries of an EDGE_WEIGHT_SECTION, in file order."""
    grid_i, grid_j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    i, j = grid_i.ravel(), grid_j.ravel()
    keep = {
        "FULL_MATRIX": np.ones_like(i, dtype=bool),
        "UPPER_ROW": j > i,
        "LOWER_ROW": j < i,
        "UPPER_DIAG_ROW": j >= i,
        "LOWER_DIAG_ROW": j <= i,
    }[fmt]
    return i[keep], j[keep]


def _nint(x: np.ndarray) -> np.ndarray:
    """TSPLIB's nint: (int)(x + 0.5), for the non-negative distances it is used on."""
    return np.floor(x + 0.5)


def _geo_radians(v: np.ndarray) -> np.ndarray:
    pi = 3.141592
    deg = np.trunc(v)  # C's (int) cast
    minutes = v - deg
    return pi * (deg + 5.0 * minutes / 3.0) / 180.0


def _coord_distances(kind: str, xy: np.ndarray) -> np.ndarray:
    x, y = xy[:, 0], xy[:, 1]
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    if kind == "EUC_2D":
        d = _nint(np.sqrt(dx * dx + dy * dy))
    elif kind == "CEIL_2D":
        d = np.ceil(np.sqrt(dx * dx + dy * dy))
    elif kind == "ATT":
        r = np.sqrt((dx * dx + dy * dy) / 10.0)
        t = _nint(r)
        d = np.where(t < r, t + 1.0, t)
    elif kind == "GEO":
        rrr = 6378.388
        lat, lon = _geo_radians(x), _geo_radians(y)
        q1 = np.cos(lon[:, None] - lon[None, :])
        q2 = np.cos(lat[:, None] - lat[None, :])
        q3 = np.cos(lat[:, None] + lat[None, :])
        arg = np.clip(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3), -1.0, 1.0)
        d = np.trunc(rrr * np.arccos(arg) + 1.0)
    else:  # pragma: no cover - callers check the type
        raise ValueError(kind)
    np.fill_diagonal(d, 0.0)
    return d


class _TSPLIBFile:
    """The keywords and raw sections of a TSPLIB file, with the lines they came from."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = path
        self.lines = _read_lines(path)
        self.last_line = max(1, len(self.lines))
        self.spec: dict[str, tuple[str, int]] = {}
        # section name -> (header line, [(line number, tokens), ...], last line of the section)
        self.sections: dict[str, tuple[int, list[tuple[int, list[str]]], int]] = {}
        self._parse()

    def error(self, line: int, message: str) -> FormatError:
        return FormatError(self.path, line, message)

    def _parse(self) -> None:
        current: str | None = None
        saw_anything = False
        for line_no, raw in enumerate(self.lines, start=1):
            text = raw.strip()
            if not text:
                continue
            saw_anything = True
            first = text.split()[0]
            looks_numeric = first[0].isdigit() or first[0] in "+-."
            if current is not None and looks_numeric:
                header, rows, _ = self.sections[current]
                rows.append((line_no, text.split()))
                self.sections[current] = (header, rows, line_no)
                continue
            match = _KEYWORD_LINE.match(text)
            if looks_numeric:
                raise self.error(line_no, f"expected a keyword, got data outside any section: {text!r}")
            if match is None:
                raise self.error(line_no, f"expected a keyword or numbers, got {text!r}")
            keyword, colon, value = match.group(1).upper(), match.group(2), match.group(3)
            if keyword == "EOF":
                break
            if keyword in _SECTIONS:
                if value:
                    raise self.error(line_no, f"{keyword} takes no value, got {value!r}")
                if keyword in self.sections:
                    raise self.error(line_no, f"{keyword} appears twice")
                if keyword == "FIXED_EDGES_SECTION":
                    raise self.error(line_no, "FIXED_EDGES_SECTION is not supported")
                self.sections[keyword] = (line_no, [], line_no)
                current = keyword
                continue
            if keyword in _SPEC_KEYWORDS or colon:
                # A specification line (unknown "KEY : value" lines are ignored, as TSPLIB
                # readers commonly do).
                if keyword in self.spec and keyword != "COMMENT":
                    raise self.error(line_no, f"{keyword} appears twice")
                self.spec[keyword] = (value, line_no)
                current = None
                continue
            raise self.error(line_no, f"unknown keyword {match.group(1)!r}")
        if not saw_anything:
            raise self.error(1, "the file is empty")

    def value(self, keyword: str) -> tuple[str, int] | None:
        return self.spec.get(keyword)


def read_tsplib(path: str | os.PathLike[str]) -> TSPProblem:
    """Read a TSPLIB ``.tsp`` (or ``.atsp``) file as a closed tour from TSPLIB node 1 (node 0)."""
    f = _TSPLIBFile(path)

    type_entry = f.value("TYPE")
    problem_type = "TSP"  # without a TYPE, or with an empty one
    if type_entry is not None and type_entry[0]:
        problem_type = type_entry[0].split()[0].upper()
        if problem_type not in ("TSP", "ATSP"):
            raise f.error(type_entry[1], f"TYPE {type_entry[0]!r} is not supported (only TSP and ATSP)")

    dim_entry = f.value("DIMENSION")
    if dim_entry is None:
        raise f.error(f.last_line, "the file has no DIMENSION")
    try:
        n = int(dim_entry[0])
    except ValueError:
        raise f.error(dim_entry[1], f"DIMENSION must be an integer, got {dim_entry[0]!r}") from None
    if n < 1:
        raise f.error(dim_entry[1], f"DIMENSION must be at least 1, got {n}")
    if n > MAX_NODES:
        raise f.error(dim_entry[1], _too_many_nodes("DIMENSION", n))

    ewt_entry = f.value("EDGE_WEIGHT_TYPE")
    if ewt_entry is None:
        raise f.error(f.last_line, "the file has no EDGE_WEIGHT_TYPE")
    kind = ewt_entry[0].upper()
    if kind not in _EDGE_WEIGHT_TYPES:
        raise f.error(
            ewt_entry[1],
            f"EDGE_WEIGHT_TYPE {ewt_entry[0]!r} is not supported (supported: {', '.join(_EDGE_WEIGHT_TYPES)})",
        )

    fmt_entry = f.value("EDGE_WEIGHT_FORMAT")

    if kind == "EXPLICIT":
        if fmt_entry is None:
            raise f.error(ewt_entry[1], "EDGE_WEIGHT_TYPE EXPLICIT needs an EDGE_WEIGHT_FORMAT")
        fmt_value, fmt_line = fmt_entry
        fmt = fmt_value.upper()
        if fmt not in _MATRIX_FORMATS:
            raise f.error(
                fmt_line,
                f"EDGE_WEIGHT_FORMAT {fmt_value!r} is not supported (supported: {', '.join(_MATRIX_FORMATS)})",
            )
        if problem_type == "ATSP" and fmt != "FULL_MATRIX":
            raise f.error(fmt_line, f"an ATSP needs EDGE_WEIGHT_FORMAT FULL_MATRIX, got {fmt}")
        cost = _read_explicit(f, n, fmt)
        if problem_type == "TSP" and not np.array_equal(cost, cost.T):
            i, j = np.argwhere(cost != cost.T)[0]
            raise f.error(
                fmt_line,
                f"TYPE TSP is symmetric, but the matrix has d({i + 1},{j + 1}) = {cost[i, j]:g} and "
                f"d({j + 1},{i + 1}) = {cost[j, i]:g}: declare TYPE ATSP for an asymmetric one",
            )
    else:
        if problem_type == "ATSP":
            raise f.error(ewt_entry[1], f"an ATSP needs EDGE_WEIGHT_TYPE EXPLICIT, got {kind}")
        if fmt_entry is not None and fmt_entry[0].upper() != "FUNCTION":
            raise f.error(
                fmt_entry[1], f"EDGE_WEIGHT_TYPE {kind} needs EDGE_WEIGHT_FORMAT FUNCTION, got {fmt_entry[0].upper()}"
            )
        coords = _read_coords(f, n, kind)
        if kind == "GEO":
            # DDD.MM: the part after the point is minutes, so .60 and above is a typo'd degree.
            minutes = np.round(np.abs(coords - np.trunc(coords)) * 100, 6)
            if (minutes >= 60).any():
                row, col = np.argwhere(minutes >= 60)[0]
                line = next(no for no, tokens in f.sections["NODE_COORD_SECTION"][1] if float(tokens[0]) == row + 1)
                raise f.error(
                    line,
                    f"GEO coordinate {coords[row, col]:g} of node {row + 1} has {minutes[row, col]:g} minutes: "
                    "GEO coordinates are DDD.MM, degrees and minutes (< 60)",
                )
        cost = _coord_distances(kind, coords)

    name_entry = f.value("NAME")
    name = name_entry[0] if name_entry and name_entry[0] else Path(path).stem
    return TSPProblem(cost=cost, start=0, closed=True, name=name)


def _too_many_nodes(what: str, n: int) -> str:
    return (
        f"{what} {n} is more than the {MAX_NODES} nodes these readers support (the cost matrix "
        f"is dense, n × n); check the value"
    )


def _dimension_note(f: _TSPLIBFile) -> str:
    """Where DIMENSION was given, for count mismatches (a typo'd DIMENSION is the usual cause)."""
    entry = f.value("DIMENSION")
    return f" on line {entry[1]}" if entry else ""


def _read_coords(f: _TSPLIBFile, n: int, kind: str) -> np.ndarray:
    section = f.sections.get("NODE_COORD_SECTION")
    if section is None:
        raise f.error(f.last_line, f"EDGE_WEIGHT_TYPE {kind} needs a NODE_COORD_SECTION, found none")
    header, rows, last = section
    coords: dict[int, list[float]] = {}
    seen: dict[int, int] = {}
    for line_no, tokens in rows:
        if len(tokens) != 3:
            raise f.error(line_no, f"expected 3 numbers in NODE_COORD_SECTION, got {len(tokens)}")
        node = _number(f.path, line_no, tokens[0], "node id")
        numbers = [_number(f.path, line_no, t, "coordinate") for t in tokens[1:]]
        if node != int(node) or not 1 <= node <= n:
            raise f.error(line_no, f"node id {tokens[0]} is not an integer in 1 … {n} (DIMENSION {n})")
        node = int(node)
        if node in seen:
            raise f.error(line_no, f"node {node} appears twice (first on line {seen[node]})")
        seen[node] = line_no
        coords[node] = numbers
    if len(seen) < n:
        # With k < n distinct ids, one of 1 … k + 1 is absent: search only those, never range(n).
        missing = next(k for k in range(1, len(seen) + 2) if k not in seen)
        raise f.error(
            last,
            f"NODE_COORD_SECTION lists {len(seen)} nodes but DIMENSION is {n}{_dimension_note(f)} "
            f"(node {missing} missing)",
        )
    # Only now, with one row per node read, is an [n, 2] array as large as the data.
    xy = np.empty((n, 2))
    for node, numbers in coords.items():
        xy[node - 1] = numbers
    return xy


def _read_explicit(f: _TSPLIBFile, n: int, fmt: str) -> np.ndarray:
    section = f.sections.get("EDGE_WEIGHT_SECTION")
    if section is None:
        raise f.error(f.last_line, "EDGE_WEIGHT_TYPE EXPLICIT needs an EDGE_WEIGHT_SECTION, found none")
    header, rows, last = section
    # Counted, not built: the index arrays are n² long and wait until the weights are all there.
    expected = _matrix_size(_MATRIX_FORMATS[fmt], n)
    values: list[float] = []
    for line_no, tokens in rows:
        for token in tokens:
            if len(values) == expected:
                raise f.error(
                    line_no,
                    f"EDGE_WEIGHT_SECTION has more than the {expected} weights of a {n}-node {fmt} (DIMENSION {n})",
                )
            value = _number(f.path, line_no, token, "edge weight")
            if value < 0:
                raise f.error(line_no, f"edge weight {token} is negative")
            values.append(value)
    if len(values) < expected:
        raise f.error(
            last,
            f"EDGE_WEIGHT_SECTION ends after {len(values)} of the {expected} weights of a "
            f"{n}-node {fmt} (DIMENSION {n}{_dimension_note(f)})",
        )
    rows_of, cols_of = _matrix_cells(_MATRIX_FORMATS[fmt], n)
    cost = np.zeros((n, n))
    cost[rows_of, cols_of] = values
    if fmt != "FULL_MATRIX":
        cost[cols_of, rows_of] = values
    np.fill_diagonal(cost, 0.0)
    return cost


# ---------------------------------------------------------------------------------------------
# TSPTW (López-Ibáñez–Blum)
# ---------------------------------------------------------------------------------------------


def read_tsptw(path: str | os.PathLike[str]) -> TSPTWProblem:
    """Read a López-Ibáñez–Blum TSPTW file: a closed tour from depot 0, objective ``"travel"``."""
    lines = [(no, raw.split()) for no, raw in enumerate(_read_lines(path), start=1) if raw.strip()]
    if not lines:
        raise FormatError(path, 1, "the file is empty")
    first_no, first = lines[0]
    if len(first) != 1 or not re.fullmatch(r"\+?\d+", first[0]):
        raise FormatError(path, first_no, f"expected the node count (a single integer), got {' '.join(first)!r}")
    n = int(first[0])
    if n < 1:
        raise FormatError(path, first_no, f"the node count must be at least 1, got {n}")
    if n > MAX_NODES:
        raise FormatError(path, first_no, _too_many_nodes("the node count", n))
    body = lines[1:]
    end_line = lines[-1][0]

    # Rows are parsed into lists and stacked at the end, so a wrong node count fails on the
    # first row or line it does not match, before an n × n array exists.
    matrix_rows: list[list[float]] = []
    for i in range(n):
        if i >= len(body):
            raise FormatError(path, end_line, f"the file ends after {i} of the {n} rows of the travel-time matrix")
        line_no, tokens = body[i]
        if len(tokens) != n:
            raise FormatError(path, line_no, f"expected {n} travel times in matrix row {i}, got {len(tokens)}")
        row = []
        for j, token in enumerate(tokens):
            value = _number(path, line_no, token, f"travel time ({i}, {j})")
            if value < 0:
                raise FormatError(path, line_no, f"travel time ({i}, {j}) = {token} is negative")
            row.append(value)
        matrix_rows.append(row)
    travel = np.array(matrix_rows, dtype=np.float64).reshape(n, n)

    ready = np.zeros(n)
    due = np.zeros(n)
    for k in range(n):
        if n + k >= len(body):
            raise FormatError(path, end_line, f"the file ends after {k} of the {n} time windows ('ready due' lines)")
        line_no, tokens = body[n + k]
        if len(tokens) != 2:
            raise FormatError(
                path, line_no, f"expected 'ready due' (2 numbers) for node {k}, got {len(tokens)} numbers"
            )
        ready[k] = _number(path, line_no, tokens[0], f"ready time of node {k}")
        due[k] = _number(path, line_no, tokens[1], f"due time of node {k}")
        if due[k] < ready[k]:
            raise FormatError(path, line_no, f"node {k}'s due time {tokens[1]} is before its ready time {tokens[0]}")
    if len(body) > 2 * n:
        line_no, tokens = body[2 * n]
        raise FormatError(path, line_no, f"unexpected data after the {n} time windows: {' '.join(tokens)!r}")
    return TSPTWProblem(
        travel=travel,
        ready=ready,
        due=due,
        start=0,
        closed=True,
        objective="travel",
        name=Path(path).stem,
    )


# ---------------------------------------------------------------------------------------------
# Dispatch
# ---------------------------------------------------------------------------------------------


def read_problem(path: str | os.PathLike[str]) -> TSPProblem | TSPTWProblem:
    """Read an instance file, by extension (``.tsp``, ``.atsp``: TSPLIB) or else by content (a
    first line holding one integer: López-Ibáñez–Blum TSPTW; a keyword line: TSPLIB)."""
    if Path(path).suffix.lower() in (".tsp", ".atsp"):
        return read_tsplib(path)
    for line_no, raw in enumerate(_read_lines(path), start=1):
        tokens = raw.split()
        if not tokens:
            continue
        if len(tokens) == 1 and re.fullmatch(r"\+?\d+", tokens[0]):
            return read_tsptw(path)
        match = _KEYWORD_LINE.match(raw.strip())
        if match and (match.group(1).upper() in _SPEC_KEYWORDS | _SECTIONS):
            return read_tsplib(path)
        raise FormatError(path, line_no, f"cannot tell the file's format from its first line {raw.strip()!r}")
    raise FormatError(path, 1, "the file is empty")
