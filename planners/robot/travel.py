"""Travel-time models: zone geometry in, steps between zone entries out.

* :class:`LowerBoundModel` — steps that no trajectory can beat (SPEC section 6). Planning under it
  gives a **certified upper bound** on the return of an instance.
* :class:`CalibratedModel` — steps the scripted controller really takes (fitted), for ranking plans.

Both produce an [N + 1, N + 1] matrix over node 0 = robot start and node i + 1 = zone i; the start
row is the first leg from rest.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
from scipy.special import lambertw

from combrl.envs import ZONE_RADIUS, Instance
from combrl.envs.world import MAX_SPEED

__all__ = [
    "ACCEL",
    "COM_OFFSET",
    "MEASURED_ENVELOPES",
    "SPEED",
    "CalibratedModel",
    "LowerBoundModel",
    "TravelModel",
    "TurnAwareModel",
    "max_distance_from_rest",
    "node_positions",
    "steps_from_rest",
]

ENV_DT = 0.02
SUBSTEP_DT = 0.002
TERMINAL_SPEED = MAX_SPEED
"""Terminal speed under full thrust (m/s): the env's own constant, so the two cannot drift apart."""
TIME_CONSTANT = 0.0051888 / 0.01  # mass / slide damping, seconds
DECAY = 1.0 / (1.0 + SUBSTEP_DT / TIME_CONSTANT)
"""Velocity kept per 2 ms substep without thrust: MuJoCo's Euler integrates joint damping
implicitly (measured 0.99616034, this 0.99616034)."""

# The certified bounds follow the robot's centre of mass p, not its body origin o: the yaw servo
# swings the origin about p (o = p - COM_OFFSET·heading), so the origin can outrun any envelope
# of its own (1.67x the from-rest envelope in one step, measured), while p moves only as the
# thrust and the damping let it. Entry is decided at the origin; "o within r of a zone" gives
# "p within r + COM_OFFSET", and between two entries p covers at least the distance of the zone
# centres less 2r + 2·COM_OFFSET. What p can do is the relaxed model of planners.robot.bound:
# ṽ_{n+1} = DECAY·ṽ_n + h·u_n over the 2 ms substeps (ṽ_n = (p_n - p_{n-1}) / h), |u_n| <= ACCEL,
# |ṽ_n| <= SPEED. COM_OFFSET is exact (the MJCF's masses); ACCEL and SPEED are measured envelopes
# with stated margins (tests/planners/robot/test_bound.py measures them): the two ingredients of every
# certified bound that are not derived.
COM_OFFSET = 0.0193
"""m: the centre of mass sits 0.1 · m_arrow / (m_ball + m_arrow) = 0.1 · 0.001 / 0.0051888 =
0.019272 m ahead of the body origin (densities 1, sphere r 0.1, box half-size 0.05 at x 0.1);
rounded up."""
ACCEL = 3.01
"""m/s²: an envelope of the centre of mass's acceleration residual |ṽ_{n+1} - a ṽ_n| / h,
measured with a margin. Thrust alone is 0.015 N on 5.1888 g = 2.891. Two effects of the
off-centre arrow add to it: the slide damping acts on the origin's velocity, which differs from
the centre of mass's by ω × r_c (at most 1.927/s · 3.1 rad/s · 0.0193 m = 0.116, perpendicular
to the thrust), and the centre of mass moves along a chord while the arrow turns (an estimated
≤ 0.09 when the yaw rate chatters). These are estimates, not a proof; what the bound rests on is
the measurement: the largest residual over random, bang-bang, sinusoidal and square-wave controls
is 2.950 (first substep from rest included), and 3.01 is 2 % above it
(``tests/planners/robot/test_bound.py``)."""
SPEED = 1.515
"""m/s: an envelope of the centre of mass's speed, measured with a margin (at most 1.4995 m/s
over the same controls; nominal 1.5). The relaxed model alone would allow h·ACCEL/(1 - a) =
1.568, which costs ~5 steps of bound per map."""
MEASURED_ENVELOPES = (
    ("ACCEL", ACCEL, "m/s²", 2.950),
    ("SPEED", SPEED, "m/s", 1.4995),
)
"""(name, value, unit, largest measured): the certified bounds' measured ingredients."""


class TravelModel(Protocol):
    """What the planners ask of a travel model: the [N + 1, N + 1] steps between the nodes of an
    instance (both models below)."""

    def matrix(self, instance: Instance) -> np.ndarray: ...


@runtime_checkable
class TurnAwareModel(Protocol):
    """A model that predicts the entry times of whole zone orders, turns included (what the local
    search of ``planners.robot.turn_search`` ranks orders by; :class:`CalibratedModel`)."""

    def arrival_times(self, instance: Instance, orders: np.ndarray) -> np.ndarray: ...


def node_positions(instance: Instance) -> np.ndarray:
    """[N + 1, 2]: the robot start, then the zone centres."""
    return np.vstack([instance.robot_xy, instance.zones])


def _ramp_constants() -> tuple[float, float, float, int]:
    """(v, a, b, m): the relaxed model's terminal speed v = h·ACCEL / (1 - a), the decay a,
    b = a / (1 - a), and m, the last substep at which the relaxed speed v(1 - a^n) is <= SPEED."""
    a = DECAY
    v = SUBSTEP_DT * ACCEL / (1.0 - a)
    return v, a, a / (1.0 - a), math.floor(math.log(1.0 - SPEED / v) / math.log(a))


def _ramp(k: np.ndarray | np.float64, v: float, a: float) -> Any:
    # Σ_{n=1..k} h·v(1 - a^n) = h·v(k - a(1 - a^k)/(1 - a))
    return SUBSTEP_DT * v * (k - a * (1.0 - a**k) / (1.0 - a))


def max_distance_from_rest(steps: npt.ArrayLike) -> np.ndarray:
    """Metres the centre of mass can cover at most in ``steps`` env steps from rest.

    From rest the relaxed model's speed after n substeps is at most min(SPEED, v(1 - a^n)),
    v = h·ACCEL / (1 - a), and the position advances by h times that speed (ṽ is the position's
    own difference quotient): Σ_{n=1..k} h·min(SPEED, v(1 - a^n)), which is the ramp's closed
    form up to substep m and SPEED from there. Exact at whole substeps; real-valued ``steps``
    continue the same formula (monotone, continuous).
    """
    v, a, _, m = _ramp_constants()
    k = np.asarray(steps, dtype=np.float64) * (ENV_DT / SUBSTEP_DT)
    return np.where(k <= m, _ramp(k, v, a), _ramp(np.float64(m), v, a) + SUBSTEP_DT * SPEED * (k - m))


def steps_from_rest(distance: npt.ArrayLike) -> np.ndarray:
    """The inverse of :func:`max_distance_from_rest` (real-valued steps), in closed form.

    On the ramp, with D = distance / (h·v) and L = -ln a > 0, the forward map is k - b(1 - e^(-Lk))
    = D. Put u = k - D - b: then u = -b e^(-L(u + D + b)), i.e. (Lu) e^(Lu) = -Lb e^(-L(D + b)), so
    k = D + b + W(-Lb e^(-L(D + b))) / L with W the Lambert W function. The principal branch is
    the one: at D = 0 it gives W = -Lb, i.e. k = 0, and Lb = -(1 - x) ln(1 - x) / x < 1 for
    x = h/τ in (0, 1), so the argument stays above the branch point -1/e for every D >= 0 and W
    is real. (Lb = 0.998 here: near the branch point W loses digits, about 1e-11 substeps.)
    Past the ramp's end, each metre costs 1 / (h·SPEED) substeps.
    """
    v, a, b, m = _ramp_constants()
    big_l = -math.log(a)
    distance = np.maximum(np.asarray(distance, dtype=np.float64), 0.0)
    d = distance / (SUBSTEP_DT * v)
    w = lambertw(-big_l * b * np.exp(-big_l * (d + b))).real
    # Clamped at 0: rounding near D = 0 must not give a negative time.
    on_ramp = np.maximum(d + b + w / big_l, 0.0)
    end = float(_ramp(np.float64(m), v, a))
    k = np.where(distance <= end, on_ramp, m + (distance - end) / (SUBSTEP_DT * SPEED))
    return k * (SUBSTEP_DT / ENV_DT)


@dataclasses.dataclass(frozen=True)
class LowerBoundModel:
    """Steps between zone entries that no trajectory can beat.

    Between entries of zones i and j the centre of mass covers at least max(0, d - 2r - 2c)
    (r = 0.2, the robot enters at the rim; c = COM_OFFSET, the origin's swing about the centre of
    mass), from the start d - r - 2c; it moves at most SPEED, and the first leg starts from rest
    (:func:`max_distance_from_rest`). Consecutive entries take at least one step.
    """

    def matrix(self, instance: Instance) -> np.ndarray:
        xy = node_positions(instance)
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        gap = np.maximum(0.0, d - 2 * ZONE_RADIUS - 2 * COM_OFFSET)
        steps = gap / (SPEED * ENV_DT)
        steps[0] = steps_from_rest(np.maximum(0.0, d[0] - ZONE_RADIUS - 2 * COM_OFFSET))
        steps = np.maximum(steps, 1.0)
        np.fill_diagonal(steps, 0.0)
        steps[:, 0] = 0.0  # nothing returns to the start
        return steps


@dataclasses.dataclass(frozen=True)
class CalibratedModel:
    """Steps the scripted controller takes per leg: ``offset + per_metre·max(0, d - 2r) +
    per_radian·turn``, where ``turn`` is the change of direction at the leg's start (the first
    leg turns from the robot's initial heading and starts from rest: ``start_offset`` more).

    The defaults are ``planners.robot.calibrate.fit_calibrated_model``, in its earlier plain
    least-squares form, on the legs the default scripted controller drove on PointTSP training
    maps 1-60 (840 legs; residual s.d. 3.7 steps; without the turn term it was 14.7 for an earlier
    controller). They are kept as recorded: the fit (now robust) is an offline tool, and a refit
    is a deliberate change of these numbers. :meth:`matrix` is the turn-free part, which the
    exact programmes optimise; :meth:`arrival_times` adds the turns, which the local search in
    ``planners.robot.turn_search`` uses.
    """

    offset: float = 13.7
    per_metre: float = 34.8
    per_radian: float = 13.5
    start_offset: float = 7.2

    def __post_init__(self) -> None:
        for name in ("offset", "per_metre", "per_radian", "start_offset"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")

    def matrix(self, instance: Instance) -> np.ndarray:
        """[N + 1, N + 1] steps between nodes, turns left out (averaged into nothing)."""
        xy = node_positions(instance)
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        steps = self.offset + self.per_metre * np.maximum(0.0, d - 2 * ZONE_RADIUS)
        steps[0] = self.start_offset + self.offset + self.per_metre * np.maximum(0.0, d[0] - ZONE_RADIUS)
        np.fill_diagonal(steps, 0.0)
        steps[:, 0] = 0.0
        return steps

    def arrival_times(self, instance: Instance, orders: np.ndarray) -> np.ndarray:
        """[K, L] predicted entry step of each zone of ``orders`` [K, L] (zone indices), with turns."""
        orders = np.asarray(orders)
        xy = node_positions(instance)
        path = np.concatenate([np.zeros((len(orders), 1), dtype=np.int64), orders + 1], axis=1)
        legs = xy[path[:, 1:]] - xy[path[:, :-1]]  # [K, L, 2]
        length = np.linalg.norm(legs, axis=-1)
        direction = legs / np.maximum(length[..., None], 1e-12)
        heading = np.array([math.cos(instance.robot_yaw), math.sin(instance.robot_yaw)])
        before = np.concatenate([np.broadcast_to(heading, (len(orders), 1, 2)), direction[:, :-1]], axis=1)
        turn = np.arccos(np.clip(np.sum(before * direction, axis=-1), -1.0, 1.0))
        gap = np.maximum(0.0, length - 2 * ZONE_RADIUS)
        gap[:, 0] = np.maximum(0.0, length[:, 0] - ZONE_RADIUS)
        steps = self.offset + self.per_metre * gap + self.per_radian * turn
        steps[:, 0] += self.start_offset
        return np.cumsum(steps, axis=1)
