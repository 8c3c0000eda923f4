"""PPO's pieces as functions: GAE, the clipped policy loss, the value losses (PPO and PPO-VD).

Shapes: T = steps per env in the rollout, B = envs.
"""

from __future__ import annotations

import torch

__all__ = ["gae", "gaussian_nll", "policy_loss", "value_loss"]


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
    """The critic's loss on [M] tensors: 0.5·(V − target)², or PPO-VD's Gaussian NLL when
    ``value_std`` is given. With ``old_value`` (the rollout's V), the update is clipped as in the
    reference: V_clip = old + clamp(V − old, ±ε), and the larger (pessimistic) of the clipped and
    unclipped losses counts, so the value cannot move far from the rollout's in one update."""

    def loss(v: torch.Tensor) -> torch.Tensor:
        return 0.5 * (v - target).square() if value_std is None else _nll_terms(v, value_std, target)

    if old_value is None:
        return loss(value).mean()
    clipped = old_value + (value - old_value).clamp(-clip_epsilon, clip_epsilon)
    return torch.maximum(loss(value), loss(clipped)).mean()
