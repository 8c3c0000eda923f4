"""The paper's network (SPEC §8) against a literal, layer-by-layer implementation of it, its heads,
its size, and the reference's value clipping by hand."""

import copy
import dataclasses
import math

import pytest
import torch
from torch import nn
from torch.nn import functional as F

from combrl.rl import ConfigError, PaperActorCritic, PPOConfig, build_network, config_from_dict, value_loss


class LiteralReference(nn.Module):
    """SPEC §8 as written, no rewriting: f(concat(x, z_i)) = Linear-ReLU-Linear-ReLU-Linear per
    zone, mean over zones, g = Linear on concat(x, mean); actor Linear-ReLU then the two heads;
    critic Linear-ReLU-Linear."""

    def __init__(self, agent_dim: int, zone_dim: int, hidden: int, value_distribution: bool = False):
        super().__init__()
        self.f = nn.Sequential(
            nn.Linear(agent_dim + zone_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden),
        )  # fmt: skip
        self.g = nn.Linear(agent_dim + hidden, hidden)
        self.actor = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU())
        self.mean_head = nn.Linear(hidden, 2)
        self.std_head = nn.Linear(hidden, 2)
        self.critic = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2 if value_distribution else 1)
        )
        self.value_distribution = value_distribution

    def forward(self, agent, zones):
        n = zones.shape[1]
        per_zone = self.f(torch.cat([agent.unsqueeze(1).expand(-1, n, -1), zones], dim=-1))
        w = self.g(torch.cat([agent, per_zone.mean(dim=1)], dim=-1))
        a = self.actor(w)
        mean = 2 * (torch.sigmoid(self.mean_head(a)) - 0.5)
        std = torch.sigmoid(self.std_head(a)) + 1e-3
        critic = self.critic(w)
        # The reference's nn.Softplus(beta=0.3) on the std head, + 1e-3.
        value_std = F.softplus(critic[:, 1], beta=0.3) + 1e-3 if self.value_distribution else None
        return mean, std, critic[:, 0], value_std

    def copy_into(self, net: PaperActorCritic) -> None:
        """Give ``net`` this network's weights (f's first layer split into agent and zone parts)."""
        agent_dim = net.f_agent.in_features
        with torch.no_grad():
            first = self.f[0]
            net.f_agent.weight.copy_(first.weight[:, :agent_dim])
            net.f_agent.bias.copy_(first.bias)
            net.f_zone.weight.copy_(first.weight[:, agent_dim:])
            for name, theirs in self.named_layers().items():
                mine = getattr(net, name)
                mine.weight.copy_(theirs.weight)
                mine.bias.copy_(theirs.bias)

    def named_layers(self) -> dict[str, nn.Linear]:
        """This network's Linear for each of PaperActorCritic's but f's first layer, by its name there."""
        return {
            "f_hidden": self.f[2], "f_out": self.f[4], "g": self.g, "actor_hidden": self.actor[0],
            "actor_mean": self.mean_head, "actor_std": self.std_head,
            "critic_hidden": self.critic[0], "critic_out": self.critic[2],
        }  # fmt: skip


@pytest.mark.parametrize("zone_dim, value_distribution", [(3, False), (4, True), (7, False)])
def test_the_optimised_network_is_the_literal_one_in_outputs_and_gradients(zone_dim, value_distribution):
    torch.manual_seed(0)
    literal = LiteralReference(8, zone_dim, 185, value_distribution).double()
    optimised = PaperActorCritic(8, zone_dim, 2, 185, value_distribution).double()
    literal.copy_into(optimised)
    agent, zones = torch.randn(64, 8, dtype=torch.float64), torch.randn(64, 15, zone_dim, dtype=torch.float64)
    actions, target = torch.randn(64, 2, dtype=torch.float64), torch.randn(64, dtype=torch.float64)

    def loss(outputs):
        mean, std, value, value_std = outputs
        logp = torch.distributions.Normal(mean, std).log_prob(actions).sum(-1)
        v = (value - target).square() if value_std is None else value_std.log() + (value - target).square()
        return (logp * target).mean() + v.mean()

    a, b = literal(agent, zones), optimised(agent, zones)
    for x, y in zip(a, b, strict=True):
        if x is None:
            assert y is None
            continue
        torch.testing.assert_close(y, x, rtol=1e-12, atol=1e-12)
    loss(a).backward()
    loss(b).backward()
    grads = {name: p.grad for name, p in optimised.named_parameters()}
    first = literal.f[0]
    expected = {
        "f_agent.weight": first.weight.grad[:, :8], "f_agent.bias": first.bias.grad,
        "f_zone.weight": first.weight.grad[:, 8:],
    }  # fmt: skip
    for name, layer in literal.named_layers().items():
        expected |= {f"{name}.weight": layer.weight.grad, f"{name}.bias": layer.bias.grad}
    assert expected.keys() == grads.keys()  # every parameter's gradient is checked
    for name, grad in grads.items():
        torch.testing.assert_close(grad, expected[name], rtol=1e-10, atol=1e-12, msg=name)


@pytest.mark.parametrize("zone_dim, expected", [(3, 177_000), (4, 177_000), (7, 177_000)])
def test_parameter_counts_are_spec_sections_figure(zone_dim, expected):
    count = sum(p.numel() for p in build_network("paper", 8, zone_dim).parameters())
    assert abs(count - expected) / expected < 0.01, count
    hrl = sum(p.numel() for p in build_network("paper", 8 + 2, zone_dim, hidden=128).parameters())
    assert 86_000 * 0.99 < hrl < 88_000 * 1.01, hrl  # SPEC: ≈86–88 k per HRL level


def test_the_heads_stay_in_range_on_extreme_inputs_and_log_probs_are_normals():
    torch.manual_seed(1)
    net = PaperActorCritic(8, 3)
    for scale in (1.0, 1e3, 1e6):
        agent, zones = scale * torch.randn(32, 8), scale * torch.randn(32, 15, 3)
        mean, std, value, _ = net(agent, zones)
        assert torch.all((mean >= -1) & (mean <= 1)) and torch.all((std >= 1e-3) & (std <= 1.001))
        assert torch.isfinite(value).all()
    mean, std, _, _ = net(torch.randn(32, 8), torch.randn(32, 15, 3))
    assert torch.all((mean > -1) & (mean < 1)) and torch.all((std > 1e-3) & (std < 1.001))
    actions = torch.randn(32, 2)
    expected = torch.distributions.Normal(mean, std).log_prob(actions)
    by_hand = -((actions - mean) ** 2) / (2 * std**2) - std.log() - 0.5 * torch.log(torch.tensor(2 * torch.pi))
    torch.testing.assert_close(net.distribution(mean, std).log_prob(actions), expected)
    torch.testing.assert_close(expected, by_hand)


def test_free_heads_are_a_linear_mean_and_a_state_independent_std():
    torch.manual_seed(2)
    reference = PaperActorCritic(8, 3)
    free = PPOConfig(heads="free", init_log_std=-0.5).build_network(8, 3)
    assert free.heads == "free" and not hasattr(free, "actor_std")
    # One log std per action dimension instead of the std head's Linear(185, 2).
    count = lambda net: sum(p.numel() for p in net.parameters())  # noqa: E731
    assert count(reference) - count(free) == 185 * 2 + 2 - 2
    agent, zones = 1e3 * torch.randn(16, 8), 1e3 * torch.randn(16, 15, 3)
    mean, std, _, _ = free(agent, zones)
    assert mean.abs().max() > 1  # unbounded
    torch.testing.assert_close(std, torch.full_like(std, math.exp(-0.5)))
    # The linear mean is the reference's pre-sigmoid output for the same weights.
    free.load_state_dict({k: v for k, v in reference.state_dict().items() if not k.startswith("actor_std")}
                         | {"log_std": free.log_std.detach()})  # fmt: skip
    squashed = reference(agent[:4] / 1e3, zones[:4] / 1e3).mean
    torch.testing.assert_close(2 * (torch.sigmoid(free(agent[:4] / 1e3, zones[:4] / 1e3).mean) - 0.5), squashed)
    with pytest.raises(ConfigError, match="free heads only"):
        PPOConfig(network="small", heads="reference")
    assert PPOConfig(network="small").policy_heads == "free" and PPOConfig().policy_heads == "reference"


def test_value_clipping_by_hand():
    value = torch.tensor([1.0, 1.0, 0.0])
    old = torch.tensor([0.5, 1.2, 0.0])
    target = torch.tensor([2.0, 0.0, 1.0])
    # Clipped values with ε = 0.2: 0.7, 1.0, 0.0. Unclipped losses (1, 1, 1); clipped (1.69, 1, 1)
    # (the reference's squares, no factor ½). The larger counts: 1.69, 1, 1 -> mean 1.23.
    assert value_loss(value, None, target, old, 0.2).item() == pytest.approx((1.69 + 1 + 1) / 3)
    assert value_loss(value, None, target).item() == pytest.approx(1.0)
    std = torch.tensor([1.0, 2.0, 1.0])
    nll = lambda v: 0.5 * (torch.log(std**2) + (target - v) ** 2 / std**2)  # noqa: E731
    clipped = torch.tensor([0.7, 1.0, 0.0])
    expected = torch.maximum(nll(value), nll(clipped)).mean()
    assert value_loss(value, std, target, old, 0.2).item() == pytest.approx(expected.item())


def test_presets_train_the_paper_network_and_old_configurations_load_as_the_small_one():
    config = PPOConfig()
    assert (config.network, config.width, config.normalize_advantages, config.adam_eps, config.clip_value) == (
        "paper", 185, False, 1e-8, True,
    )  # fmt: skip
    old = {k: v for k, v in dataclasses.asdict(config).items()
           if k not in ("network", "normalize_advantages", "adam_eps", "clip_value")}  # fmt: skip
    old["hidden"] = 64
    legacy = config_from_dict(old)
    assert (legacy.network, legacy.width, legacy.normalize_advantages, legacy.adam_eps, legacy.clip_value) == (
        "small", 64, True, 1e-5, False,
    )  # fmt: skip
    assert build_network("small", 8, 3).__class__.__name__ == "SmallActorCritic"
    with pytest.raises(ValueError, match="unknown network"):
        build_network("huge", 8, 3)


def test_device_cuda_without_a_gpu_is_a_clear_error_and_auto_falls_back(tmp_path, capsys):
    from combrl import cli
    from combrl.rl import ConfigError
    from combrl.rl.config import resolve_device

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert resolve_device("auto") == "cpu"
    with pytest.raises(ConfigError, match="no usable CUDA GPU"):
        resolve_device("cuda")
    argv = ["train", "--device", "cuda", "--frames", "256", "--out", str(tmp_path / "run")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--device cuda: this machine has no usable CUDA GPU" in err
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_acting_without_gradients_reuses_the_product_until_a_weight_changes():
    """The inference cache of the three-map product (PaperActorCritic.hidden_input) gives exactly
    the outputs of recomputing it, and an optimiser step or a load of other weights refreshes it."""
    torch.manual_seed(0)
    net = PaperActorCritic(8, 7, hidden=32)
    agent, zones = torch.randn(5, 8), torch.randn(5, 15, 7)

    def fresh(weights) -> torch.Tensor:  # a network that never cached anything, with these weights
        other = PaperActorCritic(8, 7, hidden=32)
        other.load_state_dict(weights)
        return other(agent, zones).mean.detach()

    with torch.no_grad():
        first = net(agent, zones).mean
        assert torch.equal(first, net(agent, zones).mean) and torch.equal(first, fresh(net.state_dict()))
    optimiser = torch.optim.Adam(net.parameters(), lr=0.1)
    net(agent, zones).mean.sum().backward()
    optimiser.step()
    with torch.no_grad():
        stepped = net(agent, zones).mean
    assert not torch.equal(stepped, first) and torch.equal(stepped, fresh(net.state_dict()))
    other = PaperActorCritic(8, 7, hidden=32)
    net.load_state_dict(other.state_dict())
    with torch.no_grad():
        assert torch.equal(net(agent, zones).mean, other(agent, zones).mean)
    # Acting runs under inference_mode (the trainer's collection, the policies): the same cache.
    with torch.inference_mode():
        acted = net(agent, zones).mean
        net.g.weight.mul_(0.5)  # an in-place write there bumps the version too
        halved = net(agent, zones).mean
    assert torch.equal(acted, other(agent, zones).mean.detach()) and not torch.equal(halved, acted)
    assert torch.equal(halved, fresh(net.state_dict()))
    # A copy forms its own product; autocast (another dtype) and torch.func transforms skip the cache.
    assert copy.deepcopy(net)._inference_product is None
    net.forget_product()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        assert net(agent, zones).mean.dtype == torch.bfloat16
    with torch.no_grad():
        assert net(agent, zones).mean.dtype == torch.float32
        ensemble = {k: torch.stack([v, v]) for k, v in net.named_parameters()}  # two copies, vmapped over
        both = torch.func.vmap(lambda params: torch.func.functional_call(net, params, (agent, zones)).mean)(ensemble)
        assert torch.allclose(both, fresh(net.state_dict()).expand(2, -1, -1), atol=1e-6)
