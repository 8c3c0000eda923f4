"""A certified bound that sees the robot's inertia: two consecutive legs cannot both be fast when
the path turns between them.

:class:`~planners.robot.travel.LowerBoundModel` bounds each leg on its own (straight, at the top speed),
so a tour that zig-zags costs no more than one that runs straight. This module adds what no
trajectory can avoid at a turn, and optimises it exactly over zone orders. Every number it returns
is a proof, by the chain below.

1. **Relaxed dynamics (measured envelope).** Follow the robot's centre of mass ``p`` (not the body
   origin, whose velocity jumps whenever the chattering yaw servo kicks the off-centre arrow). In
   MuJoCo's Euler integrator, with ṽ_n = (p_n - p_{n-1}) / h over the 2 ms substeps,
   ``ṽ_{n+1} = a·ṽ_n + h·u_n`` with ``a = 1 / (1 + h/τ)`` (damping is integrated implicitly) and
   the residual ``|u_n| <= ACCEL`` (thrust 2.891 m/s² plus two small effects of the off-centre
   arrow; an envelope measured with a 2 % margin, see ``ACCEL``). Also ``|ṽ| <= SPEED`` (measured
   with a margin) and the centre of mass is ``COM_OFFSET`` from the origin (exact: the arrow's
   mass), so "origin within r of a zone centre" implies "p within r + COM_OFFSET". The thrust's
   direction (the heading) is left free: a relaxation, so every bound under it holds for the real
   robot as far as the envelopes do. Tests measure the envelopes on MuJoCo under random,
   bang-bang, sinusoidal and square-wave controls.
2. **Two legs at once (a dual certificate).** Entries of zones i, j, k at steps 0, T1, T1 + T2 are
   impossible if some multipliers λ1, λ2 >= 0 and unit vectors f1, f2 make
   ``λ1 f1·(p_j - p_i) + λ2 f2·(p_k - p_j)`` larger than the dynamics allow. Its largest value over
   the controls is ``SPEED·|...|·(entry velocity) + ACCEL·Σ_m |g_m|`` (a sum over substeps of the
   multipliers' kernel) and its smallest over the three disks is the geometric term minus the
   radii. Weak duality makes any (λ, f) a proof; the family is searched on a grid of the ratio
   λ2/λ1 and the angle between f1 and f2, the common rotation being optimal in closed form. The
   smallest T1 + T2 no grid point rules out is :func:`triple_excess`'s bound on two legs (the
   isotropic relaxation is convex, so finer grids gain < 1 step: measured).
3. **Over orders (exact).** With L_m >= P_m (the single-leg bound) and L_m + L_{m+1} >= B_m (the
   triple), each state (zones visited, previous zone, last zone) carries lower bounds on the last
   entry time, the one before it and their sum; every transition maps lower bounds to lower bounds,
   and a state keeps the minimum over the paths that reach it, so the programme's value bounds
   every order (:func:`inertial_last_entry`, and the TimedTSP and ColourMatch variants).

The bound holds for any controller; the tests replay real MuJoCo episodes through it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from combrl.envs import ZONE_RADIUS, Instance
from combrl.envs.rules import COOLDOWN_STEPS, bonus_bound, entry_counts, hamming_distance, next_colour

from .travel import ACCEL, COM_OFFSET, DECAY, SPEED, SUBSTEP_DT, LowerBoundModel, node_positions

__all__ = [
    "ACCEL",
    "COM_OFFSET",
    "SPEED",
    "InertialBound",
    "inertial_bound",
    "triple_excess",
]

SUBSTEPS = 10
_RADIUS = ZONE_RADIUS + COM_OFFSET
_MAX_LEG = 160
"""Legs longer than this (steps; 4.8 m at top speed) keep their single-leg bound."""
_MAX_EXCESS = 60
"""The scan stops here: a triple whose every split up to 60 steps over its single-leg bounds is
ruled out is credited 61 (sound: the scan proved it)."""
_TOL = 1e-9
"""A certificate counts when it clears 0 by this (metres), far above float64 rounding."""


def _kernel_constants() -> tuple[float, float]:
    h, a = SUBSTEP_DT, DECAY
    return h * a / (1.0 - a), h * h / (1.0 - a)


@functools.lru_cache(maxsize=2)
def _grid(n_ratio: int = 12, n_angle: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(λ1, λ2, angle between f1 and f2) of the certificate family, flattened."""
    ratio = (np.arange(n_ratio) + 1) / n_ratio * (math.pi / 2)
    angle = np.linspace(0.0, math.pi, n_angle)
    r, c = np.meshgrid(ratio, angle, indexing="ij")
    return np.cos(r.ravel()), np.sin(r.ravel()), c.ravel()


@functools.lru_cache(maxsize=2)
def _dynamics_terms(from_rest: bool) -> np.ndarray:
    """[T1, T2, family]: the most the dynamics let the certificate's left side be, plus the radii.

    With j = N1 - m substeps before entry j (N1 = 10·T1) and E = 1 - a^(N2), the kernel of thrust
    u_m is C·[λ1 (1 - a^j) f1 + λ2 a^j E f2] before entry j and C·λ2 (1 - a^(N - m)) f2 after,
    C = h² / (1 - a); its norm summed over m is a prefix sum in T1 for each T2. The entry
    velocity's coefficient is c_w(N) = h·a(1 - a^N)/(1 - a) (0 from rest).
    """
    l1, l2, chi = _grid()
    cos_chi = np.cos(chi)
    cw_scale, c = _kernel_constants()
    a = DECAY
    j = np.arange(1, SUBSTEPS * _MAX_LEG + 1)
    aj = a**j
    t1 = np.arange(_MAX_LEG + 1)
    n1 = SUBSTEPS * t1
    out = np.empty((_MAX_LEG + 1, _MAX_LEG + 1, len(l1)))
    # Radii: the start point is known to within COM_OFFSET, the zones to within r + COM_OFFSET.
    start_radius = COM_OFFSET if from_rest else _RADIUS
    middle = np.sqrt(np.maximum(l1**2 + l2**2 - 2 * l1 * l2 * cos_chi, 0.0))
    radii = start_radius * l1 + _RADIUS * (middle + l2)
    for t2 in range(_MAX_LEG + 1):
        n2 = SUBSTEPS * t2
        e = 1.0 - a**n2
        x = (1.0 - aj)[:, None] * l1
        y = (aj * e)[:, None] * l2
        norms = np.sqrt(np.maximum(x * x + y * y + 2 * x * y * cos_chi, 0.0))
        before = np.concatenate([np.zeros((1, len(l1))), np.cumsum(norms, axis=0)])[::SUBSTEPS]
        after = l2 * (n2 - a * (1.0 - a**n2) / (1.0 - a))
        thrust = ACCEL * c * (before + after)
        if from_rest:
            velocity = 0.0
        else:
            c1 = (cw_scale * (1.0 - a**n1))[:, None]
            dc = (cw_scale * (a**n1 - a ** (n1 + n2)))[:, None]
            square = (c1 * l1) ** 2 + (dc * l2) ** 2 + 2 * c1 * dc * l1 * l2 * cos_chi
            velocity = SPEED * np.sqrt(np.maximum(square, 0.0))
        out[:, t2] = radii + velocity + thrust
    out.setflags(write=False)
    return out


def single_legs(instance: Instance) -> np.ndarray:
    """[N + 1, N + 1] whole steps each leg takes at least (LowerBoundModel, rounded up: entries
    are on whole steps)."""
    return np.ceil(LowerBoundModel().matrix(instance) - 1e-9)


def triple_excess(instance: Instance, legs: np.ndarray | None = None) -> np.ndarray:
    """[N + 1, N + 1, N + 1] whole steps that entries of j then k after an entry of i (node 0 is the
    start, at rest) take beyond ``legs[i, j] + legs[j, k]``; 0 where i == j or j == k or k == 0.

    Each value is the smallest excess e such that some split T1 + T2 = legs[i, j] + legs[j, k] + e
    with T1 >= legs[i, j], T2 >= legs[j, k] is not ruled out by a certificate of the family.
    """
    legs = single_legs(instance) if legs is None else legs
    xy = node_positions(instance)
    n = len(xy)
    i, j, k = np.meshgrid(np.arange(n), np.arange(1, n), np.arange(1, n), indexing="ij")
    keep = (i != j) & (j != k)
    i, j, k = i[keep], j[keep], k[keep]
    excess = np.zeros((n, n, n))
    l1, l2, chi = _grid()
    d1v, d2v = xy[j] - xy[i], xy[k] - xy[j]
    d1, d2 = np.linalg.norm(d1v, axis=1), np.linalg.norm(d2v, axis=1)
    turn = np.abs(np.arctan2(d1v[:, 0] * d2v[:, 1] - d1v[:, 1] * d2v[:, 0], np.sum(d1v * d2v, axis=1)))
    # max over the common rotation of λ1 f1·Δ1 + λ2 f2·Δ2 = |λ1 Δ1 + λ2 R(-χ) Δ2|
    geometric = np.sqrt(
        np.maximum(
            (l1 * d1[:, None]) ** 2
            + (l2 * d2[:, None]) ** 2
            + 2 * l1 * l2 * (d1 * d2)[:, None] * np.cos(chi[None] - turn[:, None]),
            0.0,
        )
    )
    p1, p2 = legs[i, j].astype(np.int64), legs[j, k].astype(np.int64)
    for from_rest in (False, True):
        table = _dynamics_terms(from_rest)
        active = np.flatnonzero((i == 0) == from_rest)
        found = np.full(len(i), _MAX_EXCESS + 1, dtype=np.int64)
        for e in range(_MAX_EXCESS + 1):
            if len(active) == 0:
                break
            split = np.arange(e + 1)
            t1 = p1[active, None] + split
            t2 = p2[active, None] + e - split
            inside = (t1 <= _MAX_LEG) & (t2 <= _MAX_LEG)
            margin = geometric[active, None, :] - table[np.minimum(t1, _MAX_LEG), np.minimum(t2, _MAX_LEG)]
            ruled_out = inside & (margin.max(axis=-1) > _TOL)
            open_ = ~ruled_out.all(axis=1)
            found[active[open_]] = e
            active = active[~open_]
        rows = (i == 0) == from_rest
        excess[i[rows], j[rows], k[rows]] = found[rows]
    return excess


class InertialBound(NamedTuple):
    """What :func:`inertial_bound` proves about an instance."""

    last_entry: float
    """Steps before which no trajectory can finish (inf if none can)."""
    visits: int
    """The most zones any trajectory enters (TimedTSP; N elsewhere)."""
    value: float
    """The certified upper bound on the return."""


def _extend(
    c: np.ndarray, y: np.ndarray, f: np.ndarray, step: np.ndarray | float, triple: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower bounds (t_last, t_prev, their sum) after one more entry, from a state's (c, y, f):
    step = legs[last, next], triple = legs[prev, last] + legs[last, next] + excess."""
    c_new = np.maximum(c + step, y + triple)
    f_new = f + triple
    c_new = np.maximum(c_new, np.ceil((f_new + step) / 2 - 1e-9))  # 2t' = (t' + t) + L >= f' + step
    return c_new, c, np.maximum(f_new, c_new + c)


def _tsp_layers(legs: np.ndarray, excess: np.ndarray, deadlines: np.ndarray | None) -> Iterator[tuple[int, np.ndarray]]:
    """The programme over (visited set, prev, last) for PointTSP and TimedTSP: yields (size, c)
    per layer, c [masks of that size, prev, last] (prev index n stands for the start)."""
    n = legs.shape[0] - 1
    zl = legs[1:, 1:]
    # triple[p, l, k] with p in 0..n-1 zones, p = n the start
    triple = np.empty((n + 1, n, n))
    triple[:n] = legs[1:, 1:, None] + legs[None, 1:, 1:] + excess[1:, 1:, 1:]
    triple[n] = legs[0, 1:, None] + legs[None, 1:, 1:] + excess[0, 1:, 1:]
    full = 1 << n
    popcount = np.array([bin(m).count("1") for m in range(full)])
    members = (np.arange(full)[:, None] >> np.arange(n)) & 1
    due = None if deadlines is None else np.asarray(deadlines, dtype=np.float64)
    outside = None if due is None else np.where(members == 1, np.inf, due[None]).min(axis=1)
    inf = np.inf
    c = np.full((full, n + 1, n), inf)
    y = np.full_like(c, inf)
    f = np.full_like(c, inf)
    first = 1 << np.arange(n)
    c[first, n, np.arange(n)] = legs[0, 1:]
    y[first, n, np.arange(n)] = 0.0
    f[first, n, np.arange(n)] = legs[0, 1:]

    def prune(masks: np.ndarray) -> None:
        if due is None or outside is None:
            return
        sel = c[masks]  # [M, prev, last]
        ok = entry_counts(sel, due[None, None, :], outside[masks][:, None, None])
        sel[~ok] = inf
        c[masks] = sel

    prune(first)
    yield 1, c[first]
    for size in range(1, n):
        masks = np.flatnonzero(popcount == size)
        for k in range(n):
            src = masks[(masks >> k) & 1 == 0]
            if len(src) == 0:
                continue
            # An unreachable (or pruned) state has c = inf, and _extend keeps all three inf.
            cn, yn, fn = _extend(c[src], y[src], f[src], zl[None, None, :, k], triple[None, :, :, k])
            dst = src | (1 << k)
            # new state (dst, prev = last, last = k): minimum over the old prev
            c[dst, :n, k] = np.minimum(c[dst, :n, k], cn.min(axis=1))
            y[dst, :n, k] = np.minimum(y[dst, :n, k], yn.min(axis=1))
            f[dst, :n, k] = np.minimum(f[dst, :n, k], fn.min(axis=1))
        nxt = np.flatnonzero(popcount == size + 1)
        prune(nxt)
        yield size + 1, c[nxt]


def _colour_bound(legs: np.ndarray, excess: np.ndarray, colours: np.ndarray) -> float:
    """Earliest last entry of any zone sequence that makes every zone one colour, layer by layer
    (number of entries) over (colours, prev, last). Re-entering the zone just changed needs the
    cooldown, and so does coming back to it after one other zone."""
    n = len(colours)
    # Colour state k is the base-3 number of the colours, zone 0 the most significant digit.
    states = np.array(np.meshgrid(*[np.arange(3)] * n, indexing="ij")).reshape(n, -1).T  # [3^n, n]
    powers = 3 ** np.arange(n)[::-1]
    solved = hamming_distance(states) == 0
    # successor of each state when zone z changes colour
    changed = [np.where(np.arange(n) == z, next_colour(states), states) for z in range(n)]
    succ = np.stack([(c * powers).sum(axis=-1) for c in changed], axis=1)
    zl = legs[1:, 1:].copy()
    np.fill_diagonal(zl, COOLDOWN_STEPS)
    triple = np.empty((n + 1, n, n))
    triple[:n] = zl[:, :, None] + zl[None, :, :] + excess[1:, 1:, 1:]
    back = np.arange(n)
    triple[back, :, back] = np.maximum(triple[back, :, back], COOLDOWN_STEPS)  # p, l, p
    triple[n] = legs[0, 1:, None] + zl[None, :, :] + excess[0, 1:, 1:]
    inf = np.inf
    s0 = int((np.asarray(colours) * powers).sum())
    if solved[s0]:
        return 0.0  # the generator never makes one (SPEC section 2), but a hand-made one may
    n_states = len(states)
    c = np.full((n_states, n + 1, n), inf)
    y, f = c.copy(), c.copy()
    first = succ[s0]
    c[first, n, back] = legs[0, 1:]
    y[first, n, back] = 0.0
    f[first, n, back] = legs[0, 1:]
    best = inf
    while True:
        done = np.where(solved[:, None, None], c, inf).min()
        best = min(best, float(done))
        live = np.isfinite(c) & ~solved[:, None, None]
        if not live.any() or c[live].min() >= best:
            return best
        nc, ny, nf = np.full_like(c, inf), np.full_like(c, inf), np.full_like(c, inf)
        for k in range(n):
            cn, yn, fn = _extend(c, y, f, zl[None, None, :, k], triple[None, :, :, k])
            cn, yn, fn = (np.where(live, v, inf).min(axis=1) for v in (cn, yn, fn))  # [S, last]
            dst = succ[:, k]
            np.minimum.at(nc[:, :n, k], dst, cn)
            np.minimum.at(ny[:, :n, k], dst, yn)
            np.minimum.at(nf[:, :n, k], dst, fn)
        c, y, f = nc, ny, nf


def inertial_bound(instance: Instance) -> InertialBound:
    """The certified upper bound on ``instance``'s return under the inertial model (module doc)."""
    legs = single_legs(instance)
    excess = triple_excess(instance, legs)
    n = instance.n_zones
    if instance.task == "ColourMatch":
        assert instance.colours is not None
        last = float(_colour_bound(legs, excess, np.asarray(instance.colours)))
        return InertialBound(last, n, float(hamming_distance(np.asarray(instance.colours))) + bonus_bound(last))
    visits, last = 0, math.inf
    for size, c in _tsp_layers(legs, excess, instance.deadlines):
        if np.isfinite(c).any():
            visits = size
            if size == n:
                last = float(c.min())
    if visits == n:
        return InertialBound(last, n, n + bonus_bound(last))
    return InertialBound(last, visits, float(visits))
