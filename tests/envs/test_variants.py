"""The plan-guided variants (SPEC section 5): ordered plans, zone goals, the shaped reward."""

import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from combrl import envs
from combrl.envs import TaskVectorEnv, make_instance
from combrl.envs.variants import GoalEnv, GoalVectorEnv, OrderedEnv, OrderedVectorEnv, variant_id
from combrl.planners.robot import steer, zone_order  # importing planners.robot registers the plan-guided ids

VARIANT_IDS = [variant_id(task, variant) for task in envs.TASKS for variant in ("Ordered", "Goal")]


def robot_xy(env):
    """[2] robot position of a single env, read from its physics state."""
    return env.world.robot_xy(env.physics_state[None])[0]


def action_toward(env, zone):
    physics = env.physics_state[None]
    aim = env.task_state.zones[0, zone][None]
    world = env.world
    return steer(world.robot_xy(physics), world.robot_yaw(physics), world.robot_velocity(physics), aim)[0]


def drive_until_entry(env, zone, limit=600):
    """Steer a single env at ``zone`` until some zone changes state; returns that step's result."""
    for _ in range(limit):
        result = env.step(action_toward(env, zone))
        if result[4]["entered"] >= 0:
            return result
    raise AssertionError(f"zone {zone} not reached in {limit} steps")


def plan_feature(plan, n):
    """The expected 0.5^k feature of a remaining plan (first occurrences), built by hand."""
    expected = np.zeros(n, dtype=np.float32)
    for k, zone in enumerate(plan):
        if zone not in plan[:k]:
            expected[zone] = 0.5**k
    return expected


@pytest.mark.parametrize("env_id", VARIANT_IDS)
def test_make_and_make_vec_build_the_variants(env_id):
    expected = OrderedVectorEnv if "Ordered" in env_id else GoalVectorEnv
    env = gymnasium.make_vec(env_id, num_envs=3)
    assert type(env.unwrapped) is expected
    obs, info = env.reset(seed=5)
    assert obs in env.observation_space
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        assert reward.shape == terminated.shape == truncated.shape == info["task_reward"].shape == (3,)
    env.close()
    single = gymnasium.make(env_id)
    assert single.spec.max_episode_steps == 2000
    assert type(single.unwrapped) is (OrderedEnv if "Ordered" in env_id else GoalEnv)
    single.close()


def test_ordered_feature_is_the_remaining_plan_of_the_default_planner():
    from combrl.planners.robot.tasks import plan_instance

    inst = make_instance("PointTSP", 1_000_000)
    plan = list(plan_instance(inst).zone_order)
    env = OrderedEnv("PointTSP", planner=zone_order)
    obs, info = env.reset(options={"instance": inst})
    assert obs["zones"].shape == (15, 4)
    np.testing.assert_array_equal(obs["zones"][:, 3], plan_feature(plan, 15))
    assert obs["zones"][plan[0], 3] == 1.0 and obs["zones"][plan[2], 3] == 0.25
    assert info["target"] == env.target == plan[0]
    for _ in range(2):
        obs, _, _, _, info = drive_until_entry(env, env.target)
        plan.remove(info["entered"])
        np.testing.assert_array_equal(obs["zones"][:, 3], plan_feature(plan, 15))
        assert env.plan == tuple(plan) and info["target"] == plan[0]
    # The base features are untouched: the zone just entered reads visited.
    assert obs["zones"][info["entered"], 2] == 1.0


def nearest_zones(inst):
    return list(np.argsort(np.linalg.norm(inst.zones - inst.robot_xy, axis=1)))


def test_entering_a_zone_off_plan_removes_it_and_keeps_the_target():
    inst = make_instance("PointTSP", 7)
    near, far, farther = nearest_zones(inst)[:3]
    planned = [far, near, farther]
    env = OrderedEnv("PointTSP", planner=lambda instance: planned)
    obs, _ = env.reset(options={"instance": inst})
    np.testing.assert_array_equal(obs["zones"][:, 3], plan_feature(planned, 15))
    assert obs["zones"][[far, near, farther], 3].tolist() == [1.0, 0.5, 0.25]
    obs, _, _, _, info = drive_until_entry(env, near)  # not the target
    assert info["entered"] == near
    assert env.target == far and env.plan == (far, farther)
    np.testing.assert_array_equal(obs["zones"][:, 3], plan_feature([far, farther], 15))


def test_colourmatch_plan_with_repeated_zones_uses_first_occurrences():
    inst = make_instance("ColourMatch", 3)
    a, b, c = nearest_zones(inst)[:3]
    planned = [a, b, a, c]
    env = OrderedEnv("ColourMatch", planner=lambda instance: planned)
    obs, _ = env.reset(options={"instance": inst})
    assert obs["zones"].shape == (6, 7)
    assert obs["zones"][[a, b, c], 6].tolist() == [1.0, 0.5, 0.125]
    assert np.count_nonzero(obs["zones"][:, 6]) == 3
    obs, _, _, _, info = drive_until_entry(env, a)
    assert info["entered"] == a
    assert env.plan == (b, a, c)
    assert obs["zones"][[b, a, c], 6].tolist() == [1.0, 0.5, 0.25]


def test_shaped_reward_is_the_decrease_of_the_distance_to_the_target():
    env = OrderedEnv("PointTSP", reward="shaped", planner=zone_order)
    env.reset(options={"instance": 1_000_003})
    reached, moved_closer = 0, 0
    while reached < 3:
        target = env.target
        centre = env.task_state.zones[0, target]
        before = np.linalg.norm(centre - robot_xy(env))
        _, reward, terminated, _, info = env.step(action_toward(env, target))
        after = np.linalg.norm(centre - robot_xy(env))
        assert reward == info["shaped_reward"]
        assert info["task_reward"] == info["reward_dense"] + info["reward_sparse"]
        if info["entered"] == target:
            assert reward == 0.0 and info["task_reward"] == 1.0
            reached += 1
        else:
            assert reward == pytest.approx(before - after, abs=1e-12)
            moved_closer += reward > 0
        assert not terminated
    assert moved_closer > 50


def test_colourmatch_shaped_reward_costs_one_for_a_change_off_goal():
    inst = make_instance("ColourMatch", 11)
    near, far = nearest_zones(inst)[:2]
    env = GoalEnv("ColourMatch", auto_goals=False)
    env.reset(options={"instance": inst})
    env.set_goal(far)
    goal_centre = env.task_state.zones[0, far]
    for _ in range(600):
        before = np.linalg.norm(goal_centre - robot_xy(env))
        _, reward, _, _, info = env.step(action_toward(env, near))
        after = np.linalg.norm(goal_centre - robot_xy(env))
        penalty = 1.0 if info["entered"] >= 0 else 0.0
        assert reward == pytest.approx(before - after - penalty, abs=1e-12)
        if penalty:
            break
    assert info["entered"] == near and env.goal == far and not info["needs_goal"]


def variant_targets(env):
    return env.targets if isinstance(env, OrderedVectorEnv) else env.goals


@pytest.mark.parametrize(
    "variant, task, mode",
    [
        (OrderedVectorEnv, "PointTSP", AutoresetMode.NEXT_STEP),
        (GoalVectorEnv, "PointTSP", AutoresetMode.SAME_STEP),
        (GoalVectorEnv, "ColourMatch", AutoresetMode.NEXT_STEP),
        (OrderedVectorEnv, "TimedTSP", AutoresetMode.SAME_STEP),
        (GoalVectorEnv, "TimedTSP", AutoresetMode.NEXT_STEP),
    ],
)
def test_task_reward_equals_the_base_envs_reward_through_autoresets(variant, task, mode):
    # Few zones and a short time limit, so that episodes end both ways (and autoreset) in the test.
    kwargs = dict(n_zones=2, autoreset_mode=mode, instance_seeds=range(1, 30), max_episode_steps=200)
    base = TaskVectorEnv(task, 3, **kwargs)
    guided = variant(task, 3, reward="shaped", planner=zone_order, **kwargs)
    base_obs, _ = base.reset(seed=2)
    obs, _ = guided.reset(seed=2)
    rows = np.arange(3)
    ended = cut = scored = 0
    for _ in range(500):
        for key in ("agent", "zones"):
            np.testing.assert_array_equal(obs[key][..., : base_obs[key].shape[-1]], base_obs[key])
        physics = guided.physics_state
        aim = guided.task_state.zones[rows, np.maximum(variant_targets(guided), 0)]
        actions = steer(
            guided.world.robot_xy(physics), guided.world.robot_yaw(physics), guided.world.robot_velocity(physics), aim
        )
        base_obs, base_reward, base_term, base_trunc, base_info = base.step(actions)
        obs, reward, term, trunc, info = guided.step(actions)
        np.testing.assert_array_equal(info["task_reward"], base_reward)
        np.testing.assert_array_equal(reward, info["shaped_reward"])
        if mode == AutoresetMode.NEXT_STEP:
            fresh = info["t"] == 0  # started afresh this step: the action was ignored
            assert not reward[fresh].any() and not info["task_reward"][fresh].any()
        assert term.tolist() == base_term.tolist() and trunc.tolist() == base_trunc.tolist()
        if mode == AutoresetMode.SAME_STEP and "final_info" in base_info:
            done = base_info["_final_info"]
            np.testing.assert_array_equal(info["final_info"]["task_reward"][done], base_reward[done])
        ended += int(term.sum())
        cut += int(trunc.sum())
        scored += int((base_reward > 0).sum())
    assert ended >= 2 and cut >= 1 and scored >= 6


def test_goal_observation_and_mask_follow_the_episode():
    env = GoalVectorEnv("PointTSP", 2, planner=lambda inst: range(inst.n_zones - 1, -1, -1))
    obs, info = env.reset(options={"instances": [1_000_010, 1_000_011]})
    assert env.goals.tolist() == info["goal"].tolist() == [14, 14]
    rows = np.arange(2)
    visits = 0
    for _ in range(400):
        state = env.task_state
        np.testing.assert_array_equal(obs["goal_mask"], (~state.visited).astype(np.int8))
        assert obs["goal_mask"].dtype == np.int8
        np.testing.assert_allclose(obs["goal"], state.zones[rows, env.goals] / 3, rtol=1e-6)
        physics = env.physics_state
        aim = state.zones[rows, env.goals]
        obs, _, _, _, info = env.step(
            steer(env.world.robot_xy(physics), env.world.robot_yaw(physics), env.world.robot_velocity(physics), aim)
        )
        visits += int((info["entered"] >= 0).sum())
    assert visits >= 4
    assert not env.task_state.visited.all(axis=1).any()
    colour = GoalVectorEnv("ColourMatch", 2, auto_goals=False)
    obs, _ = colour.reset(seed=0)
    assert obs["goal_mask"].tolist() == [[1] * 6] * 2
    assert obs["goal"].tolist() == [[0.0, 0.0]] * 2  # no goal yet


def test_goals_set_from_outside_and_invalid_goals_name_the_env():
    env = GoalVectorEnv("PointTSP", 3, auto_goals=False)
    obs, info = env.reset(seed=1)
    assert info["needs_goal"].tolist() == [True] * 3
    with pytest.raises(ValueError, match="env 0 has no goal"):
        env.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="env 1 is out of range"):
        env.set_goals([0, 15, 2])
    with pytest.raises(ValueError, match="env 2 is out of range"):
        env.set_goals([0, 1, -1])
    with pytest.raises(ValueError, match="integer"):
        env.set_goals([0.0, 1.0, 2.0])
    assert env.goals.tolist() == [-1, -1, -1]  # a failed call changes nothing
    offsets = env.task_state.zones - env.world.robot_xy(env.physics_state)[:, None]
    nearest = np.linalg.norm(offsets, axis=2).argmin(axis=1).tolist()
    obs = env.set_goals(nearest)
    np.testing.assert_allclose(obs["goal"], env.task_state.zones[np.arange(3), nearest] / 3, rtol=1e-6)
    rows = np.arange(3)
    for _ in range(400):
        physics = env.physics_state
        aim = env.task_state.zones[rows, np.maximum(env.goals, 0)]
        actions = steer(
            env.world.robot_xy(physics), env.world.robot_yaw(physics), env.world.robot_velocity(physics), aim
        )
        actions[env.goals < 0] = 0.0  # waiting for a goal
        _, reward, _, _, info = env.step(actions)
        if info["needs_goal"].any():
            break
    first = int(np.flatnonzero(info["needs_goal"])[0])
    assert info["entered"][first] == nearest[first] and info["goal"][first] == -1
    assert reward[first] == 0.0 and info["task_reward"][first] == 1.0
    with pytest.raises(ValueError, match=f"env {first} has no goal"):
        env.step(np.zeros((3, 2)))
    visited_goal = np.array(nearest)
    with pytest.raises(ValueError, match=f"env {first} is not a valid goal"):
        env.set_goals(visited_goal)
    # Only the env that needs one gets a new goal; the others keep theirs.
    fresh = np.array(nearest)
    fresh[first] = (nearest[first] + 1) % 15
    before = env.goals
    env.set_goals(fresh, mask=info["needs_goal"])
    assert env.goals[first] == fresh[first]
    assert np.delete(env.goals, first).tolist() == np.delete(before, first).tolist()
    env.step(np.zeros((3, 2)))
    single = GoalEnv("TimedTSP", auto_goals=False)
    single.reset(seed=3)
    with pytest.raises(ValueError, match="env 0 is out of range"):
        single.set_goal(99)
    with pytest.raises(ValueError, match="env 0 has no goal"):
        single.step(np.zeros(2))


def test_a_finished_episode_needs_no_goal():
    env = GoalEnv("PointTSP", n_zones=1, auto_goals=False)
    _, info = env.reset(seed=4)
    assert info["needs_goal"]
    env.set_goal(0)
    _, reward, terminated, _, info = drive_until_entry(env, 0)
    assert terminated and info["is_success"] and info["task_reward"] > 1.0 and reward == 0.0
    assert env.goal == -1 and not info["needs_goal"]


def test_auto_goals_take_the_plan_and_a_new_goal_resets_the_distance():
    inst = make_instance("PointTSP", 1_000_020)
    near, second, third = nearest_zones(inst)[:3]
    env = GoalEnv("PointTSP", planner=lambda instance: [near, second, third])
    _, info = env.reset(options={"instance": inst})
    assert env.goal == info["goal"] == near and not info["needs_goal"]
    _, reward, _, _, info = drive_until_entry(env, near)
    assert info["entered"] == near and reward == 0.0
    assert env.goal == second and not info["needs_goal"]
    for _ in range(20):
        env.step(action_toward(env, second))
    # A goal set from outside overrides the plan: the reward measures progress toward it from
    # where the robot is when it is set, not from where the previous goal left the robot.
    env.set_goal(third)
    centre = env.task_state.zones[0, third]
    before = np.linalg.norm(centre - robot_xy(env))
    _, reward, _, _, _ = env.step(action_toward(env, third))
    assert reward == pytest.approx(before - np.linalg.norm(centre - robot_xy(env)), abs=1e-12)


def test_bad_arguments_and_planners_raise():
    with pytest.raises(ValueError, match="reward must be one of"):
        OrderedEnv("PointTSP", reward="sparse", planner=zone_order)
    with pytest.raises(ValueError, match="reward must be one of"):
        GoalVectorEnv("PointTSP", 2, reward="dense", planner=zone_order)
    with pytest.raises(ValueError, match="zone 15"):
        OrderedEnv("PointTSP", planner=lambda inst: [0, 15]).reset(seed=0)
    with pytest.raises(ValueError, match="repeated"):
        OrderedVectorEnv("TimedTSP", 2, planner=lambda inst: [1, 1]).reset(seed=0)
    with pytest.raises(ValueError, match="zone indices"):
        GoalEnv("PointTSP", planner=lambda inst: [0.5]).reset(seed=0)
    with pytest.raises(ValueError, match="unknown variant"):
        variant_id("PointTSP", "Options")


def test_envs_imports_nothing_above_it_and_leaves_the_environment_alone():
    # The layering is envs <- planners <- rl <- evaluation: building every id that `import envs`
    # registers must load none of the layers above, and importing must not touch os.environ.
    code = (
        "import os, sys; before = dict(os.environ); import combrl.envs.variants, gymnasium; from combrl import envs; "
        "assert dict(os.environ) == before, 'import combrl.envs changed os.environ'; "
        "ids = [i for i in gymnasium.registry if i.startswith('combrl/')]; "
        "assert len(ids) == 3, ids; [gymnasium.make(i).reset(seed=0) for i in ids]; "
        "envs.variants.OrderedEnv('PointTSP', planner=lambda i: [0]).reset(seed=0); "
        "above = [m for m in sys.modules if m.split('.')[:2] in "
        "(['combrl', 'planners'], ['combrl', 'rl'], ['combrl', 'evaluation'])]; "
        "assert not above, above"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("cls", [OrderedEnv, GoalEnv])
def test_a_guided_env_without_a_planner_says_how_to_get_one(cls):
    with pytest.raises(ValueError, match="needs a planner: pass planner="):
        cls("PointTSP")
    GoalEnv("PointTSP", auto_goals=False).close()  # goals from outside: no planner needed
