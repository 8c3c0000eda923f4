"""Stable-Baselines3's door to the batched env: :class:`SB3VecEnv`, an SB3 ``VecEnv`` over
:class:`~combrl.envs.TaskVectorEnv`.

SB3 takes only its own ``VecEnv`` type, so without this an SB3 user gets ``DummyVecEnv`` over
single envs, one MuJoCo step call per env in a Python loop. Here the B envs step in one
``mujoco.rollout`` call. SB3's conventions are kept: an episode that ends is reset in the same
step, ``infos[i]["terminal_observation"]`` holds its last observation and
``infos[i]["TimeLimit.truncated"]`` says it hit the time limit rather than ended.

Needs ``stable-baselines3`` (``pip install 'combrl[sb3]'``); importing :mod:`combrl.envs` does not
import this module.

    from stable_baselines3 import PPO
    from combrl.envs.sb3 import SB3VecEnv

    model = PPO("MultiInputPolicy", SB3VecEnv("PointTSP", num_envs=16, seed=0), n_steps=128)
    model.learn(4096)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from .env import TaskVectorEnv

__all__ = ["SB3VecEnv"]


class SB3VecEnv(VecEnv):
    """``num_envs`` episodes of ``task`` for SB3. ``seed``: sub-env i plays what ``TaskEnv`` seeded
    with ``seed + i`` plays (also :meth:`seed`, as for any SB3 ``VecEnv``); other keyword arguments
    go to :class:`~combrl.envs.TaskVectorEnv` (``max_episode_steps``, ``render_mode``, ...)."""

    def __init__(self, task: str = "PointTSP", num_envs: int = 1, *, seed: int | None = None, **kwargs: Any) -> None:
        self.env = TaskVectorEnv(task, num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        self.render_mode = self.env.render_mode
        super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)
        if seed is not None:
            self.seed(seed)
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        seeds = None if self._seeds[0] is None else [int(s) for s in self._seeds]  # type: ignore[arg-type]
        obs, _ = self.env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(actions)")
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for row in np.flatnonzero(dones):
            infos[row]["terminal_observation"] = info["final_obs"][row]
            infos[row]["TimeLimit.truncated"] = bool(truncated[row] and not terminated[row])
            infos[row]["is_success"] = bool(info["final_info"]["is_success"][row])
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.env.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    # The sub-envs are rows of one batch, not separate objects: attributes are the batch's.
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"the {self.num_envs} sub-envs are rows of one batch: {attr_name} cannot be set per env")

    def env_method(self, method_name: str, *args: Any, indices: VecEnvIndices = None, **kwargs: Any) -> list[Any]:
        raise AttributeError(f"the sub-envs are rows of one batch: call {method_name} on SB3VecEnv.env")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)
