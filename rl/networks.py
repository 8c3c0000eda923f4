"""The order-invariant actor-critic of the paper (§3.1, appendix): Deep-Set encoder, Gaussian
policy, and a critic that predicts a value or (PPO-VD) a mean and a standard deviation.

Shapes: B = batch, N = zones, d = zone features; observations are {"agent": [B, 8],
"zones": [B, N, d]}.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["ActorCritic", "OrderInvariantEncoder"]


class OrderInvariantEncoder(nn.Module):
    """w1 = mean_i f(concat(x, z_i)) with f a two-hidden-layer MLP; w2 = g(concat(w1, x)), g linear
    (followed by a ReLU, as every layer here).

    The mean over zones makes the output invariant to the order of the zone rows.
    """

    def __init__(self, agent_dim: int, zone_dim: int, hidden: int) -> None:
        super().__init__()
        # f's first layer on concat(x, z_i) is W_x x + W_z z_i + b: the agent's half is computed
        # once per observation instead of once per zone, and no [B, N, 8 + d] copy is made.
        self.f_agent = nn.Linear(agent_dim, hidden)
        self.f_zone = nn.Linear(zone_dim, hidden, bias=False)
        self.f_hidden = nn.Linear(hidden, hidden)
        self.g = nn.Linear(hidden + agent_dim, hidden)
        self.out_dim = hidden

    def forward(self, agent: torch.Tensor, zones: torch.Tensor) -> torch.Tensor:
        """[B, 8], [B, N, d] -> [B, hidden]."""
        h = F.relu(self.f_zone(zones) + self.f_agent(agent).unsqueeze(1))
        pooled = F.relu(self.f_hidden(h)).mean(dim=1)
        return F.relu(self.g(torch.cat([pooled, agent], dim=-1)))


class ActorCritic(nn.Module):
    """Gaussian actor (state-independent log std) and critic on one shared encoder."""

    def __init__(
        self,
        agent_dim: int,
        zone_dim: int,
        action_dim: int = 2,
        hidden: int = 64,
        value_distribution: bool = False,
        init_log_std: float = -0.5,
    ) -> None:
        super().__init__()
        self.encoder = OrderInvariantEncoder(agent_dim, zone_dim, hidden)
        self.actor = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, action_dim))
        self.value_distribution = value_distribution
        self.critic = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2 if value_distribution else 1)
        )
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def forward(
        self, agent: torch.Tensor, zones: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """-> (action mean [B, A], value mean [B], value std [B] or None)."""
        h = self.encoder(agent, zones)
        critic = self.critic(h)
        if self.value_distribution:
            return self.actor(h), critic[:, 0], F.softplus(critic[:, 1]) + 1e-3
        return self.actor(h), critic[:, 0], None

    def distribution(self, mean: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))
