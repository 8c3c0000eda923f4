"""Bad arguments to the envs: a ValueError that names the argument and the fix, never a TypeError
from deep inside numpy or MuJoCo, an empty frame, or an option quietly ignored."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from combrl.envs import TaskEnv, TaskVectorEnv, make_instance
from combrl.envs.variants import OrderedEnv

# --- 3. reset options ---------------------------------------------------------------------------


def test_case8_single_env_rejects_misspelt_instances_key_and_says_instance():
    env = TaskEnv("PointTSP")
    with pytest.raises(ValueError) as info:
        env.reset(options={"instances": [5]})
    message = str(info.value)
    assert "unknown reset option 'instances'" in message
    assert "TaskEnv takes only 'instance'" in message
    assert "the single env takes options={'instance':" in message
    assert env.instance is None  # nothing was played: the old env drew a random map here


def test_case8_vector_env_rejects_misspelt_instance_key_and_says_instances():
    env = TaskVectorEnv("PointTSP", 2)
    with pytest.raises(ValueError) as info:
        env.reset(options={"instance": 5})
    message = str(info.value)
    assert "unknown reset option 'instance'" in message
    assert "TaskVectorEnv takes only 'instances'" in message
    assert "the vector env takes options={'instances':" in message


@pytest.mark.parametrize("make", [lambda: TaskEnv("PointTSP"), lambda: TaskVectorEnv("PointTSP", 1)])
def test_unknown_reset_option_lists_the_valid_keys(make):
    env = make()
    with pytest.raises(ValueError, match=r"unknown reset option 'seed': \w+ takes only '(instance|instances)'"):
        env.reset(options={"seed": 3})


def test_variants_reject_unknown_reset_options_too():
    env = OrderedEnv("PointTSP", planner=lambda inst: range(inst.n_zones))
    with pytest.raises(ValueError, match="OrderedEnv takes only 'instance'"):
        env.reset(options={"instances": [1]})


@pytest.mark.parametrize("make", [lambda: TaskEnv("PointTSP"), lambda: TaskVectorEnv("PointTSP", 1)])
def test_reset_options_that_are_not_a_dict_are_refused(make):
    with pytest.raises(ValueError, match="reset options must be a dict"):
        make().reset(options=[("instance", 3)])


def test_vector_instances_must_be_a_list_with_one_per_sub_env():
    env = TaskVectorEnv("PointTSP", 2)
    for given in (5, "12", make_instance("PointTSP", 5)):
        with pytest.raises(ValueError, match=r"options\['instances'\] must be a list of 2 Instances or seeds"):
            env.reset(options={"instances": given})
    with pytest.raises(ValueError, match="got 1 instances for 2 envs"):
        env.reset(options={"instances": [5]})
    env.reset(options={"instances": np.array([5, 6])})  # numpy seeds are seeds
    assert [inst.seed for inst in env.instances] == [5, 6]


@pytest.mark.parametrize("bad", [1.5, "5", None])
def test_instance_that_is_neither_instance_nor_seed_is_a_value_error(bad):
    with pytest.raises(ValueError, match="an instance must be an Instance or an integer seed"):
        TaskEnv("PointTSP").reset(options={"instance": bad})


def test_numpy_seeds_are_accepted_by_both_resets():
    single = TaskEnv("PointTSP")
    a, _ = single.reset(seed=np.int64(3))
    b, _ = single.reset(seed=3)
    assert np.array_equal(a["zones"], b["zones"])
    vector = TaskVectorEnv("PointTSP", 2)
    a, _ = vector.reset(seed=np.int64(3))
    b, _ = vector.reset(seed=3)
    assert np.array_equal(a["zones"], b["zones"])
    c, _ = vector.reset(seed=np.array([3, 4]))
    assert np.array_equal(a["zones"], c["zones"])


@pytest.mark.parametrize("bad", [1.5, -1, "abc", True])
def test_bad_reset_seed_is_a_value_error(bad):
    with pytest.raises(ValueError, match="seed must be an integer"):
        TaskEnv("PointTSP").reset(seed=bad)
    with pytest.raises(ValueError, match="seed"):
        TaskVectorEnv("PointTSP", 2).reset(seed=bad)


# --- 4. constructor arguments -----------------------------------------------------------------


@pytest.mark.parametrize("bad", [2.5, True, "2", None, 0, -1])
def test_case8_num_envs_2_5_is_a_value_error_naming_num_envs(bad):
    with pytest.raises(ValueError, match=r"num_envs must be an integer"):
        TaskVectorEnv("PointTSP", bad)


def test_num_envs_accepts_numpy_and_integral_values():
    for value in (np.int64(2), 2.0):
        env = TaskVectorEnv("PointTSP", value)
        assert type(env.num_envs) is int and env.num_envs == 2
        obs, _ = env.reset(seed=0)
        assert obs["zones"].shape[0] == 2


@pytest.mark.parametrize("bad", [-3, 0, 2.5, True, "4"])
@pytest.mark.parametrize("cls", [TaskEnv, lambda task, **kw: TaskVectorEnv(task, 2, **kw)])
def test_case8_n_zones_minus_3_is_a_value_error_naming_n_zones(cls, bad):
    with pytest.raises(ValueError, match=r"n_zones must be an integer"):
        cls("PointTSP", n_zones=bad)


def test_colourmatch_needs_two_zones():
    with pytest.raises(ValueError, match=r"n_zones must be >= 2 for ColourMatch"):
        TaskEnv("ColourMatch", n_zones=1)
    assert TaskEnv("PointTSP", n_zones=np.int64(1)).reset(seed=0)[0]["zones"].shape == (1, 3)


@pytest.mark.parametrize("bad", [0, 8, 2.5, False, 4096])
@pytest.mark.parametrize("cls", [TaskEnv, lambda task, **kw: TaskVectorEnv(task, 1, **kw)])
def test_case8_render_size_0_is_a_value_error_naming_render_size(cls, bad):
    # The upper end is MuJoCo's offscreen framebuffer (1024 in point.xml): larger frames used
    # to fail only at the first render(); 0 used to return an empty frame.
    with pytest.raises(ValueError, match=r"render_size must be an integer"):
        cls("PointTSP", render_mode="rgb_array", render_size=bad)


@pytest.mark.parametrize("bad", [2.5, True, "x", 0, 2001])
def test_max_episode_steps_is_checked(bad):
    with pytest.raises(ValueError, match=r"max_episode_steps must be an integer"):
        TaskVectorEnv("PointTSP", 1, max_episode_steps=bad)
    assert TaskVectorEnv("PointTSP", 1, max_episode_steps=np.int32(5))._batch.time_limit == 5


@pytest.mark.parametrize(
    "bad, words",
    [
        ([1.5], "every seed in instance_seeds must be an integer, got 1.5"),
        ([True, 2], "every seed in instance_seeds must be an integer, got True"),
        (["a"], "got 'a'"),
        ([3, -1], "in 0 … 4294967294, got -1"),
        (range(-5, 5), "got -5"),
        ([2**32], "got 4294967296"),
        ([], "got an empty one"),
        (5, "got int"),
        ("123", "got str"),
        (np.array([[1, 2]]), "shape (1, 2)"),
    ],
)
def test_instance_seeds_are_checked_at_construction(bad, words):
    with pytest.raises(ValueError, match="instance_seeds") as info:
        TaskEnv("PointTSP", instance_seeds=bad)
    assert words in str(info.value)


def test_instance_seeds_accept_ranges_arrays_and_iterables():
    for pool in (range(7, 8), np.array([7]), np.array([7.0]), (s for s in [7]), [np.uint32(7)]):
        env = TaskEnv("PointTSP", instance_seeds=pool)
        env.reset(seed=0)
        assert env.instance.seed == 7


@pytest.mark.parametrize("bad", [["Euler"], None, "euler"])
def test_integrator_that_is_not_a_known_name_is_a_value_error(bad):
    with pytest.raises(ValueError, match=r"unknown integrator .*; choose one of 'Euler', 'implicitfast'"):
        TaskEnv("PointTSP", integrator=bad)


@pytest.mark.parametrize("bad", [1.5, -1, "2"])
def test_num_threads_is_checked(bad):
    with pytest.raises(ValueError, match="num_threads must be an integer"):
        TaskVectorEnv("PointTSP", 1, num_threads=bad)


@pytest.mark.parametrize("bad", [AutoresetMode.DISABLED, "Disabled", "foo", None])
def test_autoreset_mode_disabled_is_refused_not_stepped_as_same_step(bad):
    with pytest.raises(ValueError, match="autoreset_mode must be AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP"):
        TaskVectorEnv("PointTSP", 1, autoreset_mode=bad)
    for good, mode in (("SameStep", AutoresetMode.SAME_STEP), (AutoresetMode.NEXT_STEP, AutoresetMode.NEXT_STEP)):
        assert TaskVectorEnv("PointTSP", 1, autoreset_mode=good).autoreset_mode is mode
