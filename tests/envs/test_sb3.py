"""combrl.envs.sb3: Stable-Baselines3's VecEnv over the batched env plays what SB3's own
DummyVecEnv over the single envs plays, and SB3's PPO trains on it."""

import gymnasium
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

from combrl.envs.sb3 import SB3VecEnv


@pytest.mark.parametrize("task", ["TimedTSP", "ColourMatch"])
def test_the_batched_vec_env_plays_what_dummy_vec_env_over_single_envs_plays(task):
    n, limit = 3, 40  # short episodes: each sub-env ends and is reset within the run
    ours = SB3VecEnv(task, n, seed=7, max_episode_steps=limit)
    theirs = DummyVecEnv([lambda: gymnasium.make(f"combrl/{task}-v0", max_episode_steps=limit)] * n)
    theirs.seed(7)
    assert isinstance(ours, VecEnv) and ours.observation_space == theirs.observation_space
    obs_a, obs_b = ours.reset(), theirs.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (2 * limit + 5, n, 2)).astype(np.float32)
    ended = 0
    for step_actions in actions:
        for key in obs_a:
            np.testing.assert_array_equal(obs_a[key], obs_b[key])
        obs_a, rew_a, done_a, info_a = ours.step(step_actions)
        obs_b, rew_b, done_b, info_b = theirs.step(step_actions)
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(done_a, done_b)
        for row in np.flatnonzero(done_a):
            ended += 1
            assert info_a[row]["TimeLimit.truncated"] == info_b[row]["TimeLimit.truncated"]
            for key, value in info_b[row]["terminal_observation"].items():
                np.testing.assert_array_equal(info_a[row]["terminal_observation"][key], value)
    assert ended >= 2 * n  # every sub-env's auto-reset was compared
    ours.close()
    theirs.close()


def test_sb3_ppo_trains_on_it():
    env = VecMonitor(SB3VecEnv("PointTSP", 8, seed=0, max_episode_steps=64))
    model = PPO("MultiInputPolicy", env, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=1024)
    assert model.num_timesteps == 1024
    assert len(model.ep_info_buffer) >= 8  # whole episodes were seen and logged
    assert any(not np.allclose(a, b.detach()) for a, b in zip(before, model.policy.parameters(), strict=True))
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (8, 2) and np.all(np.abs(action) <= 1)
    env.close()
