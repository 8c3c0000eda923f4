import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from combrl import envs
from combrl.envs import TaskEnv, TaskVectorEnv, make_instance
from combrl.envs.rules import nearest_wanted_zone
from combrl.envs.variants import variant_id
from combrl.planners.robot import steer  # importing planners.robot registers the plan-guided ids

VARIANT_IDS = [variant_id(task, variant) for task in envs.TASKS for variant in ("Ordered", "Goal")]


# The task ids and the plan-guided ids.
@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS.values()) + sorted(VARIANT_IDS))
def test_check_env_passes_without_warnings(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make(env_id)
        check_env(env.unwrapped, skip_render_check=True)
        env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS.values()))
def test_make_vec_uses_the_batched_env(env_id):
    env = gymnasium.make_vec(env_id, num_envs=3)
    assert isinstance(env.unwrapped, TaskVectorEnv)
    obs, info = env.reset(seed=5)
    assert obs in env.observation_space
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        assert reward.shape == terminated.shape == truncated.shape == (3,)
    env.close()
    single = gymnasium.make(env_id)
    assert single.spec.max_episode_steps == 2000
    single.close()


def test_physics_facts_of_the_point_robot():
    world = envs.PointWorld(1)
    assert world.model.body("robot").mass[0] == pytest.approx(0.0051888, rel=1e-4)
    state = world.initial_state([make_instance("PointTSP", 1)])
    for _ in range(500):  # 10 s of full thrust: 19 time constants
        state = world.step(state, np.array([[1.0, 0.0]]))
    assert np.linalg.norm(world.robot_velocity(state)[0]) == pytest.approx(1.5, abs=1e-3)
    for _ in range(200):
        state = world.step(state, np.array([[0.0, 1.0]]))
    assert world.robot_yaw_rate(state)[0] == pytest.approx(3.0, abs=0.02)


def test_integrator_option():
    euler = TaskEnv("PointTSP")
    implicit = TaskEnv("PointTSP", integrator="implicitfast")
    assert implicit.world.model.opt.integrator != euler.world.model.opt.integrator
    with pytest.raises(ValueError, match="unknown integrator"):
        TaskEnv("PointTSP", integrator="RK9")


def scripted_episode(env, instance):
    """The greedy policy through the env: the planners' steering law at the nearest wanted zone,
    holding inside a ColourMatch zone that still cools down. Returns rewards, infos, observations."""
    obs, _ = env.reset(seed=0, options={"instance": instance})
    rewards, infos, observations = [], [], [obs]
    done = False
    while not done:
        state, phys = env.task_state, env.physics_state[None]
        xy, yaw, velocity = env.world.robot_xy(phys), env.world.robot_yaw(phys), env.world.robot_velocity(phys)
        target = nearest_wanted_zone(state, xy)
        hold = state.cooldown[0, target] > 0 if state.cooldown is not None else None
        action = steer(xy, yaw, velocity, state.zones[0, target], hold)[0]
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        infos.append(info)
        observations.append(obs)
        done = terminated or truncated
    return rewards, infos, observations, terminated, truncated


def test_point_tsp_scripted_success_returns_15_plus_bonus_through_the_physics():
    env = TaskEnv("PointTSP")
    rewards, infos, _, terminated, _ = scripted_episode(env, 1_000_000)
    t = infos[-1]["t"]
    assert terminated and infos[-1]["is_success"] and infos[-1]["zones_visited"] == 15
    assert sum(rewards) == pytest.approx(15 + 0.01 * (2000 - t), abs=1e-9)
    for reward, info in zip(rewards, infos, strict=True):
        assert reward == info["reward_dense"] + info["reward_sparse"]


def test_colourmatch_scripted_dense_rewards_sum_to_initial_distance():
    env = TaskEnv("ColourMatch")
    inst = make_instance("ColourMatch", 1_000_000)
    rewards, infos, _, terminated, _ = scripted_episode(env, inst)
    assert terminated and infos[-1]["is_success"] and infos[-1]["hamming"] == 0
    assert sum(i["reward_dense"] for i in infos) == envs.rules.hamming_distance(inst.colours)


def test_observation_layout():
    env = TaskEnv("TimedTSP")
    inst = make_instance("TimedTSP", 42)
    obs, _ = env.reset(options={"instance": inst})
    agent = obs["agent"]
    assert agent.dtype == np.float32 and agent.shape == (8,)
    np.testing.assert_allclose(
        agent[:5], [1.0, *(inst.robot_xy / 3), np.cos(inst.robot_yaw), np.sin(inst.robot_yaw)], rtol=1e-6
    )
    np.testing.assert_allclose(obs["zones"][:, :2], inst.zones / 3, rtol=1e-6)
    np.testing.assert_allclose(obs["zones"][:, 3], inst.deadlines / 2000, rtol=1e-6)
    for _ in range(60):
        obs, *_ = env.step(np.array([1.0, 0.0]))
    # Full thrust along the heading: the world-frame velocity points (nearly) along the heading,
    # which drifts slowly as the off-centre arrow couples thrust into yaw; raw qvel would not.
    yaw = np.arctan2(obs["agent"][4], obs["agent"][3])
    vx, vy = obs["agent"][5:7]
    assert np.arctan2(vy, vx) == pytest.approx(yaw, abs=0.02)
    assert np.hypot(vx, vy) > 0.5
    assert obs["agent"][0] == pytest.approx(1 - 60 / 2000)


def random_actions(steps, b, seed=0):
    return np.random.default_rng(seed).uniform(-1.2, 1.2, size=(steps, b, 2))


@pytest.mark.parametrize("task", list(envs.TASKS))
@pytest.mark.parametrize("b", [1, 64])
def test_single_and_batched_envs_agree(task, b):
    seeds = [1_000_000 + i for i in range(b)]
    actions = random_actions(300, b)
    vec = TaskVectorEnv(task, b)
    vobs, _ = vec.reset(options={"instances": seeds})
    check = range(b) if b == 1 else [0, 17, 63]
    singles = {i: TaskEnv(task) for i in check}
    sobs = {i: singles[i].reset(options={"instance": seeds[i]})[0] for i in check}
    live = set(check)
    for step in range(300):
        for i in live:
            for key in ("agent", "zones"):
                assert np.array_equal(vobs[key][i], sobs[i][key]), (step, i, key)
        vobs, vrew, vterm, vtrunc, _ = vec.step(actions[step])
        for i in list(live):
            sobs[i], r, term, trunc, _ = singles[i].step(actions[step, i])
            assert r == vrew[i] and term == vterm[i] and trunc == vtrunc[i]
            if term or trunc:
                live.discard(i)  # the vector env moves on to a fresh random instance
    assert live or task == "TimedTSP"
    vec.close()


def test_threaded_and_unthreaded_batches_agree():
    actions = random_actions(200, 64)
    runs = []
    for threads in (0, 2):
        vec = TaskVectorEnv("PointTSP", 64, num_threads=threads)
        obs, _ = vec.reset(seed=3)
        trace = [obs["agent"]]
        for a in actions:
            trace.append(vec.step(a)[0]["agent"])
        runs.append(np.array(trace))
    assert np.array_equal(runs[0], runs[1])


def test_same_seed_same_trajectory():
    def trajectory(seed):
        env = gymnasium.make("combrl/ColourMatch-v0")
        obs, info = env.reset(seed=seed)
        out = [obs["agent"]]
        for a in random_actions(150, 1, seed=9)[:, 0]:
            out.append(env.step(a)[0]["agent"])
        return info["instance_seed"], np.array(out)

    seed_a, traj_a = trajectory(11)
    seed_b, traj_b = trajectory(11)
    seed_c, _ = trajectory(12)
    assert seed_a == seed_b and np.array_equal(traj_a, traj_b)
    assert seed_a != seed_c


def test_vector_seed_i_plays_what_single_env_seed_plus_i_plays():
    vec = TaskVectorEnv("PointTSP", 4)
    _, info = vec.reset(seed=100)
    for i in range(4):
        _, single_info = TaskEnv("PointTSP").reset(seed=100 + i)
        assert info["instance_seed"][i] == single_info["instance_seed"]


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset_modes(mode):
    vec = TaskVectorEnv("TimedTSP", 2, autoreset_mode=mode, instance_seeds=[5, 6, 7], n_zones=2)
    assert vec.metadata["autoreset_mode"] == mode
    inst = envs.Instance("TimedTSP", None, [0, 0], 0.0, [[2, 2], [-2, 2]], deadlines=[3, 500])
    vec.reset(seed=0, options={"instances": [inst, make_instance("TimedTSP", 5, n_zones=2)]})
    zero = np.zeros((2, 2))
    obs, rew, term, trunc, info = vec.step(zero)
    assert not term.any()
    obs, rew, term, trunc, info = vec.step(zero)
    obs, rew, term, trunc, info = vec.step(zero)  # env 0's deadline 3 passes at t = 3
    assert term.tolist() == [True, False]
    if mode == AutoresetMode.SAME_STEP:
        assert info["_final_obs"].tolist() == [True, False]
        assert info["final_obs"][0]["agent"][0] == pytest.approx(1 - 3 / 2000)
        assert info["final_info"]["t"][0] == 3
        assert obs["agent"][0, 0] == 1.0  # already reset
        assert info["instance_seed"][0] in (5, 6, 7)
    else:
        assert obs["agent"][0, 0] == pytest.approx(1 - 3 / 2000)  # the final obs itself
        obs, rew, term, trunc, info = vec.step(zero)
        assert rew[0] == 0.0 and not term[0] and obs["agent"][0, 0] == 1.0
        assert info["instance_seed"][0] in (5, 6, 7) and info["t"][0] == 0


def test_bad_actions_raise_clear_errors():
    vec = TaskVectorEnv("PointTSP", 4)
    vec.reset(seed=0)
    bad = np.zeros((4, 2))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="action for env 2 is not finite"):
        vec.step(bad)
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match="env 2"):
        vec.step(bad)
    with pytest.raises(ValueError, match=r"expected \(4, 2\)"):
        vec.step(np.zeros((3, 2)))
    single = TaskEnv("PointTSP")
    single.reset(seed=0)
    with pytest.raises(ValueError, match="env 0 is not finite"):
        single.step(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        single.step(np.zeros(3))
    with pytest.raises(ValueError, match="numeric"):
        single.step(np.array(["a", "b"]))


def test_out_of_range_actions_are_clipped():
    a, b = TaskEnv("PointTSP"), TaskEnv("PointTSP")
    oa, _ = a.reset(options={"instance": 3})
    ob, _ = b.reset(options={"instance": 3})
    for _ in range(50):
        oa, *_ = a.step(np.array([7.0, -3.0]))
        ob, *_ = b.step(np.array([1.0, -1.0]))
    assert np.array_equal(oa["agent"], ob["agent"])


def test_bad_configuration_and_misuse():
    with pytest.raises(ValueError, match="unknown task"):
        TaskEnv("Snake")
    with pytest.raises(ValueError, match="num_envs"):
        TaskVectorEnv("PointTSP", 0)
    env = TaskEnv("PointTSP")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="this env plays PointTSP"):
        env.reset(options={"instance": make_instance("ColourMatch", 1)})
    with pytest.raises(ValueError, match="cannot fit"):
        TaskEnv("PointTSP", n_zones=80).reset(seed=0)


def test_env_exposes_its_instance():
    env = TaskEnv("ColourMatch")
    inst = make_instance("ColourMatch", 77)
    env.reset(options={"instance": inst})
    assert env.instance == inst
    obs, _ = env.reset(options={"instance": 1_000_000})
    assert env.instance.seed == 1_000_000
