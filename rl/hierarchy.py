"""Hierarchical agents (SPEC §9): a high-level policy decides a skill or a goal, a low-level
policy acts on it, and both learn by PPO from the same rollout.

One agent, five ways of deciding (``controller``), each a subclass of :class:`Hierarchy`
(:class:`FixedSkills`, :class:`Diayn`, :class:`Options`, :class:`XYGoals`, :class:`ZoneGoals`):

========== ========================== ============================== ==========================
method     the high level decides      when                           the low level's reward
========== ========================== ============================== ==========================
fixed-     one of K skills             every ``skill_length`` steps   the task reward
skills     (Categorical)
diayn      one of K skills             every ``skill_length`` steps   task + α(log q(z|s′) −
                                                                      log p(z))
options    one of K skills             when no option is active; the  the task reward
                                       low level's third action a₂
                                       ends it w.p. sigmoid(4a₂ − 3)
xy-goals   a goal (x/3, y/3)           every ``skill_length`` steps   the decrease of the
           (Gaussian, reference                                       distance to the goal; 0
           heads)                                                     on the segment's last step
zone-goals a zone (masked softmax      at reset and when the goal     the goal env's shaped
           over the valid goals)       zone is reached                reward
========== ========================== ============================== ==========================

Every episode end also ends the segment (a fresh decision opens the next episode). The high
level's reward is the undiscounted sum of the task rewards over its segment, its GAE runs over
decision points (:func:`decision_gae`), and the low level's GAE is cut only at episode ends.

Batched throughout: at every step, the envs that decide are decided for in one forward pass of
the high level, and the low level acts in all envs in one pass; a segment's bookkeeping (its
clock, option flag, skill or goal) is a [B] tensor, not a Python loop over envs.

A segment still running when the rollout ends is bootstrapped from the high critic's value of the
state there (as a time limit is); the rest of that segment, in the next rollout, is rewarded to no
high-level transition. With the presets' 16 envs × 4 000 steps, that is about one segment per env
and rollout, against the 20 or more that it holds. Likewise the low level's value after the
rollout's last step is taken under the skill or goal in force then, even where that segment has
just ended (mid-rollout it is the value under the next decision): one sample in 4 000 per env.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .checkpoint import CheckpointError, load_checkpoint, load_weights
from .config import HRL_CONTROLLERS, ConfigError, PPOConfig, config_from_dict, resolve_device
from .networks import PaperActorCritic, PaperEncoder, reference_init
from .ppo import gae, ppo_epochs
from .training import SCALARS, Trainer, episode_summary, final_observations, reduce_entropy

if TYPE_CHECKING:
    from combrl.envs import TaskVectorEnv

__all__ = [
    "HIGH_LEVEL_RULES",
    "Diayn",
    "Discriminator",
    "FixedSkills",
    "HierarchicalPolicy",
    "HierarchicalTrainer",
    "Hierarchy",
    "HighLevelNetwork",
    "Options",
    "XYGoals",
    "ZoneGoals",
    "build_levels",
    "decision_gae",
    "diayn_bonus",
    "hierarchy_class",
    "hierarchy_from_checkpoint",
    "load_hierarchy",
    "termination_probability",
]

HIGH_SCALARS = [
    "high_policy_loss",
    "high_value_loss",
    "high_entropy",
    "high_approx_kl",
    "high_clip_fraction",
    "decisions",
    "segment_length",
]
DIAYN_SCALARS = ["discriminator_loss", "discriminator_accuracy"]


# ------------------------------------------------------------------------------------ networks
class HighLevelNetwork(nn.Module):
    """The high level: SPEC §8's network (order-invariant encoder, then actor and critic hidden
    layers) with the head of its decision:

    * ``skill``: logits of K skills from the actor's hidden layer (Categorical);
    * ``xy``: the reference Gaussian heads, a goal (x/3, y/3) with mean 2·(sigmoid − 0.5);
    * ``zone``: a score per zone, Linear–ReLU–Linear(1) on concat(embedding, zone_i), where the
      embedding is g's output, in place of the actor's hidden layer; a softmax over the valid
      zones (a masked zone's probability is exactly 0 and its log-probability −inf).
    """

    def __init__(self, decision: str, agent_dim: int, zone_dim: int, hidden: int, skills: int = 5) -> None:
        super().__init__()
        if decision not in ("skill", "xy", "zone"):
            raise ValueError(f"unknown decision {decision!r}; choose skill, xy or zone")
        self.decision = decision
        if decision == "zone":
            self.encoder = PaperEncoder(agent_dim, zone_dim, hidden)
            self.critic_hidden = nn.Linear(hidden, hidden)
            self.critic_out = nn.Linear(hidden, 1)
            # The score's first layer on concat(embedding, zone_i) splits as f's does: the
            # embedding's half once per observation, the zone's half per zone (the same function).
            self.score_embedding = nn.Linear(hidden, hidden)
            self.score_zone = nn.Linear(zone_dim, hidden, bias=False)
            self.score_out = nn.Linear(hidden, 1)
            self.split_layers = (("score_embedding", "score_zone"),)  # for reference_init
            return
        heads = "reference" if decision == "xy" else "none"
        self.body = PaperActorCritic(agent_dim, zone_dim, 2, hidden, heads=heads)
        if decision == "skill":
            self.logits = nn.Linear(hidden, skills)

    @property
    def action_dim(self) -> int:
        """Width of the stored decision: 1 (an index) or 2 (a goal)."""
        return 2 if self.decision == "xy" else 1

    def forward(
        self, agent: torch.Tensor, zones: torch.Tensor, mask: torch.Tensor | None = None
    ) -> tuple[torch.distributions.Distribution, torch.Tensor]:
        """(the decision's distribution, the high critic's value [B]); ``mask`` [B, N] bool: the
        valid goals (zone decisions only)."""
        if self.decision == "zone":
            if mask is None:
                raise ValueError("a zone decision needs the mask of valid goals")
            w = self.encoder.embed(agent, zones)
            value = self.critic_out(F.relu(self.critic_hidden(w)))[:, 0]
            hidden = F.relu(self.score_zone(zones) + self.score_embedding(w).unsqueeze(1))
            scores = self.score_out(hidden).squeeze(-1).masked_fill(~mask, -math.inf)
            return torch.distributions.Categorical(logits=scores), value
        a, c = self.body.features(agent, zones)
        value = self.body.critic_out(c)[:, 0]
        if self.decision == "skill":
            return torch.distributions.Categorical(logits=self.logits(a)), value
        mean, std = self.body.gaussian(a)
        return torch.distributions.Independent(torch.distributions.Normal(mean, std), 1), value


def _sample(dist: torch.distributions.Distribution, generator: torch.Generator) -> torch.Tensor:
    """A sample [B, A_h] drawn from ``generator`` (the distributions' own samplers take none)."""
    if isinstance(dist, torch.distributions.Categorical):
        return torch.multinomial(dist.probs, 1, generator=generator).float()
    base = dist.base_dist  # type: ignore[attr-defined]
    noise = torch.randn(base.loc.shape, generator=generator, device=base.loc.device)
    return base.loc + base.scale * noise


def _log_prob(dist: torch.distributions.Distribution, action: torch.Tensor) -> torch.Tensor:
    """log-probability [B] of stored decisions [B, A_h] (indices are stored as floats)."""
    if isinstance(dist, torch.distributions.Categorical):
        return dist.log_prob(action[:, 0].long())
    return dist.log_prob(action)


class Discriminator(nn.Module):
    """DIAYN's q(z | s′): SPEC §8's order-invariant encoder, then Linear–ReLU–Linear(K) logits."""

    def __init__(self, agent_dim: int, zone_dim: int, hidden: int, skills: int) -> None:
        super().__init__()
        self.encoder = PaperEncoder(agent_dim, zone_dim, hidden)
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, skills))

    def forward(self, agent: torch.Tensor, zones: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder.embed(agent, zones))


def diayn_bonus(logits: torch.Tensor, skills: torch.Tensor, prior: torch.Tensor, alpha: float) -> torch.Tensor:
    """α·(log q(z | s′) − log p(z)) [M] from the discriminator's logits [M, K] on s′, the skills z
    [M] and the prior p [K]."""
    log_q = torch.log_softmax(logits, dim=-1).gather(1, skills[:, None]).squeeze(1)
    return alpha * (log_q - prior.log()[skills])


HIGH_LEVEL_RULES = ("learned", "uniform", "nearest", "earliest-deadline")
"""Who picks a Zone-goals agent's next goal zone at evaluation: its learned high level, or a rule
among the valid goals with the same low level (an ablation of the high level): uniformly at
random, the nearest to the robot, or the one whose deadline comes first (TimedTSP)."""


def rule_goals(
    rule: str, agent: torch.Tensor, zones: torch.Tensor, mask: torch.Tensor, generator: torch.Generator
) -> torch.Tensor:
    """[R] goal zones chosen by ``rule`` (not ``learned``) from task observations ([R, 8] agent,
    [R, N, d] zones) among the valid goals ``mask`` [R, N]."""
    if rule == "uniform":
        return torch.multinomial(mask.float(), 1, generator=generator)[:, 0]
    if rule == "nearest":
        distance = (zones[..., :2] - agent[:, None, 1:3]).norm(dim=-1)  # both in the x/3, y/3 frame
        return distance.masked_fill(~mask, math.inf).argmin(dim=1)
    if rule == "earliest-deadline":
        if zones.shape[-1] != 4:
            raise ConfigError("the earliest-deadline rule needs deadlines: TimedTSP only")
        return zones[..., 3].masked_fill(~mask, math.inf).argmin(dim=1)  # τ = (T_i − t) / H
    raise ConfigError(f"unknown high-level rule {rule!r}; choose one of {', '.join(HIGH_LEVEL_RULES)}")


def termination_probability(a2: torch.Tensor) -> torch.Tensor:
    """Options: the probability sigmoid(4·a₂ − 3) that the option ends after this step (ref)."""
    return torch.sigmoid(4.0 * a2 - 3.0)


def build_levels(
    controller: str, config: PPOConfig, agent_dim: int, zone_dim: int
) -> tuple[HighLevelNetwork, nn.Module, Discriminator | None]:
    """(high level, low level, DIAYN's discriminator or None) of ``controller`` for task
    observations of these sizes; the low level sees the task observation + the skill (one-hot)
    or the goal (x/3, y/3), and options' low level outputs a third action dimension."""
    method = hierarchy_class(controller)
    high = HighLevelNetwork(method.decision, agent_dim, zone_dim, config.width, config.skills)
    low = config.build_network(agent_dim + method.context_dim(config), zone_dim, action_dim=method.low_action_dim)
    disc = Discriminator(agent_dim, zone_dim, config.width, config.skills) if method.discriminator else None
    if config.init == "reference":  # every model of the reference is initialised so (low: by build_network)
        reference_init(high)
        if disc is not None:
            reference_init(disc)
    return high, low, disc


# ------------------------------------------------------------------------------------ acting
class Hierarchy:
    """The two levels acting in B envs: when each env decides, what its low level is told.

    One subclass per method (:func:`hierarchy_class` finds it by name) says what the high level
    decides, what the low level is told, when a segment ends and what the low level is rewarded;
    this class holds what they share. The per-env state ([B] tensors: the skill or goal, the
    segment's clock, whether a segment is running) is what a checkpoint keeps to resume exactly.
    """

    controller: ClassVar[str]
    """The method's name (:data:`HRL_CONTROLLERS`)."""
    decision: ClassVar[str]
    """What the high level decides: ``skill``, ``xy`` or ``zone`` (:class:`HighLevelNetwork`)."""
    low_action_dim: ClassVar[int] = 2
    """The low level's action width (the robot's two, plus any the method reads itself)."""
    discriminator: ClassVar[bool] = False
    """The method trains a discriminator q(z | s′) (DIAYN)."""
    fixed_length: ClassVar[bool] = False
    """Segments last ``skill_length`` steps (or until the episode ends)."""
    _by_controller: ClassVar[dict[str, type[Hierarchy]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "controller" in cls.__dict__:
            Hierarchy._by_controller[cls.controller] = cls

    def __init__(self, high: HighLevelNetwork, low: nn.Module, config: PPOConfig, num_envs: int) -> None:
        self.high, self.low, self.config = high, low, config
        device = next(low.parameters()).device
        self.device = device
        self.skill = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.goal = torch.zeros(num_envs, 2, device=device)
        self.clock = torch.zeros(num_envs, dtype=torch.long, device=device)
        """Steps since the segment's decision."""
        self.active = torch.zeros(num_envs, dtype=torch.bool, device=device)
        """A segment (skill, option or goal) is running: set by a decision, cleared by its end."""
        self.high_level = "learned"
        """Who decides at evaluation: the learned level, or a rule (:data:`HIGH_LEVEL_RULES`,
        Zone-goals only)."""

    @classmethod
    def context_dim(cls, config: PPOConfig) -> int:
        """Width of what the low level is told besides the task observation."""
        return 2

    def check_env(self, env: TaskVectorEnv) -> None:
        """Refuse an env this agent cannot act in, naming the one it needs (every env serves here)."""

    def due(self) -> torch.Tensor:
        """[B] bool: the envs that decide before this step: those with no segment running. (At
        the start none is; :meth:`advance` ends a segment at its clock, an option's termination,
        a reached goal zone or the episode's end.)"""
        return ~self.active

    def decide(
        self,
        rows: torch.Tensor,
        agent: torch.Tensor,
        zones: torch.Tensor,
        mask: torch.Tensor | None,
        env: TaskVectorEnv,
        generator: torch.Generator,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict | None]:
        """Decide in the envs ``rows`` [R] (indices) from their task observations; returns
        (decisions [R, A_h], log-probabilities [R], high values [R], the env's observation with
        the new goals (zone-goals) or None)."""
        dist, value = self.high(agent[rows], zones[rows], None if mask is None else mask[rows])
        if self.high_level == "learned":
            action = _sample(dist, generator)
        else:  # an ablation: a rule decides (the learned level's value and log-probability are moot)
            assert mask is not None
            action = rule_goals(self.high_level, agent[rows], zones[rows], mask[rows], generator)[:, None].float()
        logp = _log_prob(dist, action)
        self.clock[rows] = 0
        self.active[rows] = True
        return action, logp, value, self._take(rows, action, env)

    def _take(self, rows: torch.Tensor, action: torch.Tensor, env: TaskVectorEnv) -> dict | None:
        """Put the decisions ``action`` of ``rows`` in force; the env's new observation, if it changed."""
        raise NotImplementedError

    def context(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        """[B, k]: what the low level is told: the skill (one-hot) or the goal (x/3, y/3)."""
        raise NotImplementedError

    def advance(
        self, action: torch.Tensor, done: torch.Tensor, env: TaskVectorEnv, generator: torch.Generator
    ) -> torch.Tensor:
        """After a step of ``env`` with low-level ``action`` [B, A] and episode ends ``done`` [B]:
        the segments that ended with it ([B] bool); their envs decide before the next step."""
        self.clock += 1
        ended = self._segment_ends(action, env, generator) | done
        lengths = self.clock[ended]
        self.clock[ended] = 0
        self.active[ended] = False
        self.last_lengths = lengths
        return ended

    def _segment_ends(self, action: torch.Tensor, env: TaskVectorEnv, generator: torch.Generator) -> torch.Tensor:
        """[B] bool: the segments this method ends after the step (episode ends aside)."""
        raise NotImplementedError

    def low_reward(
        self, reward: torch.Tensor, agent: torch.Tensor, next_agent: torch.Tensor, ended: torch.Tensor
    ) -> torch.Tensor:
        """[B] the low level's reward for a step from ``agent`` to ``next_agent`` (task
        observations) with env reward ``reward``; ``ended``: the segments that ended with it."""
        return reward

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"skill": self.skill, "goal": self.goal, "clock": self.clock, "active": self.active}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for name, value in state.items():
            getattr(self, name).copy_(value)


class _Skills(Hierarchy):
    """The high level picks one of ``skills`` discrete skills; the low level is told it one-hot."""

    decision = "skill"
    fixed_length = True

    @classmethod
    def context_dim(cls, config: PPOConfig) -> int:
        return config.skills

    def _take(self, rows: torch.Tensor, action: torch.Tensor, env: TaskVectorEnv) -> dict | None:
        self.skill[rows] = action[:, 0].long()
        return None

    def context(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        return F.one_hot(self.skill, self.config.skills).float()

    def _segment_ends(self, action: torch.Tensor, env: TaskVectorEnv, generator: torch.Generator) -> torch.Tensor:
        return self.clock >= self.config.skill_length  # every skill_length steps


class FixedSkills(_Skills):
    """Fixed skills: a skill every ``skill_length`` steps, the task reward for both levels."""

    controller = "fixed-skills"


class Diayn(_Skills):
    """DIAYN: fixed skills whose low level also earns α(log q(z | s′) − log p(z)) from a
    discriminator (the trainer adds it: :func:`diayn_bonus`)."""

    controller = "diayn"
    discriminator = True


class Options(_Skills):
    """Options: a skill runs until the low level's third action a₂ ends it, with probability
    sigmoid(4·a₂ − 3) after each step."""

    controller = "options"
    low_action_dim = 3
    fixed_length = False

    def _segment_ends(self, action: torch.Tensor, env: TaskVectorEnv, generator: torch.Generator) -> torch.Tensor:
        p = termination_probability(action[:, 2])
        return torch.rand(p.shape, generator=generator, device=p.device) < p


class XYGoals(Hierarchy):
    """xy-goals: a goal (x/3, y/3) every ``skill_length`` steps; the low level earns the decrease
    of its distance to the goal, 0 on the segment's last step."""

    controller = "xy-goals"
    decision = "xy"
    fixed_length = True

    def _take(self, rows: torch.Tensor, action: torch.Tensor, env: TaskVectorEnv) -> dict | None:
        self.goal[rows] = action
        return None

    def context(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        return self.goal

    def _segment_ends(self, action: torch.Tensor, env: TaskVectorEnv, generator: torch.Generator) -> torch.Tensor:
        return self.clock >= self.config.skill_length

    def low_reward(
        self, reward: torch.Tensor, agent: torch.Tensor, next_agent: torch.Tensor, ended: torch.Tensor
    ) -> torch.Tensor:
        before = (agent[:, 1:3] - self.goal).norm(dim=-1)  # both in the x/3, y/3 frame
        after = (next_agent[:, 1:3] - self.goal).norm(dim=-1)
        progress = 3.0 * (before - after)  # in world units
        return torch.where(ended, torch.zeros_like(progress), progress)


class ZoneGoals(Hierarchy):
    """Zone-goals: a goal zone among the valid ones (masked softmax), at reset and whenever the
    goal is reached; the goal env's shaped reward. At evaluation a rule may decide instead."""

    controller = "zone-goals"
    decision = "zone"

    def check_env(self, env: TaskVectorEnv) -> None:
        from combrl.envs.variants import GoalVectorEnv

        if not isinstance(env, GoalVectorEnv):
            raise ConfigError(
                f"a zone-goals agent sets goal zones, and {type(env).__name__} has none: act in "
                "combrl.envs.variants.GoalVectorEnv(task, n, auto_goals=False) (combrl.rl.training.make_env(task, n, "
                "'zone-goals') builds it)"
            )

    def _take(self, rows: torch.Tensor, action: torch.Tensor, env: TaskVectorEnv) -> dict | None:
        goals = np.full(env.num_envs, -1, dtype=np.int64)
        chosen = rows.cpu().numpy()
        goals[chosen] = action[:, 0].long().cpu().numpy()
        where = np.zeros(env.num_envs, dtype=bool)
        where[chosen] = True
        return env.set_goals(goals, where)  # type: ignore[attr-defined]

    def context(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(obs["goal"])).to(self.device)

    def _segment_ends(self, action: torch.Tensor, env: TaskVectorEnv, generator: torch.Generator) -> torch.Tensor:
        # The env cleared the goals reached (and those of the episodes it reset).
        return torch.from_numpy(env.needs_goal).to(self.device)  # type: ignore[attr-defined]


def hierarchy_class(controller: str) -> type[Hierarchy]:
    """The :class:`Hierarchy` subclass of the method ``controller``."""
    if controller not in Hierarchy._by_controller:
        raise ConfigError(f"unknown hierarchical agent {controller!r}; choose one of {', '.join(HRL_CONTROLLERS)}")
    return Hierarchy._by_controller[controller]


# ------------------------------------------------------------------------------------ learning
def decision_gae(
    rewards: torch.Tensor,
    decide: torch.Tensor,
    values: torch.Tensor,
    final_values: torch.Tensor,
    last_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The high level's GAE over decision points, on the [T, B] grid of env steps.

    ``decide[t, b]``: env b decided before step t; ``values`` the high critic's value there.
    A decision's reward is the undiscounted sum of ``rewards`` from its step until the next
    decision or the episode's end. After it comes the next decision's value (and advantage,
    weighted by γλ), or at a termination nothing, at a truncation ``final_values[t]`` (the high
    critic on the episode's final observation), and at the rollout's end ``last_values`` [B] (on
    the observation there). Returns (advantages, returns) [T, B], meaningful where ``decide``.
    """
    t_steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    segment = torch.zeros_like(rewards[0])
    next_value = last_values.clone()
    next_advantage = torch.zeros_like(segment)
    for t in range(t_steps - 1, -1, -1):
        ended = terminated[t] | truncated[t]
        # An episode end at step t closes the segment holding t: what follows it is not its future.
        segment = torch.where(ended, rewards[t], segment + rewards[t])
        next_value = torch.where(
            terminated[t], torch.zeros_like(next_value), torch.where(truncated[t], final_values[t], next_value)
        )
        next_advantage = torch.where(ended, torch.zeros_like(next_advantage), next_advantage)
        advantage = segment + gamma * next_value - values[t] + gamma * lam * next_advantage
        here = decide[t]
        advantages[t] = torch.where(here, advantage, torch.zeros_like(advantage))
        next_value = torch.where(here, values[t], next_value)
        next_advantage = torch.where(here, advantage, next_advantage)
        segment = torch.where(here, torch.zeros_like(segment), segment)
    return advantages, advantages + values


class HierarchicalTrainer(Trainer, controllers=HRL_CONTROLLERS):
    """One training run of a hierarchical agent (``controller`` one of :data:`HRL_CONTROLLERS`):
    the flat trainer's loop, logs, checkpoints and exact resume, with two levels."""

    def _build(self, n_zones: int) -> None:
        config, dev = self.config, self.device
        method = hierarchy_class(self.controller)
        if method.fixed_length and config.skill_length > config.time_limit:
            raise ConfigError(
                f"skill_length ({config.skill_length}) is longer than the episode (time_limit = "
                f"{config.time_limit}): no second decision would be made; lower --skill-length"
            )
        self.agent_dim = int(self.obs["agent"].shape[1])  # the task's; the low level adds its context
        high, low, disc = build_levels(self.controller, config, self.agent_dim, self.zone_dim)
        self.high, self.model, self.discriminator = high.to(dev), low.to(dev), None
        self.hierarchy = method(self.high, self.model, config, config.num_envs)
        self.hierarchy.check_env(self.env)

        def adam(module: nn.Module) -> torch.optim.Adam:
            return torch.optim.Adam(module.parameters(), lr=config.learning_rate, eps=config.adam_eps, fused=True)

        self.optimizer, self.high_optimizer = adam(self.model), adam(self.high)
        if disc is not None:
            self.discriminator = disc.to(dev)
            self.discriminator_optimizer = adam(self.discriminator)
        t, b, n, d = config.rollout_length, config.num_envs, n_zones, self.zone_dim

        def zeros(*shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(*shape, dtype=dtype, device=dev)

        self.buf = {
            "agent": zeros(t, b, self.agent_dim),
            "zones": zeros(t, b, n, d),
            "context": zeros(t, b, method.context_dim(config)),
            "actions": zeros(t, b, method.low_action_dim),
            "logp": zeros(t, b),
            "values": zeros(t, b),
            "rewards": zeros(t, b),  # the low level's
            "task_rewards": zeros(t, b),  # the high level's, summed over segments
            "next_values": zeros(t, b),
            "terminated": zeros(t, b, dtype=torch.bool),
            "truncated": zeros(t, b, dtype=torch.bool),
            "decide": zeros(t, b, dtype=torch.bool),
            "high_actions": zeros(t, b, self.high.action_dim),
            "high_logp": zeros(t, b),
            "high_values": zeros(t, b),
            "high_final_values": zeros(t, b),
        }
        if method.decision == "zone":
            self.buf["goal_mask"] = zeros(t, b, n, dtype=torch.bool)
        if method.discriminator:  # s′ of every step, for q(z | s′)
            self.buf["next_agent"] = zeros(t, b, self.agent_dim)
            self.buf["next_zones"] = zeros(t, b, n, d)
        self.high_last_values = zeros(b)
        self.scalars = SCALARS + HIGH_SCALARS + (DIAYN_SCALARS if method.discriminator else [])

    # ---------------------------------------------------------------- collection
    def _task_tensors(self, obs: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The task observation (agent [B, 8], zones) and the goal mask (zone-goals) on the device."""
        agent = torch.from_numpy(np.ascontiguousarray(obs["agent"])).to(self.device)
        zones = torch.from_numpy(np.ascontiguousarray(obs["zones"])).to(self.device)
        mask = torch.from_numpy(obs["goal_mask"].astype(bool)).to(self.device) if "goal_mask" in obs else None
        return agent, zones, mask

    def collect(self) -> dict:
        cfg, buf, low, hierarchy, gen = self.config, self.buf, self.model, self.hierarchy, self.generator
        finished: list[tuple[float, bool]] = []
        lengths: list[torch.Tensor] = []
        buf["decide"].zero_()
        buf["high_final_values"].zero_()
        std_sum = torch.zeros((), device=self.device)
        with torch.inference_mode():
            agent, zones, mask = self._task_tensors(self.obs)
            for t in range(cfg.rollout_length):
                due = hierarchy.due()
                if due.any():
                    rows = due.nonzero().squeeze(1)
                    h_action, h_logp, h_value, new_obs = hierarchy.decide(rows, agent, zones, mask, self.env, gen)
                    if new_obs is not None:
                        self.obs = new_obs
                    buf["decide"][t] = due
                    buf["high_actions"][t, rows], buf["high_logp"][t, rows] = h_action, h_logp
                    buf["high_values"][t, rows] = h_value
                context = hierarchy.context(self.obs)
                mean, std, value, _ = low(torch.cat([agent, context], dim=-1), zones)
                std_sum += std[:, :2].mean()  # the motion's σ (options' a₂ aside)
                action = mean + std * torch.randn(mean.shape, generator=gen, device=self.device)
                logp = low.distribution(mean, std).log_prob(action).sum(-1)
                buf["agent"][t], buf["zones"][t], buf["context"][t] = agent, zones, context
                if mask is not None:
                    buf["goal_mask"][t] = mask
                buf["actions"][t], buf["logp"][t], buf["values"][t] = action, logp, value
                obs, reward, terminated, truncated, info = self.env.step(action[:, :2].cpu().numpy())
                terminated, truncated = self.learner_ends(terminated, truncated)
                task_reward = info.get("task_reward", reward)
                buf["task_rewards"][t] = torch.from_numpy(task_reward).float()
                buf["rewards"][t] = torch.from_numpy(reward).float()
                buf["terminated"][t] = torch.from_numpy(terminated)
                buf["truncated"][t] = torch.from_numpy(truncated)
                done_np = terminated | truncated
                done = torch.from_numpy(done_np).to(self.device)
                next_agent, next_zones, next_mask = self._task_tensors(obs)
                final_agent, final_zones, final_mask = next_agent, next_zones, next_mask
                if done_np.any():  # s′ of an ended episode is its final observation, not the reset one
                    rows_np = np.flatnonzero(done_np)
                    fa, fz, fm = self._task_tensors(final_observations(info, rows_np))
                    idx = torch.from_numpy(rows_np).to(self.device)
                    final_agent, final_zones = next_agent.clone(), next_zones.clone()
                    final_agent[idx], final_zones[idx] = fa, fz
                    if fm is not None and final_mask is not None:
                        final_mask = final_mask.clone()
                        final_mask[idx] = fm
                    if truncated.any():  # bootstrap both levels from the episode's own final observation
                        cut = torch.from_numpy(np.flatnonzero(truncated)).to(self.device)
                        fa, fz = final_agent[cut], final_zones[cut]
                        buf["next_values"][t, cut] = low(torch.cat([fa, context[cut]], dim=-1), fz).value
                        h_mask = None if final_mask is None else final_mask[cut]  # the final observation's goals
                        buf["high_final_values"][t, cut] = self.high(fa, fz, h_mask)[1]
                if self.discriminator is not None:
                    buf["next_agent"][t], buf["next_zones"][t] = final_agent, final_zones
                ended = hierarchy.advance(action, done, self.env, gen)
                buf["rewards"][t] = hierarchy.low_reward(buf["rewards"][t], agent, final_agent, ended)
                lengths.append(hierarchy.last_lengths)
                self._tally_episodes(task_reward, done_np, info, finished)
                self.obs = obs
                agent, zones, mask = next_agent, next_zones, next_mask
            # The low level's next value is the value at the next step (under the skill then in
            # force); after the rollout's last step, under the skill in force now.
            t_end = cfg.rollout_length
            last_low = low(torch.cat([agent, hierarchy.context(self.obs)], dim=-1), zones).value
            not_cut = ~buf["truncated"]
            shifted = torch.cat([buf["values"][1:], last_low[None]])
            buf["next_values"][:t_end] = torch.where(not_cut, shifted, buf["next_values"][:t_end])
            self.high_last_values = self.high(agent, zones, mask)[1]
        self.frames += cfg.steps_per_update
        ended_lengths = torch.cat(lengths) if lengths else torch.zeros(0)
        return episode_summary(finished) | {
            "policy_std": float(std_sum) / cfg.rollout_length,
            "decisions": int(buf["decide"].sum()),
            "segment_length": float(ended_lengths.float().mean()) if len(ended_lengths) else math.nan,
        }

    # -------------------------------------------------------------------- update
    def update(self) -> dict:
        row = {f"high_{k}": v for k, v in self._update_high().items()}
        advantages, returns = self.low_level_targets()
        row.update(self._policy_update(advantages, returns))
        if self.discriminator is not None:
            row.update(self._train_discriminator())
        self.updates += 1
        return row

    def _policy_inputs(self, flat: dict[str, torch.Tensor], idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The low level sees the task observation and its skill or goal."""
        return torch.cat([flat["agent"][idx], flat["context"][idx]], dim=-1), flat["zones"][idx]

    def low_level_targets(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The low level's (advantages, returns) [T, B]: GAE on its rewards (DIAYN: plus the
        diversity reward), cut at episode ends only: a skill or goal boundary is not terminal."""
        buf, cfg = self.buf, self.config
        rewards = buf["rewards"]
        if self.discriminator is not None:
            rewards = rewards + self._diayn_rewards()[0]
        return gae(
            rewards, buf["values"], buf["next_values"], buf["terminated"], buf["truncated"], cfg.gamma, cfg.gae_lambda
        )

    def _update_high(self) -> dict:
        """PPO on the rollout's decisions (updated before the low level, SPEC §9)."""
        buf, high = self.buf, self.high
        settings = self.config.high
        advantages, returns = decision_gae(
            buf["task_rewards"],
            buf["decide"],
            buf["high_values"],
            buf["high_final_values"],
            self.high_last_values,
            buf["terminated"],
            buf["truncated"],
            settings.gamma,
            settings.gae_lambda,
        )
        where = buf["decide"]
        if not where.any():
            return {}
        picked = {k: buf[k][where] for k in ("agent", "zones", "high_actions", "high_logp", "high_values")} | (
            {"goal_mask": buf["goal_mask"][where]} if "goal_mask" in buf else {}
        )

        def evaluate(idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
            mask = picked["goal_mask"][idx] if "goal_mask" in picked else None
            dist, value = high(picked["agent"][idx], picked["zones"][idx], mask)
            if isinstance(dist, torch.distributions.Independent):  # xy-goals: per goal coordinate
                entropy = reduce_entropy(dist.base_dist.entropy(), self.config.entropy)
            else:
                entropy = dist.entropy()
            return _log_prob(dist, picked["high_actions"][idx]), entropy, value, None

        return ppo_epochs(
            evaluate,
            picked["high_logp"],
            picked["high_values"],
            advantages[where],
            returns[where],
            settings,
            self.high_optimizer,
            high.parameters(),
            self.generator,
        )

    def _skills_of_rollout(self) -> torch.Tensor:
        """[T, B] the skill in force at every step (the low level's one-hot context)."""
        return self.buf["context"].argmax(dim=-1)

    def _diayn_rewards(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The diversity reward α(log q(z | s′) − log p(z)) [T, B] under the discriminator as it
        acted (it is trained after the low level), 0 on every episode's final step, and p: the
        empirical distribution of the skills in the rollout's segments (its decisions, and the
        skills running when it began)."""
        buf, disc = self.buf, self.discriminator
        assert disc is not None
        skills = self._skills_of_rollout()
        picked = torch.cat([skills[0][~buf["decide"][0]], buf["high_actions"][buf["decide"]][:, 0].long()])
        prior = torch.bincount(picked, minlength=self.config.skills).float()
        prior = prior / prior.sum()
        n = self.config.steps_per_update
        with torch.no_grad():
            logits = disc(buf["next_agent"].reshape(n, -1), buf["next_zones"].reshape(n, *buf["next_zones"].shape[2:]))
        bonus = diayn_bonus(logits, skills.reshape(n), prior, self.config.diayn_alpha).reshape(skills.shape)
        # 0 on an episode's final step (the reference multiplies it by the mask of not done).
        ended = buf["terminated"] | buf["truncated"]
        return bonus.masked_fill(ended, 0.0), prior

    def _train_discriminator(self) -> dict:
        """One epoch of cross-entropy on (s′, z), in the low level's minibatches."""
        buf, disc = self.buf, self.discriminator
        assert disc is not None
        n, size = self.config.steps_per_update, self.config.minibatch_size
        agent = buf["next_agent"].reshape(n, -1)
        zones = buf["next_zones"].reshape(n, *buf["next_zones"].shape[2:])
        skills = self._skills_of_rollout().reshape(n)
        order = torch.randperm(n, generator=self.generator, device=self.device)
        losses, correct = [], 0.0
        for lo in range(0, n - size + 1, size):
            idx = order[lo : lo + size]
            logits = disc(agent[idx], zones[idx])
            loss = F.cross_entropy(logits, skills[idx])
            self.discriminator_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.discriminator_optimizer.step()
            losses.append(loss.item())
            correct += float((logits.argmax(-1) == skills[idx]).float().mean())
        return {"discriminator_loss": float(np.mean(losses)), "discriminator_accuracy": correct / max(len(losses), 1)}

    def acting_policy(self, env: TaskVectorEnv, seed: int) -> HierarchicalPolicy:
        """Both levels' current weights (copies) sampling in ``env``."""
        high, low = copy.deepcopy(self.high), copy.deepcopy(self.model)
        return HierarchicalPolicy(self.controller, high, low, self.config, env, seed)

    # --------------------------------------------------------------- checkpoints
    def state(self) -> dict:
        data = super().state()
        data["high_model"] = self.high.state_dict()
        data["high_optimizer"] = self.high_optimizer.state_dict()
        data["hierarchy"] = self.hierarchy.state_dict()
        if self.discriminator is not None:
            data["discriminator"] = self.discriminator.state_dict()
            data["discriminator_optimizer"] = self.discriminator_optimizer.state_dict()
        return data

    def load_state(self, data: dict) -> None:
        super().load_state(data)
        self.high.load_state_dict(data["high_model"])
        self.high_optimizer.load_state_dict(data["high_optimizer"])
        self.hierarchy.load_state_dict(data["hierarchy"])
        if self.discriminator is not None:
            self.discriminator.load_state_dict(data["discriminator"])
            self.discriminator_optimizer.load_state_dict(data["discriminator_optimizer"])

    @property
    def parameter_count(self) -> int:
        """Both levels' (and the discriminator's) parameters."""
        modules: list[nn.Module] = [self.model, self.high] + ([self.discriminator] if self.discriminator else [])
        return sum(p.numel() for m in modules for p in m.parameters())

    def resolved_config(self) -> dict:
        resolved = super().resolved_config()
        resolved["network"]["parameters_per_level"] = {
            "high": sum(p.numel() for p in self.high.parameters()),
            "low": sum(p.numel() for p in self.model.parameters()),
        } | ({"discriminator": sum(p.numel() for p in self.discriminator.parameters())} if self.discriminator else {})
        return resolved


# ------------------------------------------------------------------------------------ evaluation
class HierarchicalPolicy:
    """A hierarchical checkpoint as a policy for ``envs.play_episodes``: both levels sampled (the
    paper evaluates stochastically) from one seeded generator; it acts in the env that
    ``rl.training.make_env(task, n, controller, evaluation=True)`` builds."""

    def __init__(
        self,
        controller: str,
        high: HighLevelNetwork,
        low: nn.Module,
        config: PPOConfig,
        env: TaskVectorEnv,
        seed: int = 0,
        high_level: str = "learned",
    ) -> None:
        if high_level not in HIGH_LEVEL_RULES:
            raise ConfigError(f"unknown high level {high_level!r}; choose one of {', '.join(HIGH_LEVEL_RULES)}")
        method = hierarchy_class(controller)
        if high_level != "learned" and method is not ZoneGoals:
            raise ConfigError(f"a rule can stand in for a Zone-goals agent's high level only, not {controller}'s")
        self.hierarchy = method(high.eval(), low.eval(), config, env.num_envs)
        self.hierarchy.high_level = high_level
        self.hierarchy.check_env(env)
        self.device = self.hierarchy.device
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed))
        self._action: torch.Tensor | None = None
        # Only each env's first episode is recorded: no episode end needs a fresh segment here.
        self._no_ends = torch.zeros(env.num_envs, dtype=torch.bool, device=self.device)

    def __call__(self, obs: dict[str, np.ndarray], env: TaskVectorEnv) -> np.ndarray:
        hierarchy, dev = self.hierarchy, self.device
        with torch.inference_mode():
            agent = torch.from_numpy(np.ascontiguousarray(obs["agent"])).to(dev)
            zones = torch.from_numpy(np.ascontiguousarray(obs["zones"])).to(dev)
            mask = torch.from_numpy(obs["goal_mask"].astype(bool)).to(dev) if "goal_mask" in obs else None
            due = hierarchy.due()
            if due.any():
                _, _, _, new_obs = hierarchy.decide(due.nonzero().squeeze(1), agent, zones, mask, env, self.generator)
                if new_obs is not None:
                    obs = new_obs
            low_in = torch.cat([agent, hierarchy.context(obs)], dim=-1)
            mean, std, _, _ = hierarchy.low(low_in, zones)
            self._action = mean + std * torch.randn(mean.shape, generator=self.generator, device=dev)
            return self._action[:, :2].cpu().numpy()

    def observe(self, info: dict[str, Any], env: TaskVectorEnv, live: np.ndarray) -> None:
        """After each step: the segments' clocks and options' terminations move on. (Only each
        env's first episode is recorded, so an ended one needs no fresh segment here.)"""
        if self._action is not None:
            with torch.inference_mode():
                self.hierarchy.advance(self._action, self._no_ends, env, self.generator)


def load_hierarchy(
    path: str | Path, task: str, device: str = "auto"
) -> tuple[str, HighLevelNetwork, nn.Module, PPOConfig, dict]:
    """(controller, high level, low level, configuration, metadata) of a hierarchical checkpoint
    trained on ``task``; another task's, or a flat one, is refused."""
    return hierarchy_from_checkpoint(load_checkpoint(path, task=task), path, device)


def hierarchy_from_checkpoint(
    data: dict, path: str | Path, device: str = "auto"
) -> tuple[str, HighLevelNetwork, nn.Module, PPOConfig, dict]:
    """:func:`load_hierarchy` of a checkpoint already read (``path`` names it in errors)."""
    controller = data.get("controller", "flat")
    if controller not in HRL_CONTROLLERS:
        raise CheckpointError(
            f"{path} holds a {controller} policy, not a hierarchical agent: load it with rl.load_policy"
        )
    config = config_from_dict(data["config"])
    high, low, _ = build_levels(controller, config, data["agent_dim"], data["zone_dim"])
    load_weights(high, data["high_model"], path, "high-level")
    load_weights(low, data["model"], path, "low-level")
    dev = resolve_device(device)
    meta = {k: data[k] for k in ("task", "preset", "seed", "frames")}
    meta |= {"network": config.network, "controller": controller}
    return controller, high.to(dev), low.to(dev), config, meta
