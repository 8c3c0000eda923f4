import dataclasses
import json
import math
import time

import gymnasium
import numpy as np
import pytest

from combrl import envs
from combrl.envs import Instance, InstanceError, make_instance


def reference_layout(seed: int, n: int):
    """An independent, literal transcription of SPEC section 2's placement loop (scalar draws)."""
    rs = np.random.RandomState(seed + 1)
    keepouts = [0.4] + [0.55] * n
    for _ in range(10_000):
        placed = []
        for k in keepouts:
            for _ in range(100):
                x = rs.uniform(-3 + k, 3 - k)
                y = rs.uniform(-3 + k, 3 - k)
                if all(np.sqrt(np.sum(np.square(np.array([x, y]) - p))) >= k + pk for p, pk in placed):
                    placed.append((np.array([x, y]), k))
                    break
            else:
                break
        else:
            theta = rs.uniform(0, 2 * np.pi)
            rotations = [rs.uniform(0, 2 * np.pi) for _ in range(n)]
            return np.array([p for p, _ in placed]), theta, np.array(rotations)
    raise AssertionError("reference loop failed")


def test_spec_check_value():
    inst = make_instance("PointTSP", 1_000_000)
    np.testing.assert_allclose(inst.robot_xy, [0.46933, 1.46566], atol=5e-6)
    assert inst.robot_yaw == pytest.approx(1.41673, abs=5e-6)
    np.testing.assert_allclose(inst.zones[0], [1.23050, -1.33352], atol=5e-6)
    np.testing.assert_allclose(inst.zones[14], [-1.30252, -0.83745], atol=5e-6)


GOLDEN = [
    # task, seed, robot_xy, yaw, zone0, last zone, sum of all zone coordinates, deadlines, colours
    (
        "PointTSP",
        1,
        [1.0423253444660632, -1.6088793524558698],
        2.397786994566959,
        [-0.5084448882176225, 1.9860929964381349],
        [0.7572216753096024, 1.9934629053571333],
        0.2902840625950245,
        None,
        None,
    ),
    (
        "PointTSP",
        1_000_099,
        [0.4169248774662919, -1.5636860469937162],
        1.3098353414238988,
        [1.9254868763887032, 2.006817901705281],
        [2.3233753140763387, 0.8378882410588058],
        5.674273645162852,
        None,
        None,
    ),
    (
        "TimedTSP",
        1_000_001,
        [-0.8002936051289016, 0.5459561388987715],
        2.716316891839644,
        [2.3227180844929887, -1.821596308375289],
        [0.890051242046904, 2.1792592100396364],
        1.2987406327597522,
        [1574, 875, 1289, 1220, 1703, 1031, 282, 1301, 466, 1235, 713, 866, 1142, 1757, 355],
        None,
    ),
    (
        "ColourMatch",
        1_000_002,
        [2.500444954780112, -0.512953769225875],
        4.942573195175521,
        [-2.409989548174354, -1.7881506963259741],
        [1.8722994447316061, -2.2850693700573195],
        -4.110575883572732,
        None,
        [1, 1, 2, 0, 1, 0],
    ),
    (
        "ColourMatch",
        1_000_078,
        [1.930012539506429, 2.210413099964723],
        2.0250108087761065,
        [-1.488792123185648, -1.318461636286819],
        [-1.6246700166170323, 0.07893357030632275],
        -1.096322078378624,
        None,
        [1, 2, 0, 2, 0, 1],
    ),
]


@pytest.mark.parametrize("task,seed,robot,yaw,z0,zlast,zsum,deadlines,colours", GOLDEN)
def test_golden_instances(task, seed, robot, yaw, z0, zlast, zsum, deadlines, colours):
    inst = make_instance(task, seed)
    assert inst.robot_xy.tolist() == robot
    assert inst.robot_yaw == yaw
    assert inst.zones[0].tolist() == z0
    assert inst.zones[-1].tolist() == zlast
    assert float(inst.zones.sum()) == pytest.approx(zsum, abs=1e-12)
    assert (inst.deadlines.tolist() if inst.deadlines is not None else None) == deadlines
    assert (inst.colours.tolist() if inst.colours is not None else None) == colours


@pytest.mark.parametrize("task", ["PointTSP", "ColourMatch"])
def test_generator_matches_literal_reference_loop(task):
    n = envs.task_spec(task).n_zones
    for seed in list(envs.EVALUATION_SEEDS) + list(range(1, 30)):
        positions, theta, rotations = reference_layout(seed, n)
        inst = make_instance(task, seed)
        assert np.array_equal(inst.robot_xy, positions[0]), seed
        assert np.array_equal(inst.zones, positions[1:]), seed
        assert inst.robot_yaw == theta
        assert np.array_equal(inst.zone_rotations, rotations)


def test_layouts_respect_keepouts():
    for seed in envs.EVALUATION_SEEDS:
        inst = make_instance("PointTSP", seed)
        gaps = np.linalg.norm(inst.zones[:, None] - inst.zones[None], axis=-1)
        assert gaps[~np.eye(15, dtype=bool)].min() >= 1.1
        assert np.linalg.norm(inst.zones - inst.robot_xy, axis=1).min() >= 0.95
        assert np.abs(inst.zones).max() <= 3 - 0.55


def test_deadlines_and_colours_use_their_own_stream():
    inst = make_instance("TimedTSP", 1_000_005)
    rs = np.random.RandomState(1_000_005)
    assert inst.deadlines.tolist() == [int(rs.beta(3, 1.5) * 2000) for _ in range(15)]
    # Same map stream as PointTSP: the geometry is shared across tasks with 15 zones.
    assert np.array_equal(inst.zones, make_instance("PointTSP", 1_000_005).zones)


def test_solved_colourmatch_start_is_redrawn_from_the_same_stream():
    rs = np.random.RandomState(1_000_078)
    first = [rs.choice(3) for _ in range(6)]
    assert len(set(first)) == 1  # the reference would start this map solved
    second = [int(rs.choice(3)) for _ in range(6)]
    assert make_instance("ColourMatch", 1_000_078).colours.tolist() == second
    for seed in envs.EVALUATION_SEEDS:
        assert len(set(make_instance("ColourMatch", seed).colours.tolist())) > 1


def test_task_names_and_seed_sets():
    assert envs.canonical_task_name("pointtsp") == "PointTSP"
    assert envs.canonical_task_name("COLOURMATCH") == "ColourMatch"
    # The Gymnasium ids the package registers name their tasks too (as --task does on the CLI).
    for name, spec in envs.TASKS.items():
        assert envs.canonical_task_name(spec.env_id) == name and gymnasium.spec(spec.env_id) is not None
    with pytest.raises(InstanceError, match="Gymnasium ids"):
        envs.canonical_task_name("combrl/PointTSP-Ordered-v0")  # a variant env, not a task
    with pytest.raises(InstanceError, match="unknown task 'PointVRP'; choose one of"):
        make_instance("PointVRP", 1)
    assert len(envs.EVALUATION_SEEDS) == 100 and envs.EVALUATION_SEEDS[0] == 1_000_000
    assert envs.TRAINING_SEEDS[0] == 1 and envs.TRAINING_SEEDS[-1] == 100_000


def test_impossible_configurations_fail_fast_with_a_clear_error():
    start = time.perf_counter()
    with pytest.raises(InstanceError, match="cannot fit"):
        make_instance("PointTSP", 1, n_zones=60)
    assert time.perf_counter() - start < 1.0
    with pytest.raises(InstanceError, match="n_zones must be >= 1"):
        make_instance("PointTSP", 1, n_zones=0)
    with pytest.raises(InstanceError, match="an instance seed must be an integer in 0"):
        make_instance("PointTSP", -3)
    with pytest.raises(InstanceError, match="at least 2 zones"):
        make_instance("ColourMatch", 1, n_zones=1)


@pytest.mark.slow
def test_layout_retry_limit_raises():
    with pytest.raises(InstanceError, match="10000 layouts"):
        make_instance("PointTSP", 1, n_zones=27)


def test_instance_is_frozen_and_validated():
    inst = make_instance("TimedTSP", 7)
    with pytest.raises(dataclasses.FrozenInstanceError):
        inst.seed = 3
    with pytest.raises(ValueError):
        inst.zones[0, 0] = 1.0  # read-only array
    with pytest.raises(InstanceError, match="needs deadlines"):
        Instance("TimedTSP", None, [0, 0], 0.0, [[1, 1]])
    with pytest.raises(InstanceError, match="no colours"):
        Instance("PointTSP", None, [0, 0], 0.0, [[1, 1]], colours=[0])
    with pytest.raises(InstanceError, match="arena"):
        Instance("PointTSP", None, [0, 0], 0.0, [[5, 1]])
    with pytest.raises(InstanceError, match="shape"):
        Instance("PointTSP", None, [0, 0, 0], 0.0, [[1, 1]])
    with pytest.raises(InstanceError, match="non-finite"):
        Instance("PointTSP", None, [0, math.nan], 0.0, [[1, 1]])


def test_instance_file_round_trip_and_malformed_files(tmp_path):
    for task in envs.TASKS:
        inst = make_instance(task, 123)
        path = tmp_path / f"{task}.json"
        inst.save(path)
        assert Instance.load(path) == inst
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "combrl-instance",\n "version": 1,\n "task": ')
    with pytest.raises(InstanceError, match="line 3"):
        Instance.load(bad)
    bad.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InstanceError, match="not a combrl instance"):
        Instance.load(bad)
    data = make_instance("PointTSP", 1).to_dict()
    del data["zones"]
    bad.write_text(json.dumps(data))
    with pytest.raises(InstanceError, match="missing fields"):
        Instance.load(bad)
