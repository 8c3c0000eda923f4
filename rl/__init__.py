"""combrl learning: the order-invariant actor-critic, PPO and PPO-VD, the training loop."""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import PRESETS, ConfigError, PPOConfig, preset
from .networks import ActorCritic, OrderInvariantEncoder
from .ppo import gae, gaussian_nll, policy_loss
from .train import Trainer

__all__ = [
    "PRESETS",
    "ActorCritic",
    "CheckpointError",
    "ConfigError",
    "OrderInvariantEncoder",
    "PPOConfig",
    "Trainer",
    "gae",
    "gaussian_nll",
    "load_checkpoint",
    "policy_loss",
    "preset",
    "save_checkpoint",
]
