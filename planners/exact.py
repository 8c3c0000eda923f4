"""Exact dynamic programmes, vectorised over subsets with numpy.

All three sequencing problems share one recurrence over (visited set S, last node j):

    label[S, j] = min over i in S - {j} of  f_j(label[S - {j}, i] + w[i, j])

with f_j the identity for a TSP, ``max(ready_j, ·)`` then a due-date check for time windows, and
a deadline check for TimedTSP. The label is a cost or an earliest time; an earlier time dominates
a later one for every continuation, so one label per (S, j) is exact. Subsets of one size are a
layer, computed in one numpy expression over all (S, j, i); memory is 2^(n-1) · (n-1) labels.

Time windows with the ``travel`` objective need two-dimensional labels (cost, time) and use a
label-setting programme with Pareto dominance instead (:func:`solve_tsptw_labels`).
"""

from __future__ import annotations

import functools
import heapq
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from itertools import count
from typing import TypeAlias

import numpy as np

from combrl.envs.rules import entry_counts, next_colour

from .problems import (
    ColourProblem,
    DeadlineTSPProblem,
    Plan,
    PlanError,
    SolverOptions,
    TSPProblem,
    TSPTWProblem,
    path_cost,
)

__all__ = [
    "fewest_colour_changes",
    "solve_colour",
    "solve_deadline",
    "solve_tsp",
    "solve_tsptw",
    "solve_tsptw_labels",
]


_Transform: TypeAlias = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``f(values [k_i, K, k_j], masks [K], nodes [K, k_j]) -> values`` of :func:`_layered_dp`."""
_Block: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""One block of a layer of :func:`_subset_plan`: (masks, nodes, gather, arcs, target)."""

_BLOCK_ENTRIES = 1 << 14
"""Candidate labels computed per block of one layer: 128 KiB of float64, which stays in cache
(measured on 16 nodes: 18 ms at 2^14 against 26 ms at 2^18)."""


@functools.lru_cache(maxsize=4)
def _subset_plan(m: int) -> tuple[list[_Block], np.ndarray, list[np.ndarray]]:
    """Index arrays of the recurrence over m nodes; they depend on m only, so they are cached.

    Per block of a layer k (sets of size k): ``masks`` [K], ``nodes`` [K, k] members of each set,
    ``gather`` [k, K, k] flat indices of label[S - {j_a}, i_b] at [b, K, a], ``arcs`` [k, K, k]
    flat indices of w[i_b, j_a], ``target`` [K, k] flat indices of label[S, j_a]. The candidate
    predecessor b leads, so that the min over it is an elementwise minimum of k slabs (numpy
    reduces a short last axis several times slower).
    """
    masks = np.arange(1 << m, dtype=np.int64)
    members = ((masks[:, None] >> np.arange(m)) & 1).astype(bool)
    popcount = members.sum(axis=1)
    singles = 1 << np.arange(m)
    layers: list[_Block] = []
    for k in range(2, m + 1):
        layer = masks[popcount == k]
        nodes = np.nonzero(members[layer])[1].reshape(len(layer), k)
        prev = layer[:, None] ^ singles[nodes]
        gather = (prev[None, :, :] * m + nodes.T[:, :, None]).astype(np.int32)
        arcs = (nodes.T[:, :, None] * m + nodes[None, :, :]).astype(np.int32)
        target = (layer[:, None] * m + nodes).astype(np.int32)
        # Cut into cache-sized blocks now, each contiguous: numpy's take copies a strided index.
        block = max(1, _BLOCK_ENTRIES // (k * k))
        for lo in range(0, len(layer), block):
            hi = lo + block
            layers.append(
                (
                    layer[lo:hi],
                    nodes[lo:hi],
                    np.ascontiguousarray(gather[:, lo:hi]),
                    np.ascontiguousarray(arcs[:, lo:hi]),
                    target[lo:hi],
                )
            )
    return layers, members, [masks[popcount == k] for k in range(m + 1)]


class _Labels:
    """Labels of the subset recurrence, and the means to walk an optimal order back from them."""

    def __init__(
        self, label: np.ndarray, weight: np.ndarray, transform: _Transform | None, members: np.ndarray
    ) -> None:
        self.label, self.weight = label, weight
        self.transform, self.members = transform, members

    def order(self, mask: int, last: int) -> list[int]:
        """The visiting order (indices among the non-start nodes) of set ``mask`` ending at ``last``.

        Parents are not stored during the forward pass (that would cost an argmin and a gather per
        layer); instead each step back recomputes the few candidates of one (S, j) and takes the
        one that produced its label: an optimal predecessor by construction.
        """
        order = [last]
        while mask != 1 << last:
            prev = mask ^ (1 << last)
            candidates = np.flatnonzero(self.members[prev])
            values = self.label[prev, candidates] + self.weight[candidates, last]
            if self.transform is not None:
                values = self.transform(values[:, None, None], np.array([mask]), np.array([[last]]))[:, 0, 0]
            mask, last = prev, int(candidates[int(values.argmin())])
            order.append(last)
        return order[::-1]


def _layered_dp(first: np.ndarray, weight: np.ndarray, transform: _Transform | None = None) -> _Labels:
    """Run the subset recurrence over m nodes (the start is implicit).

    Args:
        first: [m] label of the one-node sets {j} (cost or time of the first leg).
        weight: [m, m] w[i, j] between the non-start nodes.
        transform: optional f(values [k_i, K, k_j], masks [K], nodes [K, k_j]) -> values, applied
            before the min (time windows, deadlines); infeasible entries become inf.
    Returns the labels [2^m, m] (inf where a set cannot end at a node).
    """
    m = len(first)
    blocks, members, _ = _subset_plan(m)
    label = np.full((1 << m) * m, np.inf)
    singles = 1 << np.arange(m)
    first = np.asarray(first, dtype=np.float64)
    if transform is not None:
        first = transform(first[None, :, None], singles, np.arange(m)[:, None])[0, :, 0]
    label[singles * m + np.arange(m)] = first
    weight = np.ascontiguousarray(weight, dtype=np.float64)
    weight_flat = weight.ravel()
    # Two scratch buffers reused by every block: no allocation (and no page faults) per block.
    scratch = np.empty(max(_BLOCK_ENTRIES, m * m))
    scratch_arcs = np.empty_like(scratch)
    for masks, nodes, gather, arcs, target in blocks:
        # values[b, K, a] = label[S - {j_a}, i_b] + w[i_b, j_a]; b == a is inf (j_a not in S - {j_a}).
        size = gather.size
        values = scratch[:size].reshape(gather.shape)
        extra = scratch_arcs[:size].reshape(gather.shape)
        np.take(label, gather, out=values)
        np.take(weight_flat, arcs, out=extra)
        values += extra
        if transform is not None:
            values = transform(values, masks, nodes)
        label[target] = values.min(axis=0)
    return _Labels(label.reshape(1 << m, m), weight, transform, members)


def _non_start(n: int, start: int) -> np.ndarray:
    return np.array([i for i in range(n) if i != start], dtype=np.int64)


def _check_size(n: int, options: SolverOptions) -> None:
    if n > options.max_exact_nodes:
        raise PlanError(
            f"the exact programme handles up to {options.max_exact_nodes} nodes "
            f"(memory grows as 2^n); this problem has {n}: use method='ortools'"
        )


def solve_tsp(problem: TSPProblem, options: SolverOptions | None = None) -> Plan:
    """Held–Karp for open paths from ``start`` and closed tours; proven optimal."""
    options = options or SolverOptions()
    _check_size(problem.n, options)
    began = time.perf_counter()
    cost, start = problem.cost, problem.start
    others = _non_start(problem.n, start)
    if len(others) == 0:
        return Plan((), 0.0, "length", True, "exact", time.perf_counter() - began, start, problem.closed)
    labels = _layered_dp(cost[start, others], cost[np.ix_(others, others)])
    full = (1 << len(others)) - 1
    final = labels.label[full] + (cost[others, start] if problem.closed else 0.0)
    last = int(final.argmin())
    order = others[labels.order(full, last)]
    return Plan(
        order=tuple(order.tolist()),
        cost=float(path_cost(cost, start, order, problem.closed)),
        objective="length",
        optimal=True,
        method="exact",
        runtime_s=time.perf_counter() - began,
        start=start,
        closed=problem.closed,
    )


def arrival_times(travel: np.ndarray, ready: np.ndarray, start: int, order: Iterable[int]) -> list[float]:
    """Service start at each node of ``order`` leaving ``start`` at its ready time, with waiting."""
    t, here = float(ready[start]), start
    out: list[float] = []
    for node in order:
        t = max(float(ready[node]), t + float(travel[here, node]))
        out.append(t)
        here = node
    return out


def solve_tsptw(problem: TSPTWProblem, options: SolverOptions | None = None) -> Plan:
    """Exact TSPTW. ``makespan``: the vectorised earliest-time programme; ``travel``: Pareto labels."""
    options = options or SolverOptions()
    if problem.objective == "travel" or problem.n > options.max_exact_nodes:
        return solve_tsptw_labels(problem, options)
    _check_size(problem.n, options)
    began = time.perf_counter()
    travel, start = problem.travel, problem.start
    others = _non_start(problem.n, start)
    ready, due = problem.ready[others], problem.due[others]
    t0 = float(problem.ready[start])
    if len(others) == 0:
        return Plan((), t0, "makespan", True, "exact", time.perf_counter() - began, start, problem.closed, ())

    def windows(values: np.ndarray, masks: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        values = np.maximum(values, ready[nodes][None])
        return np.where(values <= due[nodes][None], values, np.inf)

    labels = _layered_dp(t0 + travel[start, others], travel[np.ix_(others, others)], windows)
    full = (1 << len(others)) - 1
    final = labels.label[full].copy()
    if problem.closed:
        final = np.maximum(final + travel[others, start], 0.0)
        final = np.where(final <= problem.due[start], final, np.inf)
    if not np.isfinite(final).any():
        raise PlanError("no tour meets every time window")
    last = int(final.argmin())
    order = others[labels.order(full, last)].tolist()
    arrivals = arrival_times(travel, problem.ready, start, order)
    return Plan(
        order=tuple(order),
        cost=float(final[last]),
        objective="makespan",
        optimal=True,
        method="exact",
        runtime_s=time.perf_counter() - began,
        start=start,
        closed=problem.closed,
        arrivals=tuple(arrivals),
    )


_Key: TypeAlias = tuple[int, int]
"""A label's place in :func:`solve_tsptw_labels`: (visited set as a bit mask, last node)."""
_Label: TypeAlias = tuple[float, float, _Key | None, int]
"""(objective so far, service start time, parent key, index of the parent label there)."""
_Layer: TypeAlias = dict[_Key, list[_Label]]


def shortest_paths(travel: np.ndarray) -> np.ndarray:
    """All-pairs shortest travel times (Floyd–Warshall): the fastest way from i to j through any
    nodes, which is at most ``travel[i, j]`` and equal to it where the triangle inequality holds."""
    sp = np.array(travel, dtype=np.float64)
    for k in range(len(sp)):
        np.minimum(sp, sp[:, k : k + 1] + sp[k : k + 1, :], out=sp)
    return sp


def solve_tsptw_labels(problem: TSPTWProblem, options: SolverOptions | None = None) -> Plan:
    """Exact TSPTW by label setting with (cost, time) Pareto dominance, any objective, as in
    Dumas, Desrosiers, Gélinas and Solomon (1995): states are pruned by tests that no feasible
    tour can fail, so the result is still the proven optimum.

    A label at (S, j) is (objective so far, service start time at j). It is dominated when another
    label at the same (S, j) is no worse in both (waiting is allowed, so an earlier time can do
    whatever a later one can); only non-dominated labels are extended. The pruning uses the
    shortest travel times ``sp`` (through any nodes), so it stays sound without the triangle
    inequality:

    * window tightening: node k cannot be served before ``ready[start] + sp[start, k]``;
    * precedence: if serving k at its earliest leaves node i unreachable before ``due[i]``
      (``earliest[k] + sp[k, i] > due[i]``), i must be visited before k; k is only appended to
      sets that already hold all of those;
    * reachability: a label that reaches k at time t is dropped when some node l not yet visited
      can no longer be reached in time (``t + sp[k, l] > due[l]``), or, for a closed tour, the
      start cannot be.

    Time windows, not n, bound the states; ``options.max_labels`` stops a search that would
    exhaust memory, with an error naming OR-Tools.
    """
    options = options or SolverOptions()
    began = time.perf_counter()
    travel, ready, due, start = problem.travel, problem.ready, problem.due, problem.start
    n = problem.n
    by_travel = problem.objective == "travel"
    sp = shortest_paths(travel)
    earliest = np.maximum(ready, ready[start] + sp[start])
    earliest[start] = ready[start]
    customers = [k for k in range(n) if k != start]
    if any(earliest[k] > due[k] for k in customers):
        raise PlanError("no tour meets every time window")
    must_precede = [0] * n  # bit mask of the nodes that must be visited before each node
    for k in customers:
        for i in customers:
            if i != k and earliest[k] + sp[k, i] > due[i]:
                must_precede[k] |= 1 << i
    # The latest time node k may be served given the set ``mask`` (k included) visited so far:
    # every other node must still be reachable in time. Cached per (mask, k), not per label.
    deadline_cache: dict[_Key, float] = {}
    return_due = float(due[start]) if problem.closed else math.inf

    def latest(mask: int, k: int) -> float:
        key = (mask, k)
        if key not in deadline_cache:
            bound = min(float(due[k]), return_due - float(sp[k, start]))
            for other in customers:
                if not mask >> other & 1:
                    bound = min(bound, float(due[other]) - float(sp[k, other]))
            deadline_cache[key] = bound
        return deadline_cache[key]

    root = (0, start)
    layer: _Layer = {root: [(0.0, float(ready[start]), None, -1)]}
    history: list[_Layer] = []  # every finished layer, for the walk back
    everyone = sum(1 << i for i in customers)
    held = 1
    for _ in range(n - 1):
        nxt: _Layer = {}
        for key, labels in layer.items():
            mask, j = key
            for k in customers:
                if mask >> k & 1 or must_precede[k] & ~mask:
                    continue
                new_mask = mask | 1 << k
                limit = latest(new_mask, k)
                step = float(travel[j, k])
                for index, (c, t, _, _) in enumerate(labels):
                    arrive = max(float(ready[k]), t + step)
                    if arrive > limit:
                        continue
                    new_cost = c + step if by_travel else arrive
                    _insert_pareto(nxt.setdefault((new_mask, k), []), (new_cost, arrive, key, index))
        held += sum(len(labels) for labels in nxt.values())
        if held > options.max_labels:
            raise PlanError(
                f"the label-setting programme passed {options.max_labels:,} labels on this {n}-node problem "
                "(its time windows leave too many states): use method='ortools', or raise max_labels"
            )
        history.append(layer)
        layer = nxt
        deadline_cache.clear()  # the next layer's sets are all new
        if not layer:
            break
    best: tuple[float, _Key, int] | None = None  # (objective, key, index) of the best full label
    for (mask, j), labels in layer.items():
        if mask != everyone:
            continue
        for index, (c, t, _, _) in enumerate(labels):
            total = c
            if problem.closed:
                back = max(float(ready[start]), t + float(travel[j, start]))
                if back > due[start]:
                    continue
                total = c + float(travel[j, start]) if by_travel else back
            if best is None or total < best[0]:
                best = (total, (mask, j), index)
    if best is None:
        raise PlanError("no tour meets every time window")
    order = _unwind(history + [layer], best[1], best[2])
    return Plan(
        order=tuple(order),
        cost=float(best[0]),
        objective=problem.objective,
        optimal=True,
        method="exact",
        runtime_s=time.perf_counter() - began,
        start=start,
        closed=problem.closed,
        arrivals=tuple(arrival_times(travel, ready, start, order)),
    )


def _unwind(layers: list[_Layer], key: _Key | None, index: int) -> list[int]:
    """Follow parent pointers from label ``index`` at ``key`` in the last layer back to the root."""
    order: list[int] = []
    depth = len(layers) - 1
    while key is not None and depth >= 0:
        c, t, parent_key, parent_index = layers[depth][key][index]
        if parent_key is None:
            break
        order.append(key[1])
        key, index = parent_key, parent_index
        depth -= 1
    return order[::-1]


def _insert_pareto(labels: list[_Label], new: _Label) -> None:
    """Add ``new`` = (cost, time, ...) unless dominated; drop the labels it dominates."""
    c, t = new[0], new[1]
    for old in labels:
        if old[0] <= c and old[1] <= t:
            return
    labels[:] = [old for old in labels if not (c <= old[0] and t <= old[1])]
    labels.append(new)


def solve_deadline(problem: DeadlineTSPProblem, options: SolverOptions | None = None) -> Plan:
    """TimedTSP exactly: most nodes entered before a deadline ends the episode, then earliest.

    Entering node j at time t (set S now visited) counts as ``envs.rules.entry_counts`` says (in
    short: its own deadline and the earliest deadline outside S are both >= t). A node outside S
    due exactly at t ends the episode right after this entry, which the recurrence gets for free:
    no later entry can pass that node's deadline. An entry that does not count is infeasible
    (inf), and so is every extension of it.
    """
    options = options or SolverOptions()
    _check_size(problem.n, options)
    began = time.perf_counter()
    travel, deadlines = problem.travel, problem.deadlines
    others = np.arange(1, problem.n)
    m = len(others)
    if m == 0:
        return Plan((), 0.0, "last_entry", True, "exact", time.perf_counter() - began, 0, False, (), visits=0)
    due = deadlines[others].astype(np.float64)
    _, members, _ = _subset_plan(m)
    # Earliest deadline among the nodes outside each set: none may have passed before the entry.
    outside = np.where(members, np.inf, due[None]).min(axis=1)  # [2^m]

    def deadline_rule(values: np.ndarray, masks: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        counts = entry_counts(values, due[nodes][None], outside[masks][None, :, None])
        return np.where(counts, values, np.inf)

    labels = _layered_dp(travel[0, others], travel[np.ix_(others, others)], deadline_rule)
    by_size = _subset_plan(m)[2]
    for k in range(m, 0, -1):
        masks = by_size[k]
        values = labels.label[masks]
        if np.isfinite(values).any():
            flat = int(values.argmin())
            mask, last = int(masks[flat // m]), flat % m
            order = others[labels.order(mask, last)].tolist()
            arrivals = np.cumsum([travel[a, b] for a, b in zip([0, *order[:-1]], order, strict=True)]).tolist()
            return Plan(
                order=tuple(order),
                cost=float(values.min()),
                objective="last_entry",
                optimal=True,
                method="exact",
                runtime_s=time.perf_counter() - began,
                start=0,
                closed=False,
                arrivals=tuple(arrivals),
                visits=k,
            )
    return Plan((), 0.0, "last_entry", True, "exact", time.perf_counter() - began, 0, False, (), visits=0)


# --- ColourMatch -----------------------------------------------------------------------------


def fewest_colour_changes(colours: Iterable[int]) -> tuple[int, tuple[int, ...]]:
    """BFS over the 3^N colour states: (fewest changes to one colour, the zones changed in order)."""
    start = tuple(int(c) for c in colours)
    if len(set(start)) <= 1:
        return 0, ()
    # Each state reached -> (the state it was reached from, the zone changed), None at the start.
    seen: dict[tuple[int, ...], tuple[tuple[int, ...], int] | None] = {start: None}
    queue = deque([start])
    while queue:
        state = queue.popleft()
        for z in range(len(state)):
            nxt = state[:z] + (next_colour(state[z]),) + state[z + 1 :]
            if nxt in seen:
                continue
            seen[nxt] = (state, z)
            if len(set(nxt)) == 1:
                path = []
                while (link := seen[nxt]) is not None:
                    nxt, zone = link
                    path.append(zone)
                return len(path), tuple(path[::-1])
            queue.append(nxt)
    raise AssertionError("unreachable: every colour state can reach a single colour")


_ColourKey: TypeAlias = tuple[tuple[int, ...], int]
"""A state of :func:`solve_colour`: (the zones' colours, the zone last entered or -1)."""


def solve_colour(problem: ColourProblem, options: SolverOptions | None = None) -> Plan:
    """Fastest sequence of zone entries that leaves every zone one colour (Dijkstra).

    State: (colours, zone last entered). Entering zone z from node i takes travel[i, z + 1] steps;
    entering the zone just entered again takes ``cooldown`` steps (it must cool down first). Other
    cooldowns are relaxed, which makes the optimum a lower bound under a lower-bound travel model.
    """
    began = time.perf_counter()
    colours = tuple(int(c) for c in problem.colours)
    n = len(colours)
    travel, cooldown = problem.travel, float(problem.cooldown)
    tie = count()
    start: _ColourKey = (colours, -1)
    best = {start: 0.0}
    parent: dict[_ColourKey, _ColourKey | None] = {start: None}
    heap = [(0.0, next(tie), start)]
    while heap:
        t, _, key = heapq.heappop(heap)
        if t > best[key]:
            continue
        state, here = key
        if len(set(state)) == 1:
            order: list[int] = []
            while (previous := parent[key]) is not None:
                order.append(key[1])
                key = previous
            order = order[::-1]
            times = _colour_times(travel, cooldown, order)
            return Plan(
                order=tuple(z + 1 for z in order),
                cost=t,
                objective="last_entry",
                optimal=True,
                method="exact",
                runtime_s=time.perf_counter() - began,
                start=0,
                closed=False,
                arrivals=tuple(times),
                revisits=True,
            )
        for z in range(n):
            step = cooldown if z == here else float(travel[here + 1, z + 1])
            nxt = (state[:z] + (next_colour(state[z]),) + state[z + 1 :], z)
            arrive = t + step
            if arrive < best.get(nxt, np.inf):
                best[nxt] = arrive
                parent[nxt] = key
                heapq.heappush(heap, (arrive, next(tie), nxt))
    raise AssertionError("unreachable")


def _colour_times(travel: np.ndarray, cooldown: float, order: Sequence[int]) -> list[float]:
    t, here = 0.0, -1
    out: list[float] = []
    for z in order:
        t += cooldown if z == here else float(travel[here + 1, z + 1])
        out.append(t)
        here = z
    return out
