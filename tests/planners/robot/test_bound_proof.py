"""Issue 26: the certified bound holds for any control from any start, on short legs too.

An adversary optimises per-step controls from rest (and from full speed) to push the body origin
as far as it can in 1-10 steps; the bound's reach (the centre of mass's envelope plus the
origin's swing about it) must cover every result. Then hand-made instances with a zone 0.5 mm to
1 m from the start: no episode, however driven, returns more than ``planners.robot.upper_bound``.
"""

import math

import mujoco
import numpy as np
import pytest

from combrl import envs
from combrl.envs.world import MAX_SPEED, SUBSTEPS, load_model_xml
from combrl.planners.robot import replay_actions
from combrl.planners.robot.optimise import drive_plans
from combrl.planners.robot.tasks import plan_instance, upper_bound
from combrl.planners.robot.travel import COM_OFFSET, ENV_DT, SPEED, max_distance_from_rest


def _origin_displacements(controls: np.ndarray, yaw0: float, run_up: int = 0) -> np.ndarray:
    """[K] |o_T - o_0| of the body origin under each [T, 2] control sequence of ``controls``
    [K, T, 2], from heading ``yaw0``: from rest, or after ``run_up`` steps of full thrust."""
    model = mujoco.MjModel.from_xml_string(load_model_xml())
    data = mujoco.MjData(model)
    yaw = model.jnt_qposadr[model.joint("z").id]
    out = np.empty(len(controls))
    for i, sequence in enumerate(controls):
        mujoco.mj_resetData(model, data)
        data.qpos[yaw] = yaw0
        data.ctrl[:] = (1.0, 0.0)
        for _ in range(run_up * SUBSTEPS):
            mujoco.mj_step(model, data)
        start = data.qpos[:2].copy()
        for ctrl in sequence:
            data.ctrl[:] = ctrl
            for _ in range(SUBSTEPS):
                mujoco.mj_step(model, data)
        out[i] = math.hypot(*(data.qpos[:2] - start))
    return out


def _adversary(steps: int, run_up: int, seed: int) -> float:
    """The largest origin displacement found in ``steps`` steps: random controls (bang-bang and
    full thrust among them), then hill climbing around the best eight."""
    rng = np.random.default_rng(seed)
    candidates = rng.uniform(-1, 1, (160, steps, 2))
    candidates[:40] = np.sign(candidates[:40])
    candidates[40:60, :, 0] = 1.0
    best = candidates[np.argsort(_origin_displacements(candidates, 0.3, run_up))[-8:]]
    for _ in range(12):
        trial = np.clip(np.repeat(best, 6, axis=0) + rng.normal(0, 0.3, (48, steps, 2)), -1, 1)
        pool = np.concatenate([best, trial])
        best = pool[np.argsort(_origin_displacements(pool, 0.3, run_up))[-8:]]
    return float(_origin_displacements(best[-1:], 0.3, run_up)[0])


@pytest.mark.parametrize("steps", [1, 2, 3, 5, 10])
def test_no_control_moves_the_origin_beyond_the_bounds_reach_from_rest(steps):
    worst = _adversary(steps, run_up=0, seed=steps)
    assert worst <= float(max_distance_from_rest(steps)) + 2 * COM_OFFSET
    if steps == 1:
        # The swing is real: the origin outruns the centre of mass's envelope (the bound without
        # its 2 x COM_OFFSET would not be one; issue 26 measured 1.67x in one step).
        assert worst > 1.3 * float(max_distance_from_rest(1))


@pytest.mark.parametrize(
    "steps", [pytest.param(1, marks=pytest.mark.slow), 3, pytest.param(10, marks=pytest.mark.slow)]
)
def test_no_control_moves_the_origin_beyond_the_bounds_reach_at_full_speed(steps):
    worst = _adversary(steps, run_up=150, seed=10 + steps)
    assert worst <= SPEED * ENV_DT * steps + 2 * COM_OFFSET
    assert worst > 0.9 * MAX_SPEED * ENV_DT * steps  # the adversary really ran


def _hand_made(distance: float, angle: float) -> envs.Instance:
    """PointTSP map 1000000 with its first zone moved to ``distance`` from the start."""
    inst = envs.make_instance("PointTSP", 1_000_000)
    zones = inst.zones.copy()
    zones[0] = inst.robot_xy + distance * np.array([math.cos(angle), math.sin(angle)])
    return envs.Instance(task=inst.task, seed=None, robot_xy=inst.robot_xy, robot_yaw=inst.robot_yaw, zones=zones)


@pytest.mark.slow
@pytest.mark.parametrize("distance", [0.0005, 0.005, 0.19, 0.2, 0.201, 0.21, 0.25, 0.5, 1.0])
def test_hand_made_instances_near_the_start_never_beat_the_bound(distance):
    insts = [_hand_made(distance, angle) for angle in (0.0, 1.0, 2.5, 4.0)]
    driven = drive_plans(insts, [plan_instance(i) for i in insts])
    for inst, (value, _, actions) in zip(insts, driven, strict=True):
        bound, _ = upper_bound(inst)
        assert value <= bound + 1e-9
        # The same episode with the yaw spun at full rate throughout the first leg (the swing
        # that made the origin outrun the old envelope) still stays under the bound.
        spun = actions.copy()
        spun[:5, 1] = 1.0
        try:
            [(again, _)] = replay_actions([inst], [spun])
        except ValueError:  # the spin changed where the episode ends: then it is not a whole one
            continue
        assert again <= bound + 1e-9


def test_solve_names_the_measured_ingredients_and_their_margins():
    from combrl.evaluation.best_known import bound_ingredients

    line = bound_ingredients()
    assert "ACCEL 3.01 m/s² (2.0 % above the largest measured, 2.95)" in line
    assert "SPEED 1.515 m/s (1.0 % above the largest measured, 1.4995)" in line
