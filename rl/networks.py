"""The order-invariant actor-critics: the paper's reference network (SPEC §8) and a small one.

Both see observations {"agent": [B, 8], "zones": [B, N, d]} (B = batch, N = zones, d = zone
features), are invariant to the order of the zone rows, and return :class:`Outputs`: the Gaussian
policy's mean and standard deviation and the critic's value (PPO-VD: its mean and std).

* ``paper`` (:class:`PaperActorCritic`, the reference ``ZoneEnvModel``): per zone
  f(concat(x, z_i)) = Linear-ReLU-Linear-ReLU-Linear, mean over zones, g = one Linear on
  concat(x, mean); actor Linear-ReLU then heads mean = 2·(sigmoid − 0.5), std = sigmoid + 1e-3;
  critic Linear-ReLU-Linear. Width 185 for flat PPO (≈177 k parameters on PointTSP). With
  ``heads="free"`` its policy heads are the small network's instead (a study option).
* ``small`` (:class:`SmallActorCritic`): the toolkit's earlier CPU-budget network, width 64,
  ReLU after g, linear mean and a state-independent log std.
"""

from __future__ import annotations

from typing import Any, NamedTuple, TypeVar

import torch
from torch import nn
from torch.nn import functional as F

ModuleT = TypeVar("ModuleT", bound=nn.Module)

__all__ = [
    "HEADS",
    "NETWORKS",
    "ActorCritic",
    "OrderInvariantEncoder",
    "Outputs",
    "PaperActorCritic",
    "PaperEncoder",
    "SmallActorCritic",
    "build_network",
    "default_width",
    "reference_init",
]


class Outputs(NamedTuple):
    """What an actor-critic returns for a batch ([B, A] action tensors, [B] values)."""

    mean: torch.Tensor
    std: torch.Tensor
    value: torch.Tensor
    value_std: torch.Tensor | None
    """PPO-VD only: the critic's standard deviation of the return."""


def _gaussian(mean: torch.Tensor, std: torch.Tensor) -> torch.distributions.Normal:
    """The policy's distribution: independent Normals per action dimension (samples unsquashed)."""
    return torch.distributions.Normal(mean, std)


def _outputs(mean: torch.Tensor, std: torch.Tensor, critic: torch.Tensor, beta: float) -> Outputs:
    """Outputs from the critic's [B, 1] (value) or [B, 2] (PPO-VD: mean, softplus std) head;
    ``beta``: the softplus's β (the reference's 0.3)."""
    value_std = F.softplus(critic[:, 1], beta=beta) + 1e-3 if critic.shape[1] == 2 else None
    return Outputs(mean, std, critic[:, 0], value_std)


def _unit_rows(weight: torch.Tensor) -> None:
    """Weights N(0, 1), each row then scaled to unit L2 norm (in place)."""
    weight.normal_(0.0, 1.0)
    weight /= weight.square().sum(dim=1, keepdim=True).sqrt()


def reference_init(module: ModuleT) -> ModuleT:
    """The reference's ``init_params`` on every Linear of ``module``: weights N(0, 1) with each row
    scaled to unit norm, biases 0.

    A module's ``split_layers`` names pairs of Linears that stand for one Linear of the reference
    on a concatenation, split so that each half is computed once where it can be (f's first layer
    on concat(x, z_i) is f_agent(x) + f_zone(z_i)); each pair is initialised as that one Linear:
    every row unit-norm over both halves."""
    with torch.no_grad():
        for layer in module.modules():
            if isinstance(layer, nn.Linear):
                _unit_rows(layer.weight)
                if layer.bias is not None:
                    layer.bias.zero_()
        for owner in module.modules():
            for first, second in getattr(owner, "split_layers", ()):
                a, b = getattr(owner, first).weight, getattr(owner, second).weight
                joint = torch.cat([a, b], dim=1)
                _unit_rows(joint)
                a.copy_(joint[:, : a.shape[1]])
                b.copy_(joint[:, a.shape[1] :])
    return module


class OrderInvariantEncoder(nn.Module):
    """The small network's encoder: w1 = mean_i f(concat(x, z_i)), f two hidden ReLU layers;
    w2 = ReLU(g(concat(w1, x))). The mean over zones makes it invariant to the zones' order."""

    split_layers = (("f_agent", "f_zone"),)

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


class SmallActorCritic(nn.Module):
    """The small network: Gaussian actor with a state-independent log std, critic, one encoder."""

    def __init__(
        self,
        agent_dim: int,
        zone_dim: int,
        action_dim: int = 2,
        hidden: int = 64,
        value_distribution: bool = False,
        init_log_std: float = -0.5,
        value_std_beta: float = 0.3,
    ) -> None:
        super().__init__()
        self.value_std_beta = value_std_beta
        self.encoder = OrderInvariantEncoder(agent_dim, zone_dim, hidden)
        self.actor = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, action_dim))
        self.value_distribution = value_distribution
        self.critic = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2 if value_distribution else 1)
        )
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def forward(self, agent: torch.Tensor, zones: torch.Tensor) -> Outputs:
        h = self.encoder(agent, zones)
        critic = self.critic(h)
        mean = self.actor(h)
        std = self.log_std.exp().expand_as(mean)
        return _outputs(mean, std, critic, self.value_std_beta)

    distribution = staticmethod(_gaussian)


ActorCritic = SmallActorCritic
"""The name checkpoints of the small network were written under."""


class PaperEncoder(nn.Module):
    """SPEC §8's order-invariant encoder: per zone f(concat(x, z_i)) = Linear-ReLU-Linear-ReLU-
    Linear, the mean over zones, then g = one Linear on concat(x, mean) (no activation).

    On its own it is the DIAYN discriminator's encoder; :class:`PaperActorCritic` extends it.
    f's first layer on concat(x, z_i) splits into W_x x (once per observation) + W_z z_i, and f's
    last layer, being linear, is applied after the (linear) mean: mean_i(W h_i + b) =
    W mean_i(h_i) + b, once per observation instead of N times (about 40 % of the FLOPs at N = 15).
    """

    split_layers = (("f_agent", "f_zone"),)

    def __init__(self, agent_dim: int, zone_dim: int, hidden: int) -> None:
        super().__init__()
        self.f_agent = nn.Linear(agent_dim, hidden)
        self.f_zone = nn.Linear(zone_dim, hidden, bias=False)
        self.f_hidden = nn.Linear(hidden, hidden)
        self.f_out = nn.Linear(hidden, hidden)
        self.g = nn.Linear(agent_dim + hidden, hidden)

    def pool(self, agent: torch.Tensor, zones: torch.Tensor) -> torch.Tensor:
        """[B, 8], [B, N, d] -> [B, h]: the mean over zones of f's second hidden layer (f's last,
        linear, layer comes after the mean)."""
        h = F.relu(self.f_zone(zones) + self.f_agent(agent).unsqueeze(1))  # [B, N, h]
        return F.relu(self.f_hidden(h)).mean(dim=1)

    def embed(self, agent: torch.Tensor, zones: torch.Tensor) -> torch.Tensor:
        """[B, 8], [B, N, d] -> [B, h]: the embedding g(concat(x, mean_i f(x, z_i)))."""
        return self.g(torch.cat([agent, self.f_out(self.pool(agent, zones))], dim=-1))


class PaperActorCritic(PaperEncoder):
    """The paper's reference network (SPEC §8), computed with fewer FLOPs but the same function.

    Besides the encoder's two rewrites (:class:`PaperEncoder`), one more, exact in real arithmetic
    (a test checks outputs and gradients against a literal layer-by-layer implementation):
    from the pooled features to the actor's and critic's hidden layers, three linear maps follow
    each other with no activation between them: f's last layer, g, and the hidden layers' own
    Linear (actor and critic side by side). Their product is one Linear on concat(x, pooled), of
    width 2h, formed from the weights on every call (a few h³ FLOPs, independent of the batch):
    one batch matrix product instead of four, about half the FLOPs of this part, forward and
    backward. Gradients reach every original weight through the product, so the parameters, the
    optimiser and the checkpoints are those of the reference.

    ``heads``: ``reference`` (mean = 2·(sigmoid − 0.5), std = sigmoid + 1e-3), ``free`` (a linear
    mean, a state-independent log std) or ``none`` (no policy heads: a hierarchical level puts
    its own decision head on :meth:`features`).
    """

    def __init__(
        self,
        agent_dim: int,
        zone_dim: int,
        action_dim: int = 2,
        hidden: int = 185,
        value_distribution: bool = False,
        heads: str = "reference",
        init_log_std: float = -0.5,
        value_std_beta: float = 0.3,
    ) -> None:
        super().__init__(agent_dim, zone_dim, hidden)
        self.value_std_beta = value_std_beta
        if heads not in (*HEADS, "none"):
            raise ValueError(f"unknown heads {heads!r}; choose one of {', '.join(HEADS)}")
        self.actor_hidden = nn.Linear(hidden, hidden)
        self.heads = heads
        if heads != "none":
            self.actor_mean = nn.Linear(hidden, action_dim)
        if heads == "reference":
            self.actor_std = nn.Linear(hidden, action_dim)
        elif heads == "free":  # a linear mean and a state-independent log std, as the small network's
            self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))
        self.critic_hidden = nn.Linear(hidden, hidden)
        self.critic_out = nn.Linear(hidden, 2 if value_distribution else 1)
        self.value_distribution = value_distribution
        self._inference_product: tuple[tuple[Any, ...], tuple[torch.Tensor, torch.Tensor]] | None = None

    def _product_factors(self) -> tuple[torch.Tensor, ...]:
        return (self.g.weight, self.g.bias, self.f_out.weight, self.f_out.bias, self.actor_hidden.weight,
                self.actor_hidden.bias, self.critic_hidden.weight, self.critic_hidden.bias)  # fmt: skip

    def hidden_input(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(K, k) with concat(actor_hidden(w), critic_hidden(w)) = concat(x, pooled) Kᵀ + k for
        w = g(concat(x, f_out(pooled))): the product of the three linear maps.

        Without gradients (acting, evaluating) the product is kept until a factor changes: an
        optimiser step, a ``load_state_dict`` or any in-place write to a parameter bumps its
        version (a write through ``.data`` or a numpy view does not: call :meth:`forget_product`
        after one). With one observation a step, forming the product (a few h³ FLOPs) would cost
        more than the network. Under autocast or a torch.func transform it is formed every call."""
        if torch.is_grad_enabled() or any(torch.is_autocast_enabled(d) for d in _AUTOCAST_DEVICES):
            self._inference_product = None
            return self._hidden_input()
        try:
            key = tuple((id(t), t.data_ptr(), t._version, t.dtype, t.device) for t in self._product_factors())
        except RuntimeError:  # tensors without storage (vmap, functional_call): nothing to key on
            return self._hidden_input()
        if self._inference_product is None or self._inference_product[0] != key:
            self._inference_product = (key, self._hidden_input())
        return self._inference_product[1]

    def forget_product(self) -> None:
        """Drop the kept product (after writing weights in a way their versions do not see)."""
        self._inference_product = None

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        return {**state, "_inference_product": None}  # a copy or a pickle forms its own

    def _hidden_input(self) -> tuple[torch.Tensor, torch.Tensor]:
        agent_dim = self.f_agent.in_features
        g_agent, g_pooled = self.g.weight[:, :agent_dim], self.g.weight[:, agent_dim:]
        both = torch.cat([self.actor_hidden.weight, self.critic_hidden.weight])  # [2h, h]
        weight = both @ torch.cat([g_agent, g_pooled @ self.f_out.weight], dim=1)  # [2h, 8 + h]
        bias = both @ (g_pooled @ self.f_out.bias + self.g.bias) + torch.cat(
            [self.actor_hidden.bias, self.critic_hidden.bias]
        )
        return weight, bias

    def features(self, agent: torch.Tensor, zones: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, 8], [B, N, d] -> (actor's hidden layer, critic's hidden layer), each [B, h]."""
        hidden = F.relu(F.linear(torch.cat([agent, self.pool(agent, zones)], dim=-1), *self.hidden_input()))
        a, c = hidden.split(self.actor_hidden.out_features, dim=-1)
        return a, c

    def gaussian(self, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The policy's (mean, std) [B, A] from the actor's hidden layer."""
        if self.heads == "reference":
            return 2.0 * (torch.sigmoid(self.actor_mean(a)) - 0.5), torch.sigmoid(self.actor_std(a)) + 1e-3
        if self.heads == "free":
            mean = self.actor_mean(a)
            return mean, self.log_std.exp().expand_as(mean)
        raise RuntimeError("a network built with heads='none' has no Gaussian policy")

    def forward(self, agent: torch.Tensor, zones: torch.Tensor) -> Outputs:
        a, c = self.features(agent, zones)
        mean, std = self.gaussian(a)
        return _outputs(mean, std, self.critic_out(c), self.value_std_beta)

    distribution = staticmethod(_gaussian)


NETWORKS = ("paper", "small")
HEADS = ("reference", "free")
_AUTOCAST_DEVICES = ("cpu", "cuda")
"""Where autocast may change the product's dtype (it is then formed on every call)."""
_WIDTHS = {"paper": 185, "small": 64}


def default_width(network: str) -> int:
    """The width a network has unless told otherwise (paper: SPEC §8's flat PPO, 185)."""
    return _WIDTHS[network]


def build_network(
    network: str,
    agent_dim: int,
    zone_dim: int,
    *,
    hidden: int | None = None,
    heads: str | None = None,
    value_distribution: bool = False,
    init_log_std: float = -0.5,
    action_dim: int = 2,
    value_std_beta: float = 0.3,
    init: str = "pytorch",
) -> PaperActorCritic | SmallActorCritic:
    """The actor-critic named ``network`` (``paper`` or ``small``). ``heads``: None for the
    network's own (paper: reference, small: free); ``init_log_std`` is free heads' start;
    ``init``: ``reference`` (:func:`reference_init`) or ``pytorch`` (PyTorch's default)."""
    if init not in ("reference", "pytorch"):
        raise ValueError(f"unknown init {init!r}; choose reference or pytorch")
    if network not in NETWORKS:
        raise ValueError(f"unknown network {network!r}; choose one of {', '.join(NETWORKS)}")
    width = default_width(network) if hidden is None else hidden
    model: PaperActorCritic | SmallActorCritic
    if network == "paper":
        model = PaperActorCritic(
            agent_dim,
            zone_dim,
            action_dim,
            width,
            value_distribution,
            heads or "reference",
            init_log_std,
            value_std_beta,
        )
    else:
        if heads not in (None, "free"):
            raise ValueError(f"the small network has free heads only, not {heads!r}")
        model = SmallActorCritic(
            agent_dim, zone_dim, action_dim, width, value_distribution, init_log_std, value_std_beta
        )
    return reference_init(model) if init == "reference" else model
