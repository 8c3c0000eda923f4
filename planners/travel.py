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
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
from scipy.special import lambertw

from envs import ZONE_RADIUS, Instance
from envs.world import MAX_SPEED

__all__ = [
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
SPEED_MARGIN = 1.01
"""The body's speed exceeds MAX_SPEED (1.5 m/s) by at most 0.16 % under any control we tried (the
off-centre arrow couples yaw into translation); the bound uses 1 % to stay sound."""


class TravelModel(Protocol):
    """What the planners ask of a travel model: the [N + 1, N + 1] steps between the nodes of an
    instance (both models below)."""

    def matrix(self, instance: Instance) -> np.ndarray: ...


@runtime_checkable
class TurnAwareModel(Protocol):
    """A model that predicts the entry times of whole zone orders, turns included (what the local
    search of ``planners.refine`` ranks orders by; :class:`CalibratedModel`)."""

    def arrival_times(self, instance: Instance, orders: np.ndarray) -> np.ndarray: ...


def node_positions(instance: Instance) -> np.ndarray:
    """[N + 1, 2]: the robot start, then the zone centres."""
    return np.vstack([instance.robot_xy, instance.zones])


def _envelope_constants() -> tuple[float, float, float]:
    """(v, a, b): speed bound, per-substep velocity decay a = 1 - dt/τ, and b = a / (1 - a)."""
    a = 1.0 - SUBSTEP_DT / TIME_CONSTANT
    return TERMINAL_SPEED * SPEED_MARGIN, a, a / (1.0 - a)


def max_distance_from_rest(steps: npt.ArrayLike) -> np.ndarray:
    """Metres the robot can cover at most in ``steps`` env steps from rest.

    MuJoCo's Euler integrator updates the velocity first, so after k substeps of 2 ms the speed is
    at most V(1 - (1 - dt/τ)^k) (slightly above the continuous envelope V(1 - e^(-t/τ))) and the
    position advances by dt times that speed. Real-valued ``steps`` continue the closed form.
    """
    v, a, _ = _envelope_constants()
    k = np.asarray(steps, dtype=np.float64) * (ENV_DT / SUBSTEP_DT)
    # Σ_{i=1..k} dt·V(1 - a^i) = dt·V(k - a(1 - a^k)/(1 - a))
    return SUBSTEP_DT * v * (k - a * (1.0 - a**k) / (1.0 - a))


def steps_from_rest(distance: npt.ArrayLike) -> np.ndarray:
    """The inverse of :func:`max_distance_from_rest` (real-valued steps), in closed form.

    With D = distance / (dt·V) and L = -ln a > 0, the forward map is k - b(1 - e^(-Lk)) = D. Put
    u = k - D - b: then u = -b e^(-L(u + D + b)), i.e. (Lu) e^(Lu) = -Lb e^(-L(D + b)), so
    k = D + b + W(-Lb e^(-L(D + b))) / L with W the Lambert W function. The principal branch is
    the one: at D = 0 it gives W = -Lb, i.e. k = 0, and Lb = -(1 - x) ln(1 - x) / x < 1 for
    x = dt/τ in (0, 1), so the argument stays above the branch point -1/e for every D >= 0 and W
    is real. (Lb = 0.998 here: near the branch point W loses digits, about 1e-11 substeps.)
    """
    v, a, b = _envelope_constants()
    big_l = -math.log(a)
    d = np.maximum(np.asarray(distance, dtype=np.float64), 0.0) / (SUBSTEP_DT * v)
    w = lambertw(-big_l * b * np.exp(-big_l * (d + b))).real
    # Clamped at 0: rounding near D = 0 must not give a negative time.
    k = np.maximum(d + b + w / big_l, 0.0)
    return k * (SUBSTEP_DT / ENV_DT)


@dataclasses.dataclass(frozen=True)
class LowerBoundModel:
    """Steps between zone entries that no trajectory can beat.

    Entries of zones i and j are at least max(0, d - 2r) apart in path length (r = 0.2, the robot
    enters at the rim), r from the start point; no speed exceeds SPEED_MARGIN x MAX_SPEED (1.01 x
    1.5 m/s), and the first leg starts from rest. Consecutive entries take at least one step.
    """

    def matrix(self, instance: Instance) -> np.ndarray:
        xy = node_positions(instance)
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        gap = np.maximum(0.0, d - 2 * ZONE_RADIUS)
        steps = gap / (TERMINAL_SPEED * SPEED_MARGIN * ENV_DT)
        steps[0] = steps_from_rest(np.maximum(0.0, d[0] - ZONE_RADIUS))
        steps = np.maximum(steps, 1.0)
        np.fill_diagonal(steps, 0.0)
        steps[:, 0] = 0.0  # nothing returns to the start
        return steps


@dataclasses.dataclass(frozen=True)
class CalibratedModel:
    """Steps the scripted controller takes per leg: ``offset + per_metre·max(0, d - 2r) +
    per_radian·turn``, where ``turn`` is the change of direction at the leg's start (the first
    leg turns from the robot's initial heading and starts from rest: ``start_offset`` more).

    The defaults are ``planners.calibrate.fit_calibrated_model``, in its earlier plain
    least-squares form, on the legs the default scripted controller drove on PointTSP training
    maps 1-60 (840 legs; residual s.d. 3.7 steps; without the turn term it was 14.7 for an earlier
    controller). They are kept as recorded: the fit (now robust) is an offline tool, and a refit
    is a deliberate change of these numbers. :meth:`matrix` is the turn-free part, which the
    exact programmes optimise; :meth:`arrival_times` adds the turns, which the local search in
    ``planners.refine`` uses.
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
