"""A trained checkpoint as a policy for ``envs.play_episodes`` and the evaluation runner."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from .checkpoint import CheckpointError, load_checkpoint, load_weights
from .config import HRL_CONTROLLERS, config_from_dict, resolve_device
from .networks import PaperActorCritic, SmallActorCritic

Network = PaperActorCritic | SmallActorCritic

if TYPE_CHECKING:
    from combrl.envs import TaskVectorEnv

__all__ = ["CheckpointPolicy", "load_policy", "policy_from_checkpoint"]


class CheckpointPolicy:
    """Samples the Gaussian policy (the paper evaluates stochastic episodes) from its own seeded
    generator, or takes its mean with ``deterministic``."""

    def __init__(self, model: Network, seed: int = 0, deterministic: bool = False) -> None:
        self.model, self.deterministic = model.eval(), deterministic
        self.device = next(model.parameters()).device
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed))

    def __call__(self, obs: dict[str, np.ndarray], env: TaskVectorEnv) -> np.ndarray:
        from .training import obs_tensors

        with torch.inference_mode():
            agent, zones = obs_tensors(obs)
            mean, std, _, _ = self.model(agent.to(self.device), zones.to(self.device))
            if self.deterministic:
                return mean.cpu().numpy()
            noise = torch.randn(mean.shape, generator=self.generator, device=self.device)
            return (mean + std * noise).cpu().numpy()


def load_policy(path: str | Path, task: str, device: str = "auto") -> tuple[Network, dict]:
    """(model, checkpoint metadata) of a checkpoint trained on ``task``; other tasks are refused.

    The model is placed on ``device`` (auto: a CUDA GPU if there is one), whatever device trained it."""
    return policy_from_checkpoint(load_checkpoint(path, task=task), path, device)


def policy_from_checkpoint(data: dict, path: str | Path, device: str = "auto") -> tuple[Network, dict]:
    """:func:`load_policy` of a checkpoint already read (``path`` names it in errors)."""
    from .training import controller_of

    if (controller := controller_of(data)) in HRL_CONTROLLERS:
        raise CheckpointError(
            f"{path} is a hierarchical ({controller}) agent, not one flat policy: load it with "
            "combrl.rl.hierarchy.load_hierarchy (combrl evaluate takes either)"
        )
    config = config_from_dict(data["config"])
    model = config.build_network(data["agent_dim"], data["zone_dim"])
    load_weights(model, data["model"], path)  # the checkpoint is read onto the CPU
    model = model.to(resolve_device(device))

    meta = {k: data[k] for k in ("task", "preset", "seed", "frames")}
    meta["network"] = config.network
    meta["controller"] = controller
    return model, meta
