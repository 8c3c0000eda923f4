"""Fit :class:`~planners.travel.CalibratedModel` to what the scripted controller really does.

Drive plans on maps (training seeds, never the evaluation set), cut each successful episode into
legs between zone entries, and regress leg steps on (1, metres beyond the rims, radians turned)
by least squares; the first leg's extra steps give ``start_offset``.
"""

from __future__ import annotations

import numpy as np

from envs import ZONE_RADIUS, Instance

from .controller import ControllerParams, run_plans
from .tasks import plan_instance
from .travel import CalibratedModel, node_positions

__all__ = ["fit_calibrated_model", "leg_table"]


def leg_table(instances: list[Instance], params: ControllerParams | None = None, model=None) -> np.ndarray:
    """[L, 4] rows (is_first_leg, metres beyond the rims, radians turned, steps) of driven legs."""
    plans = [plan_instance(inst, model) for inst in instances]
    rows = []
    for inst, plan, result in zip(instances, plans, run_plans(instances, plans, params)):
        if not result.success:
            continue
        xy = node_positions(inst)
        heading = np.array([np.cos(inst.robot_yaw), np.sin(inst.robot_yaw)])
        nodes, previous = [0, *plan.order], 0
        for k, (a, b) in enumerate(zip(nodes[:-1], nodes[1:])):
            leg = xy[b] - xy[a]
            length = float(np.linalg.norm(leg))
            direction = leg / max(length, 1e-12)
            turn = float(np.arccos(np.clip(heading @ direction, -1.0, 1.0)))
            gap = max(0.0, length - (ZONE_RADIUS if k == 0 else 2 * ZONE_RADIUS))
            rows.append((k == 0, gap, turn, result.entries[k] - previous))
            previous, heading = result.entries[k], direction
    return np.array(rows, dtype=np.float64)


def fit_calibrated_model(
    instances: list[Instance], params: ControllerParams | None = None, model=None
) -> tuple[CalibratedModel, dict]:
    """The least-squares model and fit statistics (legs, residual standard deviation in steps)."""
    table = leg_table(instances, params, model)
    legs = table[table[:, 0] == 0]
    design = np.column_stack([np.ones(len(legs)), legs[:, 1], legs[:, 2]])
    coef, *_ = np.linalg.lstsq(design, legs[:, 3], rcond=None)
    coef = np.maximum(coef, 0.0)
    first = table[table[:, 0] == 1]
    predicted_first = coef[0] + coef[1] * first[:, 1] + coef[2] * first[:, 2]
    start_offset = max(0.0, float(np.mean(first[:, 3] - predicted_first)))
    fitted = CalibratedModel(float(coef[0]), float(coef[1]), float(coef[2]), start_offset)
    residual = legs[:, 3] - design @ coef
    return fitted, {"legs": int(len(legs)), "residual_sd": float(np.std(residual))}
