"""Retiming through the robot model: the model against MuJoCo and against its own step-by-step
recursion, and retimed episodes that really happen (re-played), score more and stay bounded."""

import numpy as np
import pytest
import torch

from combrl import envs
from combrl.planners.robot import OptimiserOptions, optimise_episodes, plan_instance, replay_actions, upper_bound
from combrl.planners.robot.trajectory import RefineOptions, RobotModel, refine_episode, refine_episodes


@pytest.fixture(scope="module")
def model():
    return RobotModel.from_mujoco()


def test_the_model_reads_the_robot_from_its_mjcf(model):
    # SPEC section 1's measured facts: terminal speed 1.500 m/s, time constant 0.52 s, 3.0 rad/s.
    assert model.terminal_speed == pytest.approx(1.5)
    assert model.tau == pytest.approx(0.52, abs=0.005)
    assert model.full_thrust == pytest.approx(0.05)
    assert model.yaw_rate == 3.0 and model.env_dt == pytest.approx(0.02)


def test_positions_equal_the_step_by_step_recursion(model):
    rng = np.random.default_rng(3)
    steps = 500
    thrust, heading = rng.uniform(-1, 1, steps), rng.uniform(-np.pi, np.pi, steps)
    duration = rng.uniform(0.005, 0.03, steps)
    fast = model.positions(*(torch.tensor(x) for x in (thrust, heading, duration)), torch.tensor([0.3, -0.2])).numpy()
    p, v = np.array([0.3, -0.2]), np.zeros(2)
    for k in range(steps):
        u = model.terminal_speed * thrust[k] * np.array([np.cos(heading[k]), np.sin(heading[k])])
        e = np.exp(-duration[k] / model.tau)
        p = p + model.tau * (1 - e) * v + (duration[k] - model.tau * (1 - e)) * u
        v = e * v + (1 - e) * u
        assert np.allclose(fast[k], p, atol=1e-9)


def test_given_its_headings_the_model_follows_mujoco(model):
    """Thrust and bang-bang yaw at random, 600 steps: the model, told the headings MuJoCo had,
    stays within 3 cm of MuJoCo's robot (what it leaves out: the arrow's off-centre mass)."""
    rng = np.random.default_rng(0)
    instance = envs.make_instance("PointTSP", 1_000_000)
    env = envs.TaskEnv("PointTSP")
    env.reset(seed=0, options={"instance": instance})
    steps = 600
    thrust = np.repeat(rng.uniform(-1, 1, steps // 10), 10)
    yaw = np.repeat(rng.choice([-1.0, 0.0, 1.0], steps // 20), 20)
    positions, headings = [], [instance.robot_yaw]
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(np.array([model.full_thrust * thrust[k], yaw[k]], dtype=np.float32))
        assert not (terminated or truncated)  # this map's zones are out of the way of these controls
        state = env.physics_state[None]
        positions.append(env.world.robot_xy(state)[0])
        headings.append(env.world.robot_yaw(state)[0])
    headings = np.array(headings)
    mid = torch.tensor(0.5 * (headings[1:] + headings[:-1]))
    predicted = model.positions(
        torch.tensor(thrust),
        mid,
        torch.full((steps,), model.env_dt, dtype=torch.float64),
        torch.tensor(instance.robot_xy),
    ).numpy()
    error = np.linalg.norm(predicted - np.array(positions), axis=1)
    assert error.max() < 0.03
    # The servo overshoots 3.0 rad/s by about 0.5 % at a command reversal (measured 3.015); the
    # model is a guide, not a bound (what counts is the return the env gives).
    assert np.abs(np.diff(headings)).max() <= model.yaw_rate * model.env_dt * 1.01


@pytest.fixture(scope="module")
def scripted_pointtsp():
    """The scripted controller's episode of one map, with its actions (the optimiser at budget 1
    returns exactly that episode)."""
    instance = envs.make_instance("PointTSP", 1_000_002)
    [episode] = optimise_episodes([instance], [plan_instance(instance)], OptimiserOptions(budget=1, samples=2))
    return instance, episode


@pytest.mark.slow  # the fast suite retimes end to end in tests/test_cli.py
def test_a_retimed_episode_is_faster_replays_and_stays_bounded(scripted_pointtsp):
    instance, scripted = scripted_pointtsp
    # Fewer steps than the defaults, to keep the suite quick (combrl refine's test runs those).
    quick = RefineOptions(uniform_steps=(0.03,), leg_steps=(0.06,), rounds=3)
    [refined] = refine_episodes([instance], [scripted.actions], quick)
    assert refined.incumbent_return == scripted.episode_return
    assert refined.improved and refined.success
    assert refined.episode_return > scripted.episode_return + 0.3  # measured: 25.12 -> 25.68 (26.11 with the defaults)
    assert len(refined.actions) < len(scripted.actions)
    assert refined.episode_return <= upper_bound(instance)[0]
    assert replay_actions([instance], [refined.actions]) == [(refined.episode_return, True)]
    assert sorted(refined.order) == list(range(15))


def test_an_episode_with_nothing_to_retime_comes_back_unchanged():
    instance = envs.make_instance("PointTSP", 1_000_000)
    idle = np.zeros((envs.HORIZON, 2), dtype=np.float32)  # enters no zone: truncated at the horizon
    episode = refine_episode(instance, idle)
    assert not episode.improved and episode.order == ()
    assert episode.episode_return == 0.0 and np.array_equal(episode.actions, idle)


def test_colourmatch_and_bad_options_are_refused():
    with pytest.raises(ValueError, match="cooldowns"):
        refine_episode(envs.make_instance("ColourMatch", 1_000_000), np.zeros((10, 2), dtype=np.float32))
    with pytest.raises(ValueError, match="margin"):
        RefineOptions(margin=0.2)
    with pytest.raises(ValueError, match="rounds"):
        RefineOptions(rounds=0)
    with pytest.raises(ValueError, match="leg_steps"):
        RefineOptions(leg_steps=(1.5,))
