"""Fit :class:`~planners.robot.travel.CalibratedModel` to what the scripted controller really does.

Drive plans on maps (training seeds, never the evaluation set), cut each successful episode into
legs between zone entries, and regress leg steps on (1, metres beyond the rims, radians turned);
the first leg's extra steps give ``start_offset``.

The regression is robust (``scipy.optimize.least_squares`` with the Huber loss): a leg where the
controller overshot, circled back or got stuck costs hundreds of steps more than its geometry
predicts, and under plain least squares one such leg drags every coefficient. This is an offline
tool: the coefficients the planners use are the defaults stored in ``CalibratedModel``, and
refitting does not change them.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from combrl.envs import ZONE_RADIUS, Instance

from .controller import ControllerParams, run_plans
from .tasks import plan_instance
from .travel import CalibratedModel, TravelModel, node_positions

__all__ = ["HUBER_SCALE_STEPS", "fit_calibrated_model", "fit_leg_table", "leg_table"]

HUBER_SCALE_STEPS = 5.0
"""The Huber loss's ``f_scale`` (steps): residuals smaller than this count quadratically, larger
ones linearly, so a single outlier's pull on the fit is bounded. The typical legs scatter with a
s.d. of about 3.7 steps (3.7 in the fit behind ``CalibratedModel``'s defaults; 3.4 by the MAD on
training maps 1-60 with today's controller, where three stuck legs 22-82 steps late inflate the
plain s.d. to 4.6); Huber's usual tuning of 1.345 s.d. (95 % of least squares' efficiency on
Gaussian residuals) gives 5 steps."""


def leg_table(
    instances: list[Instance], params: ControllerParams | None = None, model: TravelModel | None = None
) -> np.ndarray:
    """[L, 4] rows (is_first_leg, metres beyond the rims, radians turned, steps) of driven legs."""
    plans = [plan_instance(inst, model) for inst in instances]
    rows: list[tuple[bool, float, float, int]] = []
    for inst, plan, result in zip(instances, plans, run_plans(instances, plans, params), strict=True):
        if not result.success:
            continue
        xy = node_positions(inst)
        heading = np.array([np.cos(inst.robot_yaw), np.sin(inst.robot_yaw)])
        nodes, previous = [0, *plan.order], 0
        for k, (a, b) in enumerate(zip(nodes[:-1], nodes[1:], strict=True)):
            leg = xy[b] - xy[a]
            length = float(np.linalg.norm(leg))
            direction = leg / max(length, 1e-12)
            turn = float(np.arccos(np.clip(heading @ direction, -1.0, 1.0)))
            gap = max(0.0, length - (ZONE_RADIUS if k == 0 else 2 * ZONE_RADIUS))
            rows.append((k == 0, gap, turn, result.entries[k] - previous))
            previous, heading = result.entries[k], direction
    return np.array(rows, dtype=np.float64)


def _huber_fit(design: np.ndarray, target: np.ndarray, f_scale: float) -> np.ndarray:
    """Non-negative coefficients minimising the Huber loss of ``design @ coef - target``."""
    # Least squares, clipped into the bounds, is a start close to the answer when outliers
    # are few; the bounds keep every coefficient a cost (CalibratedModel requires >= 0).
    start, *_ = np.linalg.lstsq(design, target, rcond=None)
    result = least_squares(
        lambda coef: design @ coef - target,
        np.maximum(start, 0.0),
        jac=lambda coef: design,
        bounds=(0.0, np.inf),
        loss="huber",
        f_scale=f_scale,
        method="trf",
        x_scale="jac",
    )
    if not result.success:
        raise RuntimeError(f"robust travel-model fit did not converge: {result.message}")
    return result.x


def fit_leg_table(table: np.ndarray, f_scale: float = HUBER_SCALE_STEPS) -> tuple[CalibratedModel, dict]:
    """The robust model of a :func:`leg_table` and fit statistics.

    ``offset``, ``per_metre`` and ``per_radian`` come from the legs after the first; then
    ``start_offset`` is the Huber estimate of where the first legs' residuals under that model
    centre (the same loss, one parameter). Statistics: ``legs`` (legs after the first),
    ``residual_sd`` (steps, of those legs, outliers included) and ``beyond_scale`` (how many of
    them the loss treats as outliers: residual above ``f_scale``).
    """
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != 4:
        raise ValueError(f"a leg table has rows (is_first, gap, turn, steps), got shape {table.shape}")
    if not (np.isfinite(f_scale) and f_scale > 0):
        raise ValueError(f"f_scale must be finite and > 0, got {f_scale}")
    first_mask = table[:, 0] == 1
    legs, first = table[~first_mask], table[first_mask]
    if len(legs) < 3 or len(first) < 1:
        raise ValueError(f"need at least 3 later legs and 1 first leg to fit, got {len(legs)} and {len(first)}")
    design = np.column_stack([np.ones(len(legs)), legs[:, 1], legs[:, 2]])
    coef = _huber_fit(design, legs[:, 3], f_scale)
    predicted_first = coef[0] + coef[1] * first[:, 1] + coef[2] * first[:, 2]
    (start_offset,) = _huber_fit(np.ones((len(first), 1)), first[:, 3] - predicted_first, f_scale)
    fitted = CalibratedModel(float(coef[0]), float(coef[1]), float(coef[2]), float(start_offset))
    residual = legs[:, 3] - design @ coef
    return fitted, {
        "legs": len(legs),
        "residual_sd": float(np.std(residual)),
        "beyond_scale": int(np.sum(np.abs(residual) > f_scale)),
    }


def fit_calibrated_model(
    instances: list[Instance],
    params: ControllerParams | None = None,
    model: TravelModel | None = None,
    f_scale: float = HUBER_SCALE_STEPS,
) -> tuple[CalibratedModel, dict]:
    """Drive ``instances`` and fit the robust model to their legs (see :func:`fit_leg_table`)."""
    return fit_leg_table(leg_table(instances, params, model), f_scale)
