"""The trajectory optimiser: never worse than the scripted episode, every episode re-plays
bit for bit, bounded by the certified upper bound, and deterministic per map."""

import numpy as np
import pytest

from combrl import envs
from combrl.envs import TaskVectorEnv
from combrl.planners.robot import (
    OptimiserOptions,
    candidate_plans,
    optimise_episodes,
    plan_instance,
    replay_actions,
    run_plans,
    upper_bound,
)
from combrl.planners.robot.optimise import decode_actions, encode_actions

SMALL = OptimiserOptions(budget=8_000, samples=8)


@pytest.fixture(scope="module")
def pointtsp():
    instances = [envs.make_instance("PointTSP", s) for s in (1_000_000, 1_000_001)]
    return instances, [plan_instance(i) for i in instances]


@pytest.fixture(scope="module")
def optimised(pointtsp):
    instances, plans = pointtsp
    return optimise_episodes(instances, plans, SMALL)


def test_actions_survive_their_text_encoding_exactly():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(777, 2)).astype(np.float32)
    assert np.array_equal(decode_actions(encode_actions(actions)), actions)
    with pytest.raises(ValueError, match=r"\[T, 2\]"):
        encode_actions(np.zeros(4, dtype=np.float32))


def test_bad_options_are_refused_with_the_field_named():
    for field, value in [("budget", 0), ("samples", 1), ("window", 0), ("variants", 0), ("budget", 1.5), ("seed", -1)]:
        with pytest.raises(ValueError, match=field):
            OptimiserOptions(**{field: value})
    for noise in [(0.3, -1.0), 0.3, (0.3,), ("a", "b")]:
        with pytest.raises(ValueError, match="noise"):
            OptimiserOptions(noise=noise)
    with pytest.raises(ValueError, match="plans"):
        OptimiserOptions(plans="all")


def test_the_search_never_loses_to_the_scripted_episode_and_spends_its_budget(optimised):
    # Both maps gain within this small budget (seeded, so always the same episodes).
    assert all(e.episode_return > e.scripted_return and e.improvements >= 1 for e in optimised)
    for episode in optimised:
        assert episode.episode_return >= episode.scripted_return
        # Each map stops at the first window after its budget is spent: at most one window's
        # samples (each at most a whole episode) past it.
        assert SMALL.budget <= episode.env_steps <= SMALL.budget + SMALL.samples * envs.HORIZON
        assert episode.actions.dtype == np.float32 and episode.actions.shape == (episode.steps, 2)


def test_every_optimised_episode_replays_to_its_return_and_stays_under_the_bound(pointtsp, optimised):
    instances, _ = pointtsp
    replayed = replay_actions(instances, [e.actions for e in optimised])
    for inst, episode, (value, success) in zip(instances, optimised, replayed, strict=True):
        assert value == episode.episode_return and success == episode.success
        assert value <= upper_bound(inst)[0]


def test_a_changed_action_is_caught_by_the_replay(pointtsp, optimised):
    instances, _ = pointtsp
    tampered = optimised[0].actions.copy()
    tampered[100:400] = 0.0  # the robot coasts for 300 steps: it cannot finish as fast
    with pytest.raises(ValueError, match="had not ended after them"):
        replay_actions(instances[:1], [tampered])
    # Padded to the horizon with its controller gone, the episode scores less than recorded.
    padded = np.concatenate([tampered, np.zeros((envs.HORIZON - len(tampered), 2), np.float32)])
    [(value, success)] = replay_actions(instances[:1], [padded])
    assert value < optimised[0].episode_return and not success


def test_a_maps_result_does_not_depend_on_the_maps_beside_it(pointtsp, optimised):
    instances, plans = pointtsp
    [alone] = optimise_episodes(instances[1:], plans[1:], SMALL)
    assert np.array_equal(alone.actions, optimised[1].actions)
    assert alone.episode_return == optimised[1].episode_return


def test_the_scripted_start_matches_the_scripted_controller_up_to_float32_actions(pointtsp):
    # With no budget beyond the first episode the optimiser returns the scripted episode, whose
    # actions were rounded to float32: the same zones in the same order as run_plans drives.
    instances, plans = pointtsp
    [episode] = optimise_episodes(instances[:1], plans[:1], OptimiserOptions(budget=1, samples=2))
    [scripted] = run_plans(instances[:1], plans[:1])
    assert episode.improvements == 0 and episode.success and scripted.success
    assert abs(episode.episode_return - scripted.episode_return) <= 0.05


@pytest.mark.slow
def test_timedtsp_a_map_the_default_plan_loses_is_won_from_a_candidate_plan():
    # Map 1000036: the default plan predicts that only 8 zones beat their deadlines, and the
    # scripted controller ends there (return 8); a plan under a faster model enters all 15.
    inst = envs.make_instance("TimedTSP", 1_000_036)
    plans = candidate_plans(inst)
    assert plans[0].order == plan_instance(inst).order
    assert len({p.order for p in plans}) == len(plans) >= 2
    assert run_plans([inst], plans[:1])[0].episode_return < 15
    [episode] = optimise_episodes([inst], [plans], OptimiserOptions(budget=2_000, samples=2))
    assert episode.success and episode.episode_return > 15
    assert episode.episode_return <= upper_bound(inst)[0]


def test_colourmatch_episodes_optimise_and_replay():
    instances = [envs.make_instance("ColourMatch", s) for s in (1_000_000, 1_000_003)]
    plans = [plan_instance(i) for i in instances]
    result = optimise_episodes(instances, plans, OptimiserOptions(budget=3_000, samples=3, variants=2))
    replayed = replay_actions(instances, [e.actions for e in result])
    assert [r[0] for r in replayed] == [e.episode_return for e in result]
    assert all(e.episode_return >= e.scripted_return for e in result)


def test_a_snapshot_of_rows_continues_each_row_exactly():
    env = TaskVectorEnv("ColourMatch", 3)
    env.reset(seed=0, options={"instances": [1_000_000, 1_000_001, 1_000_002]})
    rng = np.random.default_rng(1)
    for _ in range(60):
        env.step(rng.uniform(-1, 1, size=(3, 2)))
    copies = TaskVectorEnv("ColourMatch", 4)
    copies.restore(env.snapshot([2, 0, 2, 1]))
    actions = rng.uniform(-1, 1, size=(200, 3, 2))
    for a in actions:
        _, reward, *_ = env.step(a)
        _, copied_reward, *_ = copies.step(a[[2, 0, 2, 1]])
        assert np.array_equal(copied_reward, reward[[2, 0, 2, 1]])
    assert np.array_equal(copies.physics_state, env.physics_state[[2, 0, 2, 1]])
    assert np.array_equal(copies.task_state.colours, env.task_state.colours[[2, 0, 2, 1]])


@pytest.mark.slow
@pytest.mark.parametrize("task", list(envs.TASKS))
def test_a_large_budget_never_beats_the_certified_bound(task):
    instances = [envs.make_instance(task, s) for s in (1_000_002, 1_000_050, 1_000_099)]
    plans = [candidate_plans(inst) for inst in instances]
    for inst, episode in zip(
        instances, optimise_episodes(instances, plans, OptimiserOptions(budget=200_000)), strict=True
    ):
        assert episode.episode_return <= upper_bound(inst)[0]
        assert episode.episode_return >= episode.scripted_return


def test_a_replay_must_hold_the_whole_episode_and_nothing_after(pointtsp, optimised):
    instances, _ = pointtsp
    actions = optimised[0].actions
    with pytest.raises(ValueError, match="had not ended after them"):
        replay_actions(instances[:1], [actions[:-1]])
    with pytest.raises(ValueError, match=f"ended after {len(actions)}"):
        replay_actions(instances[:1], [np.concatenate([actions, np.zeros((5, 2), np.float32)])])


def test_a_search_whose_episode_does_not_replay_raises(pointtsp, monkeypatch):
    import combrl.planners.robot.optimise as optimise

    instances, plans = pointtsp
    real = optimise.replay_actions
    monkeypatch.setattr(optimise, "replay_actions", lambda i, a: [(r + 0.01, s) for r, s in real(i, a)])
    with pytest.raises(optimise.ReplayMismatch, match="re-played to"):
        optimise_episodes(instances[:1], plans[:1], OptimiserOptions(budget=1, samples=2))


def test_a_snapshot_refuses_rows_that_are_not_row_indices():
    env = TaskVectorEnv("PointTSP", 3)
    env.reset(seed=0)
    for rows, message in [([True, False, True], "row indices"), ([0.0, 1.0], "row indices"), ([0, 3], r"\[0, 3\)")]:
        with pytest.raises(ValueError, match=message):
            env.snapshot(rows)
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        env.snapshot([-1])
