"""combrl learning: the order-invariant actor-critic, PPO and PPO-VD, the training loop.

From Python, the ``combrl train`` command is::

    import rl

    result = rl.train("PointTSP", rl.preset("ppo-0.99", "PointTSP", entropy_coef=0.01),
                      frames=1_000_000, seed=0, out="runs/ppo", preset_name="ppo-0.99")
    result = rl.resume("runs/ppo", frames=2_000_000)   # continues bit for bit
"""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import PRESETS, ConfigError, PPOConfig, preset
from .networks import ActorCritic, OrderInvariantEncoder
from .policy import CheckpointPolicy, load_policy
from .ppo import gae, gaussian_nll, policy_loss
from .training import CONTROLLERS, RunFolderError, Trainer, TrainResult, resume, train

__all__ = [
    "CONTROLLERS",
    "PRESETS",
    "ActorCritic",
    "CheckpointError",
    "CheckpointPolicy",
    "ConfigError",
    "OrderInvariantEncoder",
    "PPOConfig",
    "RunFolderError",
    "TrainResult",
    "Trainer",
    "gae",
    "gaussian_nll",
    "load_checkpoint",
    "load_policy",
    "policy_loss",
    "preset",
    "resume",
    "save_checkpoint",
    "train",
]
