"""Training configuration as typed, validated dataclasses; the paper's settings as named presets.

The command line (``combrl train``) is generated from :class:`PPOConfig` with tyro: every field
below is a flag (``--entropy-coef 0.01``) on top of the chosen preset, and its docstring is the
flag's help.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

__all__ = [
    "HRL_CONTROLLERS",
    "EARLIER_LEARNER",
    "LEGACY_FIELDS",
    "PRESETS",
    "PRESET_CONTROLLERS",
    "ConfigError",
    "HighLevelConfig",
    "PPOConfig",
    "config_from_dict",
    "preset",
    "resolve_device",
]

HRL_CONTROLLERS = ("fixed-skills", "diayn", "options", "xy-goals", "zone-goals")
"""The hierarchical agents of SPEC §9: a high-level policy decides a skill or goal, a low-level
policy acts on it; both trained by PPO on the same rollout."""


class ConfigError(ValueError):
    """An impossible configuration value: the message names it and the fix."""


@dataclasses.dataclass(frozen=True)
class HighLevelConfig:
    """A hierarchical agent's high level as its PPO update reads it (``PPOConfig.high``, made of
    the configuration's ``high_*`` fields; its learning rate, gradient clipping and width are the
    run's)."""

    epochs: int
    minibatch_size: int
    gamma: float
    gae_lambda: float
    entropy_coef: float
    value_coef: float
    clip_epsilon: float
    max_grad_norm: float
    normalize_advantages: bool = False
    clip_value: bool = True


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO and PPO-VD hyperparameters (the paper's Table 2 by default)."""

    gamma: float = 0.99
    """Discount factor γ in (0, 1]; 1 is the undiscounted objective."""
    value_distribution: bool = False
    """PPO-VD: the critic predicts a mean and a softplus standard deviation of the return and is
    trained by Gaussian negative log-likelihood; GAE uses the mean."""
    steps_per_update: int = 64_000
    """Env steps collected per update (all envs together)."""
    num_envs: int = 256
    """Envs stepped together; steps_per_update / num_envs steps each per update."""
    epochs: int = 10
    """Passes over the batch per update."""
    minibatch_size: int = 1_600
    """Env steps per gradient step; the batch is shuffled each epoch and cut into these."""
    learning_rate: float = 3e-4
    """Adam step size (constant)."""
    gae_lambda: float = 0.95
    """λ of generalised advantage estimation, in [0, 1]."""
    entropy_coef: float = 0.003
    """Weight of the policy's entropy bonus in the loss."""
    value_coef: float = 0.5
    """0.5 for PPO, 0.005 for PPO-VD (its NLL loss is on another scale)."""
    max_grad_norm: float = 0.5
    """Gradients are clipped to this global L2 norm."""
    clip_epsilon: float = 0.2
    """PPO's clipping range ε of the probability ratio."""
    network: Literal["paper", "small"] = "paper"
    """paper: the reference network of SPEC §8 (heads mean = 2·(sigmoid − 0.5), std = sigmoid +
    1e-3); small: the toolkit's earlier CPU-budget network (state-independent log std)."""
    hidden: int | None = None
    """Width of every hidden layer; None: the network's own (paper 185, small 64)."""
    heads: Literal["reference", "free"] | None = None
    """The Gaussian policy's heads. reference (SPEC §8): mean = 2·(sigmoid − 0.5) and a
    state-dependent std = sigmoid + 1e-3; free: a linear mean and a state-independent log std
    (starting at init_log_std). None: the network's own (paper reference, small free; the small
    network has free heads only)."""
    init_log_std: float = -0.5
    """Free heads only: initial log standard deviation of the Gaussian policy."""
    normalize_advantages: bool = False
    """Standardise advantages per minibatch (the reference does not)."""
    adam_eps: float = 1e-8
    """Adam's epsilon (the reference keeps PyTorch's 1e-8)."""
    clip_value: bool = True
    """Clip the value update to ±clip_epsilon around the rollout's value, as the reference does
    for PPO (its PPO-VD does not clip: the PPO-VD presets set this False)."""
    entropy: Literal["mean", "sum"] = "mean"
    """How the Gaussian policy's entropy reduces over action dimensions in the bonus: mean (the
    reference's ``dist.entropy().mean()`` over [batch, action dim]); sum (the toolkit's earlier
    learner: 2× the bonus for 2-D actions, 3× for the options low level)."""
    horizon_end: Literal["terminal", "bootstrap"] = "terminal"
    """The end of an episode at the horizon H: terminal (the reference: the observation holds the
    time left, so the value there is 0 by definition) or bootstrapped from V(s_H) as a time limit
    is (the toolkit's earlier learner). A time_limit below H always bootstraps."""
    init: Literal["reference", "pytorch"] = "reference"
    """Initialisation of every Linear: reference (weights N(0, 1), each row scaled to unit norm,
    biases 0: the reference's ``init_params``) or pytorch (PyTorch's default)."""
    value_std_beta: float = 0.3
    """PPO-VD: β of the softplus on the critic's standard-deviation head (the reference's 0.3)."""
    stagger_starts: bool = True
    """Each env's first episode starts with part of the horizon already elapsed (spread evenly over
    the envs, the observation's time left says so), so that a rollout shorter than an episode
    holds every phase of the horizon; without it, envs that reset together end every episode in
    the same update and each batch sees one slice of the horizon. (The reference's 16 × 4 000
    rollouts hold whole episodes instead.)"""
    threads: int = 2
    """torch CPU threads (fixed, so that training is reproducible)."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where acting, the update and the rollout storage run: auto takes a CUDA GPU when there is
    one and the CPU otherwise; cuda insists on a GPU."""
    integrator: Literal["Euler", "implicitfast"] = "Euler"
    """MuJoCo integrator: Euler as the paper's reference; implicitfast tames the stiff yaw servo
    (SPEC section 1)."""
    time_limit: int = 2000
    """Episodes truncate after this many steps (rewards and observations keep H = 2000)."""
    skills: int = 5
    """Hierarchical agents with discrete skills (fixed-skills, diayn, options): how many."""
    skill_length: int = 200
    """fixed-skills, diayn, xy-goals: env steps per skill or goal; a new decision follows (and
    one at every episode start)."""
    diayn_alpha: float = 0.01
    """diayn: weight α of the diversity reward log q(z | s') − log p(z) added to the task reward."""
    # Hierarchical agents: the high level's PPO over decision points (Table 3). The fields above
    # are then the low level's.
    high_epochs: int = 5
    """Hierarchical agents: the high level's passes over its batch of decisions per update."""
    high_minibatch_size: int = 80
    """Hierarchical agents: decisions per high-level gradient step."""
    high_gamma: float = 1.0
    """Hierarchical agents: the high level's discount per decision (1: segment rewards summed)."""
    high_gae_lambda: float = 0.95
    """Hierarchical agents: λ of the high level's GAE over decision points."""
    high_entropy_coef: float = 0.01
    """Hierarchical agents: weight of the high-level policy's entropy bonus."""
    high_value_coef: float = 0.5
    """Hierarchical agents: weight of the high-level critic's loss."""
    high_clip_epsilon: float = 0.1
    """Hierarchical agents: the high level's PPO clipping range (and value clipping)."""

    def __post_init__(self) -> None:
        # Every float field finite first: nan fails no comparison below and inf passes "> 0",
        # and either would start a run that dies mid-way (or trains on nan) instead of an error.
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"{field.name} must be a finite number, got {value}")
        # Each rule once, for the low level's (or flat PPO's) field and the high level's.
        for name in ("gamma", "high_gamma"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("gae_lambda", "high_gae_lambda"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 1 <= self.time_limit <= 2000:
            raise ConfigError(f"time_limit must be in [1, 2000] steps, got {self.time_limit}")
        if self.hidden is not None and self.hidden < 1:
            raise ConfigError(f"hidden must be >= 1 (or None: the network's own width), got {self.hidden}")
        if self.network == "small" and self.heads == "reference":
            raise ConfigError("the small network has free heads only; reference heads need network paper")
        if not self.adam_eps > 0:
            raise ConfigError(f"adam_eps must be > 0, got {self.adam_eps}")
        if not self.value_std_beta > 0:
            raise ConfigError(f"value_std_beta must be > 0, got {self.value_std_beta}")
        for name in (
            "steps_per_update",
            "num_envs",
            "epochs",
            "minibatch_size",
            "threads",
            "high_epochs",
            "high_minibatch_size",
        ):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.steps_per_update % self.num_envs:
            raise ConfigError(
                f"steps_per_update ({self.steps_per_update}) must be a multiple of num_envs "
                f"({self.num_envs}): each env collects the same number of steps"
            )
        if self.minibatch_size > self.steps_per_update:
            raise ConfigError(
                f"minibatch_size ({self.minibatch_size}) is larger than the batch "
                f"(steps_per_update = {self.steps_per_update}); lower it or collect more"
            )
        for name in ("learning_rate", "clip_epsilon", "max_grad_norm", "high_clip_epsilon"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("entropy_coef", "value_coef", "high_entropy_coef", "high_value_coef", "diayn_alpha"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.skills < 1:
            raise ConfigError(f"skills must be >= 1 (a skill to choose), got {self.skills}; the paper uses 5")
        if not 1 <= self.skill_length <= 2000:
            raise ConfigError(
                f"skill_length ({self.skill_length}) must be in [1, 2000], the horizon H: a skill longer than "
                "an episode is never replaced; the paper uses 200"
            )

    @property
    def high(self) -> HighLevelConfig:
        """The high level's update settings (hierarchical agents)."""
        return HighLevelConfig(
            epochs=self.high_epochs,
            minibatch_size=self.high_minibatch_size,
            gamma=self.high_gamma,
            gae_lambda=self.high_gae_lambda,
            entropy_coef=self.high_entropy_coef,
            value_coef=self.high_value_coef,
            clip_epsilon=self.high_clip_epsilon,
            max_grad_norm=self.max_grad_norm,
        )

    @property
    def width(self) -> int:
        """The hidden width the network is built with."""
        from .networks import default_width

        return default_width(self.network) if self.hidden is None else self.hidden

    @property
    def policy_heads(self) -> str:
        """The heads the network is built with."""
        if self.heads is not None:
            return self.heads
        return "reference" if self.network == "paper" else "free"

    def build_network(self, agent_dim: int, zone_dim: int, action_dim: int = 2) -> Any:
        """The actor-critic this configuration trains, for observations of these sizes."""
        from .networks import build_network

        return build_network(
            self.network,
            agent_dim,
            zone_dim,
            hidden=self.width,
            heads=self.policy_heads,
            value_distribution=self.value_distribution,
            init_log_std=self.init_log_std,
            action_dim=action_dim,
            value_std_beta=self.value_std_beta,
            init=self.init,
        )

    @property
    def rollout_length(self) -> int:
        return self.steps_per_update // self.num_envs

    @property
    def learner(self) -> str:
        """``reference`` when this configuration trains the reference code's learner (SPEC §8: its
        network and heads, loss, initialisation, horizon end and optimiser settings, on batches
        that hold every phase of the horizon), ``custom`` otherwise. Results tables carry it."""
        reference = (
            self.network == "paper"
            and self.policy_heads == "reference"
            and self.entropy == "mean"
            and self.horizon_end == "terminal"
            and self.init == "reference"
            and not self.normalize_advantages
            and self.adam_eps == 1e-8
            and self.clip_value == (not self.value_distribution)
            and (not self.value_distribution or self.value_std_beta == 0.3)
            and (self.stagger_starts or self.rollout_length >= self.time_limit)
        )
        return "reference" if reference else "custom"


PRESETS: dict[str, PPOConfig] = {
    "ppo-0.99": PPOConfig(gamma=0.99),
    "ppo-0.9975": PPOConfig(gamma=0.9975),
    "ppo-1": PPOConfig(gamma=1.0),
    # PPO-VD: the Gaussian NLL of the targets, without value clipping (ref).
    "ppo-vd-0.99": PPOConfig(gamma=0.99, value_distribution=True, value_coef=0.005, clip_value=False),
    "ppo-vd-1": PPOConfig(gamma=1.0, value_distribution=True, value_coef=0.005, clip_value=False),
}
"""The paper's flat baselines (Table 2) and its hierarchical ones (Table 3; SPEC §9)."""

# Table 3's low level (clip 0.1), each level h = 128 (SPEC §8). 16 envs × 4 000 steps, the
# reference's rollout shape: a 200-step segment is then rarely cut by the rollout's end.
_HRL = PPOConfig(gamma=0.99, clip_epsilon=0.1, hidden=128, num_envs=16)
PRESETS.update({name: _HRL for name in HRL_CONTROLLERS})
# The paper's TSP-solver: flat PPO (h = 185, one network) on the Ordered env's shaped reward,
# with Table 3's clip range; the zones in OR-Tools' order (ref). tsp-solver-exact: the same
# learner on the exact planner's order (the toolkit's variant, also for ColourMatch).
PRESETS["tsp-solver"] = PPOConfig(gamma=0.99, clip_epsilon=0.1)
PRESETS["tsp-solver-exact"] = PRESETS["tsp-solver"]

PRESET_CONTROLLERS: dict[str, str] = {name: name for name in HRL_CONTROLLERS} | {
    "tsp-solver": "ordered",
    "tsp-solver-exact": "ordered-exact",
}
"""What a preset trains when no controller is named: a hierarchical preset its agent, the
TSP-solver the Ordered env's flat policy, every other preset a flat policy on the task env."""


def preset(name: str, task: str | None = None, **overrides: Any) -> PPOConfig:
    """A named preset, with the paper's task alterations: ColourMatch doubles the steps per
    update to 128 000; PPO-VD γ 1 on PointTSP uses 6 epochs."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    config = PRESETS[name]
    if task == "ColourMatch":
        config = dataclasses.replace(config, steps_per_update=2 * config.steps_per_update)
    if task == "PointTSP" and name == "ppo-vd-1":
        config = dataclasses.replace(config, epochs=6)
    return dataclasses.replace(config, **overrides)


LEGACY_FIELDS = {"network": "small", "normalize_advantages": True, "adam_eps": 1e-5, "clip_value": False}
"""What a configuration saved before these fields existed meant: the small network, per-minibatch
advantage normalisation, Adam eps 1e-5, no value clipping."""

EARLIER_LEARNER = {
    "entropy": "sum",
    "horizon_end": "bootstrap",
    "init": "pytorch",
    "value_std_beta": 1.0,
    "stagger_starts": False,
}
"""What a configuration saved before the toolkit took up the reference's learner meant. Its value loss
also had a factor ½, which :func:`config_from_dict` carries over exactly by halving value_coef
(both are scalings by a power of two)."""


def config_from_dict(values: dict) -> PPOConfig:
    """A saved configuration (a checkpoint's, a config.json's); older ones get LEGACY_FIELDS and
    EARLIER_LEARNER, so that they resume and evaluate as they were trained."""
    if "network" not in values:
        values = {**LEGACY_FIELDS, **values}
    if "entropy" not in values:
        values = {**EARLIER_LEARNER, **values, "value_coef": values.get("value_coef", 0.5) / 2}
        values["high_value_coef"] = values.get("high_value_coef", 0.5) / 2
    return PPOConfig(**values)


def resolve_device(name: str) -> str:
    """``auto`` -> ``cuda`` when a CUDA GPU is usable, else ``cpu``; ``cuda`` without one is an error."""
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError(
            "--device cuda: this machine has no usable CUDA GPU (torch.cuda.is_available() is False, "
            f"torch {torch.__version__}); use --device cpu or auto"
        )
    if name not in ("cpu", "cuda"):
        raise ConfigError(f"unknown device {name!r}; choose auto, cpu or cuda")
    return name
