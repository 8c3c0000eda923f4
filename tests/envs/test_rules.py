"""The pure rules on scripted trajectories: the robot is placed by hand, the answers by hand."""

import itertools

import numpy as np
import pytest

from combrl.envs import Instance, rules

FAR = np.array([[2.9, 2.9]])  # a point in no zone


def tsp_instance(task="PointTSP", n=3, deadlines=None):
    zones = [[-2.0 + 1.2 * i, 0.0] for i in range(n)]
    return Instance(task, None, [0.0, -2.0], 0.0, zones, deadlines=deadlines)


def run(state, positions):
    """Step the rules along a list of [2] positions; collect the outcomes."""
    outcomes = []
    for xy in positions:
        state, out = rules.step(state, np.asarray(xy, dtype=float)[None])
        outcomes.append(out)
    return state, outcomes


def test_point_tsp_success_return_is_15_plus_time_bonus():
    inst = Instance("PointTSP", None, [0, -2.5], 0.0, [[-2.4 + 0.34 * i, 0.0] for i in range(15)])
    state = rules.initial_state([inst])
    # Enter zone i at step 100 + 37 i; every other step is spent far away.
    enter_at = {100 + 37 * i: i for i in range(15)}
    last = max(enter_at)
    path = [inst.zones[enter_at[t]] if t in enter_at else FAR[0] for t in range(1, last + 1)]
    state, outs = run(state, path)
    total = sum(float(o.reward[0]) for o in outs)
    assert total == pytest.approx(15 + 0.01 * (2000 - last), abs=1e-12)
    assert outs[-1].terminated[0] and outs[-1].is_success[0] and not outs[-1].truncated[0]
    assert outs[-1].reward_sparse[0] == pytest.approx(0.01 * (2000 - last))
    assert not any(o.terminated[0] for o in outs[:-1])
    for o in outs:  # the reward's terms add up
        assert o.reward[0] == o.reward_dense[0] + o.reward_sparse[0]


def test_zone_entry_boundary_and_one_zone_per_step():
    inst = Instance("PointTSP", None, [0, -2.5], 0.0, [[0.0, 0.0], [0.3, 0.0]])
    state = rules.initial_state([inst])
    _, out = rules.step(state, np.array([[0.0, 0.2]]))  # exactly on the edge: entered
    assert out.entered[0] == 0
    _, out = rules.step(state, np.array([[0.0, 0.2001]]))
    assert out.entered[0] == -1
    # Inside both zones: only the lower index changes this step, the other the next step.
    state, outs = run(state, [[0.15, 0.0], [0.15, 0.0], [0.15, 0.0]])
    assert [int(o.entered[0]) for o in outs] == [0, 1, -1]
    assert [float(o.reward_dense[0]) for o in outs] == [1.0, 1.0, 0.0]


def test_revisiting_a_zone_gives_nothing():
    inst = tsp_instance()
    state, outs = run(rules.initial_state([inst]), [inst.zones[0]] * 5)
    assert [float(o.reward[0]) for o in outs] == [1.0, 0, 0, 0, 0]
    assert outs[-1].progress[0] == 1


def test_truncation_at_the_horizon_not_termination():
    inst = tsp_instance()
    state, outs = run(rules.initial_state([inst]), [FAR[0]] * 2000)
    assert not any(o.truncated[0] for o in outs[:-1])
    assert outs[-1].truncated[0] and not outs[-1].terminated[0]
    assert state.t[0] == 2000


def test_timed_tsp_ends_on_the_step_the_earliest_unvisited_deadline_passes():
    inst = tsp_instance("TimedTSP", n=3, deadlines=[50, 30, 500])
    state = rules.initial_state([inst])
    # Visit zone 1 (deadline 30) at step 29; zone 0's deadline 50 then ends the episode at t = 50.
    path = [FAR[0]] * 28 + [inst.zones[1]] + [FAR[0]] * 40
    state, outs = run(state, path)
    ends = [t + 1 for t, o in enumerate(outs) if o.terminated[0]]
    assert ends[0] == 50
    assert not outs[48].terminated[0]
    assert outs[49].reward[0] == 0.0 and not outs[49].is_success[0]


def test_timed_tsp_entering_on_the_deadline_step_counts():
    inst = tsp_instance("TimedTSP", n=2, deadlines=[10, 1000])
    state, outs = run(rules.initial_state([inst]), [FAR[0]] * 9 + [inst.zones[0]])
    assert outs[-1].reward_dense[0] == 1.0 and not outs[-1].terminated[0]
    _, outs = run(rules.initial_state([inst]), [FAR[0]] * 10)
    assert outs[-1].terminated[0] and not any(o.terminated[0] for o in outs[:-1])


def test_timed_tsp_tau_feature():
    inst = tsp_instance("TimedTSP", n=2, deadlines=[100, 1000])
    state, _ = run(rules.initial_state([inst]), [inst.zones[0]] + [FAR[0]] * 9)
    zones = rules.zone_observation(state)
    assert zones[0, 0, 3] == 1.0  # visited
    assert zones[0, 1, 3] == pytest.approx((1000 - 10) / 2000)
    assert zones[0, :, 2].tolist() == [1.0, 0.0]


def test_hamming_distance_against_brute_force():
    for colours in itertools.product(range(3), repeat=4):
        expected = min(sum((t - c) % 3 for c in colours) for t in range(3))
        assert rules.hamming_distance(np.array(colours)) == expected
    batch = np.array([[0, 0, 0], [0, 1, 2], [2, 2, 0]])
    assert rules.hamming_distance(batch).tolist() == [0, 3, 2]  # [2,2,0]: to 2 costs 2, to 0 costs 2


def colour_instance(colours):
    zones = [[-2.0 + 1.2 * i, 1.0] for i in range(len(colours))]
    return Instance("ColourMatch", None, [0, -2], 0.0, zones, colours=colours)


def test_colour_cycle_cooldown_and_dense_rewards_sum_to_initial_distance():
    # [0, 2, 2]: all red costs 2 (zone 0 twice), all blue costs 2 (zones 1 and 2 once): H(s0) = 2.
    inst = colour_instance([0, 2, 2])
    assert rules.hamming_distance(inst.colours) == 2
    state = rules.initial_state([inst])
    # Stay in zone 0: it changes at steps 1 and 151 (0 -> 1 -> 2), which solves the map.
    state, outs = run(state, [inst.zones[0]] * 151)
    changes = [t + 1 for t, o in enumerate(outs) if o.entered[0] >= 0]
    assert changes == [1, 151]
    assert state.colours[0].tolist() == [2, 2, 2]
    # H: 2 -> 1 ([1, 2, 2]) -> 0 ([2, 2, 2]): rewards +1, +1, then success.
    assert [float(outs[t - 1].reward_dense[0]) for t in changes] == [1.0, 1.0]
    assert outs[-1].terminated[0] and outs[-1].is_success[0]
    assert outs[-1].reward_sparse[0] == pytest.approx(0.01 * (2000 - 151))
    assert sum(float(o.reward_dense[0]) for o in outs) == rules.hamming_distance(inst.colours)


def test_colour_cooldown_counts_down_and_blocks_reentry():
    inst = colour_instance([0, 1, 1, 1])
    state = rules.initial_state([inst])
    state, outs = run(state, [inst.zones[1]])
    assert state.cooldown[0, 1] == 150 and state.colours[0, 1] == 2
    # Leave and come back at once: the zone ignores the robot until its cooldown is over.
    state, outs = run(state, [FAR[0]] * 10 + [inst.zones[1]])
    assert outs[-1].entered[0] == -1 and state.cooldown[0, 1] == 150 - 11
    obs = rules.zone_observation(state)
    assert obs[0, 1, 5] == pytest.approx((150 - 11) / 150)
    assert obs[0, 1, 2:5].tolist() == [0.0, 0.0, 1.0]  # red


def test_colour_changes_can_cost_reward():
    # [0, 0, 1, 1]: all green costs 1 + 1 = 2, all blue 2 + 2 = 4, all red 2 + 2 + 1 + 1 = 6.
    inst = colour_instance([0, 0, 1, 1])
    h0 = int(rules.hamming_distance(inst.colours))
    assert h0 == 2
    # Zone 2 goes 1 -> 2: [0, 0, 2, 1] costs 3 at best (all blue: 0 + 0 + 1 + 2).
    state, outs = run(rules.initial_state([inst]), [inst.zones[2]])
    assert rules.hamming_distance(state.colours[0]) == 3
    assert outs[0].reward_dense[0] == h0 - 3 == -1.0


def test_batched_rules_equal_row_by_row():
    rng = np.random.default_rng(0)
    insts = [colour_instance(list(rng.integers(0, 3, size=5))) for _ in range(8)]
    insts = [i for i in insts if rules.hamming_distance(i.colours) > 0]
    batch = rules.initial_state(insts)
    singles = [rules.initial_state([i]) for i in insts]
    for _ in range(400):
        xy = np.array([i.zones[rng.integers(0, 5)] if rng.random() < 0.3 else FAR[0] for i in insts])
        batch, out = rules.step(batch, xy)
        for k, single in enumerate(singles):
            singles[k], o = rules.step(single, xy[k : k + 1])
            assert o.reward[0] == out.reward[k]
            assert np.array_equal(singles[k].colours[0], batch.colours[k])


def test_initial_state_refuses_mixed_batches():
    with pytest.raises(ValueError, match="the batch is PointTSP"):
        rules.initial_state([tsp_instance(), colour_instance([0, 1])])


def test_nearest_wanted_zone_by_hand():
    # TSP zones at x = -2, -0.8, 0.4: from (0.3, 0) the nearest is zone 2, then zone 1 once 2 is visited.
    state = rules.initial_state([tsp_instance(), tsp_instance()])
    xy = np.array([[0.3, 0.0], [0.3, 0.0]])
    assert rules.nearest_wanted_zone(state, xy).tolist() == [2, 2]
    state, _ = rules.step(state, np.array([[0.4, 0.0], [-2.0, 0.0]]))
    assert rules.nearest_wanted_zone(state, xy).tolist() == [1, 2]
    done = rules.initial_state([tsp_instance(n=1)])
    done, _ = rules.step(done, np.array([[-2.0, 0.0]]))
    assert rules.nearest_wanted_zone(done, xy[:1]).tolist() == [-1]
    # ColourMatch [0, 1, 1, 1]: all green is cheapest (1 change), so only zone 0 is wanted, even from
    # right beside zone 3; once solved, none.
    colours = rules.initial_state([colour_instance([0, 1, 1, 1]), colour_instance([2, 2, 2, 2])])
    beside_3 = np.array([[1.6, 1.0], [1.6, 1.0]])
    assert rules.wanted_zones(colours).tolist() == [[True, False, False, False], [False] * 4]
    assert rules.nearest_wanted_zone(colours, beside_3).tolist() == [0, -1]
    assert rules.next_colour(np.array([0, 1, 2])).tolist() == [1, 2, 0] and rules.next_colour(2) == 0
