"""Planning the env instances: bounds are sound on every evaluation map, plans are executable."""

import numpy as np
import pytest

from combrl import envs
from combrl.planners import PlanError
from combrl.planners.robot.controller import ControllerParams, run_plans
from combrl.planners.robot.tasks import candidate_plans, plan_instance, straight_line_bound
from combrl.planners.robot.travel import LowerBoundModel, max_distance_from_rest, steps_from_rest


@pytest.mark.slow
@pytest.mark.parametrize("task", list(envs.TASKS))
def test_straight_line_bound_beats_every_scripted_return_on_the_eval_maps(task):
    instances = envs.evaluation_instances(task)
    plans = [plan_instance(inst) for inst in instances]
    results = run_plans(instances, plans)
    for inst, result in zip(instances, results, strict=True):
        bound, _ = straight_line_bound(inst)
        assert result.episode_return <= bound + 1e-9, inst.seed
    # and the controller is a real baseline, not a straw man
    assert np.mean([r.success for r in results]) > 0.5


def test_speed_envelope_is_above_what_full_thrust_achieves():
    world = envs.PointWorld(1)
    inst = envs.make_instance("PointTSP", 1)
    state = world.initial_state([inst])
    start = world.robot_xy(state)[0].copy()
    for step in range(1, 120):
        state = world.step(state, np.array([[1.0, 0.0]]))
        travelled = np.linalg.norm(world.robot_xy(state)[0] - start)
        assert travelled <= max_distance_from_rest(step)
    assert steps_from_rest(max_distance_from_rest(50.0)) == pytest.approx(50.0, abs=1e-6)


def test_lower_bound_matrix_shape_and_first_leg():
    inst = envs.make_instance("ColourMatch", 1_000_000)
    m = LowerBoundModel().matrix(inst)
    assert m.shape == (7, 7) and np.all(np.diag(m) == 0) and np.all(m[:, 0] == 0)
    assert np.all(m[1:, 1:][~np.eye(6, dtype=bool)] >= 1.0)


def test_plan_follower_records_entries_and_trajectories():
    inst = envs.make_instance("PointTSP", 1_000_000)
    result = run_plans([inst], [plan_instance(inst)], record_trajectories=True)[0]
    assert result.success and len(result.entries) == 15
    assert result.episode_return == pytest.approx(15 + 0.01 * (2000 - result.steps))
    assert result.trajectory.shape == (result.steps + 1, 2)


def test_controller_params_are_validated():
    with pytest.raises(ValueError, match="lookahead"):
        ControllerParams(lookahead=0.3)
    with pytest.raises(ValueError, match="turn_gain"):
        ControllerParams(turn_gain=0)
    with pytest.raises(ValueError, match="one plan per instance"):
        run_plans([envs.make_instance("PointTSP", 1)], [])
    with pytest.raises(PlanError):
        from combrl.planners import SolverOptions

        SolverOptions(time_limit_s=0)


@pytest.mark.parametrize("seed", [1_000_001, 1_000_097])
def test_timed_maps_the_calibrated_orders_fail_have_a_candidate_that_enters_every_zone(seed):
    # Every calibrated-model order ends early on these two maps; the straight-line model at
    # about the real pace (planners.robot.tasks.DEADLINE_SCALES) finds orders that keep the deadlines.
    inst = envs.make_instance("TimedTSP", seed)
    plans = candidate_plans(inst)
    results = run_plans([inst] * len(plans), plans)
    assert any(r.success for r in results)
    default = run_plans([inst], [plan_instance(inst)])[0]
    assert not default.success
