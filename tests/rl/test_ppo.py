"""PPO's pieces against independent answers: GAE by a plain loop, VD loss by hand, invariance."""

import math

import numpy as np
import pytest
import torch

from combrl.rl import ActorCritic, OrderInvariantEncoder, gae, gaussian_nll, policy_loss


def gae_by_hand(rewards, values, next_values, terminated, truncated, gamma, lam):
    """The textbook recursion, one env and one step at a time, in plain Python floats."""
    t_len, b = len(rewards), len(rewards[0])
    adv = [[0.0] * b for _ in range(t_len)]
    for env in range(b):
        running = 0.0
        for t in reversed(range(t_len)):
            bootstrap = 0.0 if terminated[t][env] else gamma * next_values[t][env]
            delta = rewards[t][env] + bootstrap - values[t][env]
            if terminated[t][env] or truncated[t][env]:
                running = 0.0  # nothing flows back across an episode end
            running = delta + gamma * lam * running
            adv[t][env] = running
    return adv


@pytest.mark.parametrize("gamma", [0.9, 0.99, 1.0])
def test_gae_matches_hand_loop_with_termination_and_truncation(gamma):
    rng = np.random.default_rng(0)
    t_len, b = 12, 3
    rewards = rng.normal(size=(t_len, b))
    values = rng.normal(size=(t_len, b))
    next_values = rng.normal(size=(t_len, b))
    terminated = np.zeros((t_len, b), bool)
    truncated = np.zeros((t_len, b), bool)
    terminated[4, 0] = terminated[9, 1] = True
    truncated[6, 0] = truncated[2, 2] = True
    adv, ret = gae(
        *(torch.tensor(x) for x in (rewards, values, next_values, terminated, truncated)), gamma=gamma, lam=0.95
    )
    expected = gae_by_hand(
        rewards.tolist(), values.tolist(), next_values.tolist(), terminated.tolist(), truncated.tolist(), gamma, 0.95
    )
    np.testing.assert_allclose(adv.numpy(), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ret.numpy(), np.array(expected) + values)


def test_gae_bootstraps_at_truncation_but_not_at_termination():
    one = lambda v: torch.tensor([[v]], dtype=torch.float64)  # noqa: E731
    false, true = torch.tensor([[False]]), torch.tensor([[True]])
    adv, _ = gae(one(1.0), one(0.0), one(10.0), false, true, gamma=0.5, lam=1.0)
    assert adv.item() == pytest.approx(1.0 + 0.5 * 10.0)  # truncated: bootstrap from V(final obs)
    adv, _ = gae(one(1.0), one(0.0), one(10.0), true, false, gamma=0.5, lam=1.0)
    assert adv.item() == pytest.approx(1.0)  # terminated: no future


def test_encoder_is_invariant_to_zone_order():
    torch.manual_seed(0)
    model = ActorCritic(8, 4, hidden=32, value_distribution=True)
    agent, zones = torch.randn(5, 8), torch.randn(5, 15, 4)
    perm = torch.randperm(15)
    out = model(agent, zones)
    out_perm = model(agent, zones[:, perm])
    for a, b in zip(out, out_perm, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    encoder = OrderInvariantEncoder(8, 4, 16)
    assert not torch.allclose(encoder(agent, zones), encoder(agent, zones * 2))  # it does see zones


def test_vd_loss_is_gaussian_nll_by_hand():
    mean = torch.tensor([0.0, 1.0, -2.0])
    std = torch.tensor([1.0, 0.5, 2.0])
    target = torch.tensor([1.0, 1.0, 0.0])
    by_hand = (
        sum(
            0.5 * math.log(s * s) + (y - m) ** 2 / (2 * s * s)
            for m, s, y in zip(mean.tolist(), std.tolist(), target.tolist(), strict=True)
        )
        / 3
    )
    assert gaussian_nll(mean, std, target).item() == pytest.approx(by_hand)
    reference = torch.nn.GaussianNLLLoss(eps=1e-12)(mean, target, std.square())
    assert gaussian_nll(mean, std, target).item() == pytest.approx(reference.item())


def test_policy_loss_clips():
    adv = torch.tensor([1.0, -1.0])
    old = torch.zeros(2)
    new = torch.log(torch.tensor([1.5, 0.5]))  # ratios 1.5 and 0.5
    loss, clipped = policy_loss(new, old, adv, 0.2)
    # min(1.5*1, 1.2*1) = 1.2 ; min(0.5*-1, 0.8*-1) = -0.8 -> mean 0.2 -> loss -0.2
    assert loss.item() == pytest.approx(-0.2) and clipped.item() == 1.0
