"""combrl learning: the order-invariant actor-critic, PPO and PPO-VD, the hierarchical agents
(:mod:`rl.hierarchy`), the training loop.

From Python, the ``combrl train`` command is::

    from combrl import rl
    result = rl.train("PointTSP", rl.preset("ppo-0.99", "PointTSP", entropy_coef=0.01),
                      frames=1_000_000, seed=0, out="runs/ppo", preset_name="ppo-0.99")
    result = rl.resume("runs/ppo", frames=2_000_000)   # continues bit for bit
"""

from . import hierarchy  # registers the hierarchical agents' trainer (training.trainer_class finds it)
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import HRL_CONTROLLERS, PRESET_CONTROLLERS, PRESETS, ConfigError, PPOConfig, config_from_dict, preset
from .networks import (
    HEADS,
    NETWORKS,
    ActorCritic,
    OrderInvariantEncoder,
    Outputs,
    PaperActorCritic,
    SmallActorCritic,
    build_network,
)
from .policy import CheckpointPolicy, load_policy
from .ppo import gae, gaussian_nll, policy_loss, value_loss
from .training import CONTROLLERS, RunFolderError, Trainer, TrainResult, resume, train

__all__ = [
    "hierarchy",
    "CONTROLLERS",
    "HRL_CONTROLLERS",
    "PRESET_CONTROLLERS",
    "HEADS",
    "NETWORKS",
    "PRESETS",
    "ActorCritic",
    "CheckpointError",
    "CheckpointPolicy",
    "ConfigError",
    "OrderInvariantEncoder",
    "Outputs",
    "PaperActorCritic",
    "PPOConfig",
    "RunFolderError",
    "SmallActorCritic",
    "TrainResult",
    "Trainer",
    "build_network",
    "config_from_dict",
    "gae",
    "gaussian_nll",
    "load_checkpoint",
    "load_policy",
    "policy_loss",
    "preset",
    "resume",
    "save_checkpoint",
    "train",
    "value_loss",
]
