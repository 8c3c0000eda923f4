"""PPO's pieces as functions: GAE, the clipped policy loss, the value losses (PPO and PPO-VD).

Shapes: T = steps per env in the rollout, B = envs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Protocol

import numpy as np
import torch

__all__ = ["LevelSettings", "gae", "gaussian_nll", "policy_loss", "ppo_epochs", "value_loss"]


class LevelSettings(Protocol):
    """What one PPO learner's update reads (a :class:`~rl.config.PPOConfig`, or a hierarchical
    agent's :class:`~rl.config.HighLevelConfig`)."""

    @property
    def epochs(self) -> int: ...
    @property
    def minibatch_size(self) -> int: ...
    @property
    def clip_epsilon(self) -> float: ...
    @property
    def value_coef(self) -> float: ...
    @property
    def entropy_coef(self) -> float: ...
    @property
    def max_grad_norm(self) -> float: ...
    @property
    def normalize_advantages(self) -> bool: ...
    @property
    def clip_value(self) -> bool: ...


Evaluate = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]]
"""``evaluate(idx) -> (log-probabilities, entropies, values, value stds or None)`` [M] of the
minibatch of samples ``idx`` under the current parameters."""


def ppo_epochs(
    evaluate: Evaluate,
    old_logp: torch.Tensor,
    old_values: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    settings: LevelSettings,
    optimizer: torch.optim.Optimizer,
    parameters: Iterable[torch.nn.Parameter],
    generator: torch.Generator,
) -> dict[str, float]:
    """PPO's update on a batch of n samples ([n] tensors): ``settings.epochs`` passes, each
    shuffled and cut into minibatches of ``settings.minibatch_size``; every minibatch is used,
    the last, smaller one too (the reference's ``range(0, n, size)``). Returns the means of the
    losses, entropy, approximate KL and clip fraction over the gradient steps.

    The loss of a minibatch is the reference's: policy loss + value_coef · value loss −
    entropy_coef · mean entropy, where ``evaluate`` gives each sample's entropy already reduced
    over the action dimensions as the learner chose (the reference: their mean)."""
    n, size = old_logp.shape[0], settings.minibatch_size
    parameters = list(parameters)
    starts = range(0, n, size)
    stats: dict[str, list[float]] = {
        k: [] for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "value_std_mean")
    }
    for _ in range(settings.epochs):
        order = torch.randperm(n, generator=generator, device=old_logp.device)
        for lo in starts:
            idx = order[lo : lo + size]
            new_logp, entropies, value, value_std = evaluate(idx)
            adv = advantages[idx]
            if settings.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            p_loss, clip_fraction = policy_loss(new_logp, old_logp[idx], adv, settings.clip_epsilon)
            old_value = old_values[idx] if settings.clip_value else None
            v_loss = value_loss(value, value_std, returns[idx], old_value, settings.clip_epsilon)
            entropy = entropies.mean()
            loss = p_loss + settings.value_coef * v_loss - settings.entropy_coef * entropy
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(parameters, settings.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                stats["policy_loss"].append(p_loss.item())
                stats["value_loss"].append(v_loss.item())
                stats["entropy"].append(entropy.item())
                stats["approx_kl"].append((old_logp[idx] - new_logp).mean().item())
                stats["clip_fraction"].append(clip_fraction.item())
                if value_std is not None:
                    stats["value_std_mean"].append(value_std.mean().item())
    return {k: float(np.mean(v)) for k, v in stats.items() if v}


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over [T, B] tensors -> (advantages, returns).

    ``next_values[t]`` is V(s_{t+1}) of the state the step led to: at a truncation that is the
    episode's final observation, not the reset one, so a time-limit end bootstraps (it is not
    terminal); at a termination it is ignored. Advantages never flow across an episode end.
    """
    not_terminal = 1.0 - terminated.to(rewards.dtype)
    continues = 1.0 - (terminated | truncated).to(rewards.dtype)
    deltas = rewards + gamma * next_values * not_terminal - values
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * lam * continues[t] * running
        advantages[t] = running
    return advantages, advantages + values


def policy_loss(
    new_logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor, clip_epsilon: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """PPO's clipped surrogate (to minimise) and the fraction of samples clipped."""
    ratio = (new_logp - old_logp).exp()
    unclipped = ratio * advantages
    clipped = ratio.clamp(1 - clip_epsilon, 1 + clip_epsilon) * advantages
    loss = -torch.minimum(unclipped, clipped).mean()
    clip_fraction = ((ratio - 1).abs() > clip_epsilon).float().mean()
    return loss, clip_fraction


def gaussian_nll(mean: torch.Tensor, std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of ``target`` under N(mean, std²), without the constant:
    0.5·log σ² + (target − mean)² / (2σ²) — PPO-VD's value loss."""
    return _nll_terms(mean, std, target).mean()


def _nll_terms(mean: torch.Tensor, std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    var = std.square()
    return 0.5 * (var.log() + (target - mean).square() / var)


def value_loss(
    value: torch.Tensor,
    value_std: torch.Tensor | None,
    target: torch.Tensor,
    old_value: torch.Tensor | None = None,
    clip_epsilon: float = 0.2,
) -> torch.Tensor:
    """The critic's loss on [M] tensors: (V − target)² (the reference's, no factor ½), or PPO-VD's
    Gaussian NLL when ``value_std`` is given. With ``old_value`` (the rollout's V), the update is
    clipped as in the reference: V_clip = old + clamp(V − old, ±ε), and the larger (pessimistic)
    of the clipped and unclipped losses counts, so the value cannot move far from the rollout's
    in one update (the reference clips PPO's critic, not PPO-VD's)."""

    def loss(v: torch.Tensor) -> torch.Tensor:
        return (v - target).square() if value_std is None else _nll_terms(v, value_std, target)

    if old_value is None:
        return loss(value).mean()
    clipped = old_value + (value - old_value).clamp(-clip_epsilon, clip_epsilon)
    return torch.maximum(loss(value), loss(clipped)).mean()
