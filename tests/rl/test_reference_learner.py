"""The learner against the reference code's formulas (SPEC §8–9), each written out literally here:
its loss on a fixed batch, its initial weights, its masks at the horizon, its DIAYN bonus on a
final step, its minibatches, and the phases of the horizon a batch holds. Each test also shows
that the toolkit's earlier behaviour (where it stays an option) gives another answer."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from combrl import envs
from combrl.rl import PRESET_CONTROLLERS, PPOConfig, config_from_dict, gae, preset
from combrl.rl.config import EARLIER_LEARNER
from combrl.rl.hierarchy import HierarchicalTrainer, build_levels
from combrl.rl.ppo import ppo_epochs
from combrl.rl.training import Trainer

SMALL = dict(network="paper", hidden=16, threads=1, device="cpu")


def _trainer(tmp_path, config: PPOConfig, cls=Trainer, **kwargs) -> Trainer:
    return cls("PointTSP", config, seed=3, out=tmp_path / "run", log=False, **kwargs)


def _collected_hierarchy(tmp_path, controller: str, **settings) -> HierarchicalTrainer:
    """A small hierarchical agent of ``controller``'s preset with ``settings``, after one rollout."""
    config = dataclasses.replace(preset(controller), **SMALL, epochs=1, **settings)
    trainer = _trainer(tmp_path, config, cls=HierarchicalTrainer, controller=controller)
    trainer.collect()
    return trainer


# ----------------------------------------------------------------------------------- the loss
def reference_loss(model, batch, config: PPOConfig) -> torch.Tensor:
    """``torch_ac/algos/ppo.py``'s minibatch loss, transcribed: entropy ``dist.entropy().mean()``
    over [batch, action dim]; the ratio from log-probabilities summed over action dimensions;
    PPO's critic ``max((V − R)², (V_clip − R)²).mean()`` with no ½, PPO-VD's
    ``−Normal(μ, σ).log_prob(R).mean()`` with no clipping."""
    mean, std, value, value_std = model(batch["agent"], batch["zones"])
    dist = torch.distributions.Normal(mean, std)
    entropy = dist.entropy().mean()
    ratio = torch.exp(dist.log_prob(batch["actions"]).sum(dim=1) - batch["logp"])
    surr1 = ratio * batch["advantage"]
    surr2 = torch.clamp(ratio, 1.0 - config.clip_epsilon, 1.0 + config.clip_epsilon) * batch["advantage"]
    policy_loss = -torch.min(surr1, surr2).mean()
    if config.value_distribution:
        value_loss = -torch.distributions.Normal(value, value_std).log_prob(batch["returnn"]).mean()
    else:
        value_clipped = batch["value"] + torch.clamp(value - batch["value"], -config.clip_epsilon, config.clip_epsilon)
        value_loss = torch.max((value - batch["returnn"]).pow(2), (value_clipped - batch["returnn"]).pow(2)).mean()
    return policy_loss - config.entropy_coef * entropy + config.value_coef * value_loss


def one_sgd_step(trainer: Trainer, shift: float = 0.0) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """(the parameter change of the learner's update, the reference's −gradient) on one rollout:
    one epoch, one minibatch (the whole batch), plain SGD with step 1 and no gradient clipping,
    so that the change is exactly minus the gradient of the learner's loss. ``shift`` moves the
    rollout's values V_old away from the network's V, so that a clipped critic (V_clip) differs
    from an unclipped one (at V = V_old the two have the same gradient)."""
    cfg, buf = trainer.config, trainer.buf
    trainer.collect()
    buf["values"] += shift
    ends = buf["terminated"], buf["truncated"]
    advantages, returns = gae(buf["rewards"], buf["values"], buf["next_values"], *ends, cfg.gamma, cfg.gae_lambda)
    n = cfg.steps_per_update
    batch = {k: buf[k].reshape(n, *buf[k].shape[2:]) for k in ("agent", "zones", "actions", "logp")}
    batch |= {"value": buf["values"].reshape(n), "advantage": advantages.reshape(n), "returnn": returns.reshape(n)}
    reference = copy.deepcopy(trainer.model)
    reference_loss(reference, batch, cfg).backward()
    expected = {name: -p.grad for name, p in reference.named_parameters()}
    before = {name: p.detach().clone() for name, p in trainer.model.named_parameters()}
    trainer.optimizer = torch.optim.SGD(trainer.model.parameters(), lr=1.0)
    trainer._policy_update(advantages, returns)
    change = {name: p.detach() - before[name] for name, p in trainer.model.named_parameters()}
    return change, expected


def _close(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return all(torch.allclose(a[k], b[k], rtol=1e-4, atol=1e-6) for k in a)


LOSS_CASES = {
    "ppo": {},
    "ppo-vd": dict(value_distribution=True, value_coef=0.005, clip_value=False),
}


@pytest.mark.parametrize("shift", [0.0, 0.5], ids=["V=V_old", "V_old shifted past the clip"])
@pytest.mark.parametrize("case", LOSS_CASES)
def test_the_update_is_the_gradient_of_the_references_loss(tmp_path, case, shift):
    # A large entropy weight and value coefficient, so that each term shows in the gradient.
    config = PPOConfig(
        **SMALL, num_envs=4, steps_per_update=64, minibatch_size=64, epochs=1, time_limit=20,
        entropy_coef=0.5, max_grad_norm=1e9, **LOSS_CASES[case],
    )  # fmt: skip
    change, expected = one_sgd_step(_trainer(tmp_path, config), shift)
    assert _close(change, expected)
    # The toolkit's earlier learner summed the entropy over action dimensions: another update.
    summed = dataclasses.replace(config, entropy="sum")
    change, expected = one_sgd_step(_trainer(tmp_path / "sum", summed), shift)
    assert not _close(change, expected)
    if shift and case == "ppo-vd":  # PPO's clipped critic on PPO-VD's NLL: another update too
        clipped = dataclasses.replace(config, clip_value=True)
        change, expected = one_sgd_step(_trainer(tmp_path / "clipped", clipped), shift)
        assert not _close(change, expected)


def test_the_paper_presets_are_the_references_learner():
    for name in ("ppo-0.99", "ppo-1", "ppo-vd-0.99", "ppo-vd-1", "fixed-skills", "zone-goals", "tsp-solver"):
        config = preset(name, "PointTSP")
        assert config.learner == "reference", name
        assert (config.entropy, config.horizon_end, config.init) == ("mean", "terminal", "reference")
        # The reference's value_loss_coef 0.5 on its (V − R)² (PPO-VD's own 0.005 below).
        assert config.value_coef == (0.005 if config.value_distribution else 0.5), name
        assert config.high_value_coef == 0.5, name
    vd = preset("ppo-vd-1", "PointTSP")
    assert (vd.clip_value, vd.value_std_beta, vd.value_coef, vd.epochs) == (False, 0.3, 0.005, 6)
    # The paper's TSP-solver follows OR-Tools' order; the exact planner's is its own preset.
    assert (PRESET_CONTROLLERS["tsp-solver"], PRESET_CONTROLLERS["tsp-solver-exact"]) == ("ordered", "ordered-exact")
    assert preset("ppo-0.99", entropy="sum").learner == "custom"


def test_a_configuration_saved_before_the_reference_learner_trains_as_it_was_trained():
    fields = dataclasses.asdict(PPOConfig(value_distribution=True))
    saved = {k: v for k, v in fields.items() if k not in EARLIER_LEARNER}
    old = config_from_dict(saved)
    assert (old.entropy, old.horizon_end, old.init, old.value_std_beta, old.stagger_starts) == (
        "sum", "bootstrap", "pytorch", 1.0, False,
    )  # fmt: skip
    # Its ½·(V − R)² is value_coef / 2 on the reference's (V − R)², exactly.
    assert (old.value_coef, old.high_value_coef) == (0.25, 0.25)
    assert old.learner == "custom"


# ----------------------------------------------------------------------------- initialisation
def reference_init_params(layer: nn.Module) -> None:
    """``flat_model.init_params``, transcribed (applied with ``model.apply``)."""
    if isinstance(layer, nn.Linear):
        layer.weight.data.normal_(0, 1)
        layer.weight.data *= 1 / torch.sqrt(layer.weight.data.pow(2).sum(1, keepdim=True))
        if layer.bias is not None:
            layer.bias.data.fill_(0)


def _reference_rows(model: nn.Module) -> list[tuple[str, torch.Tensor, torch.Tensor | None]]:
    """(name, weight rows as the reference's Linear holds them, bias) of every reference Linear
    in ``model``: a split pair (``split_layers``) is put back together as the one Linear it is."""
    split = {}
    for owner_name, owner in model.named_modules():
        for first, second in getattr(owner, "split_layers", ()):
            a, b = getattr(owner, first), getattr(owner, second)
            split[id(a)] = (f"{owner_name}.{first}+{second}", torch.cat([a.weight, b.weight], dim=1), a.bias)
            split[id(b)] = None
    rows = []
    for name, layer in model.named_modules():
        if not isinstance(layer, nn.Linear):
            continue
        if id(layer) in split:
            if split[id(layer)] is not None:
                rows.append(split[id(layer)])
            continue
        rows.append((name, layer.weight, layer.bias))
    return rows


def _models_of_every_learner() -> dict[str, nn.Module]:
    config = preset("ppo-0.99")
    models: dict[str, nn.Module] = {"flat": config.build_network(8, 4)}
    for controller in ("diayn", "xy-goals", "zone-goals"):
        high, low, disc = build_levels(controller, preset(controller), 8, 4)
        models |= {f"{controller} high": high, f"{controller} low": low}
        if disc is not None:
            models[f"{controller} discriminator"] = disc
    return models


def test_every_linear_starts_as_the_references_init_params():
    torch.manual_seed(0)
    for what, model in _models_of_every_learner().items():
        for name, weight, bias in _reference_rows(model):
            # Unit rows: the mean square weight is exactly 1 / fan-in, whatever was drawn.
            norms = weight.detach().square().sum(dim=1)
            torch.testing.assert_close(norms, torch.ones_like(norms), msg=f"{what}: {name}")
            assert bias is None or not bias.detach().any(), f"{what}: {name}"
    # The statistics of the reference's own init on the literal (unsplit) layers agree: the mean
    # entry is 0 within sampling error and the mean square is 1 / fan-in.
    literal = nn.Sequential(nn.Linear(8 + 4, 185), nn.Linear(185, 185))
    literal.apply(reference_init_params)
    ours = _reference_rows(preset("ppo-0.99").build_network(8, 4))
    for (_, weight, _), layer in zip(ours[:2], literal, strict=True):
        assert weight.shape == layer.weight.shape
        assert weight.detach().square().mean().item() == pytest.approx(layer.weight.square().mean().item(), rel=1e-5)
        assert abs(weight.detach().mean().item()) < 4 / weight.numel() ** 0.5


def test_pytorchs_default_init_is_another_one():
    torch.manual_seed(0)
    model = PPOConfig(init="pytorch").build_network(8, 4)
    _, weight, _ = _reference_rows(model)[1]
    assert not torch.allclose(weight.detach().square().sum(dim=1), torch.ones(weight.shape[0]))


# ---------------------------------------------------------------------------- the horizon end
def reference_gae(rewards, values, dones, last_value, gamma, lam):
    """``torch_ac/algos/base.py``'s recursion, transcribed: masks[i] = 1 − done before step i,
    next_mask = masks[i + 1] (the mask after the rollout for the last step)."""
    t_len, b = rewards.shape
    masks = torch.ones(t_len + 1, b)
    masks[1:] = 1 - dones.float()
    adv = torch.zeros(t_len, b)
    for i in reversed(range(t_len)):
        next_mask = masks[i + 1]
        next_value = values[i + 1] if i < t_len - 1 else last_value
        next_advantage = adv[i + 1] if i < t_len - 1 else 0
        delta = rewards[i] + gamma * next_value * next_mask - values[i]
        adv[i] = delta + gamma * lam * next_advantage * next_mask
    return adv


def test_the_horizon_end_is_terminal_as_in_the_reference(tmp_path):
    # 8 envs, staggered: env 7 starts 1 750 steps in, so its episode reaches the horizon H at the
    # 250th step of this 300-step rollout.
    config = PPOConfig(**SMALL, num_envs=8, steps_per_update=8 * 300, minibatch_size=800, epochs=1)
    trainer = _trainer(tmp_path, config)
    trainer.collect()
    buf = trainer.buf
    assert bool(buf["terminated"][249, 7]) and not buf["truncated"].any()
    with torch.no_grad():
        agent, zones = trainer._tensors(trainer.obs)
        last_value = trainer.model(agent, zones).value
    ends = buf["terminated"] | buf["truncated"]
    expected = reference_gae(buf["rewards"], buf["values"], ends, last_value, config.gamma, config.gae_lambda)
    got, _ = gae(buf["rewards"], buf["values"], buf["next_values"], buf["terminated"], buf["truncated"], 0.99, 0.95)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    assert got[249, 7].item() == pytest.approx((buf["rewards"][249, 7] - buf["values"][249, 7]).item(), abs=1e-6)

    # Bootstrapped from V(s_H) instead (the toolkit's earlier learner): another advantage there.
    boot = _trainer(tmp_path / "boot", dataclasses.replace(config, horizon_end="bootstrap"))
    boot.collect()
    assert bool(boot.buf["truncated"][249, 7]) and not boot.buf["terminated"].any()
    adv, _ = gae(*(boot.buf[k] for k in ("rewards", "values", "next_values", "terminated", "truncated")), 0.99, 0.95)
    assert adv[249, 7].item() != pytest.approx((boot.buf["rewards"][249, 7] - boot.buf["values"][249, 7]).item())


@pytest.mark.parametrize("horizon_end", ["terminal", "bootstrap"])
def test_a_hierarchy_ends_its_episodes_at_the_horizon_as_flat_ppo_does(tmp_path, horizon_end):
    # The same staggered 8 × 300 rollout for a hierarchical agent: env 7 reaches H at step 250.
    trainer = _collected_hierarchy(
        tmp_path, "fixed-skills", num_envs=8, steps_per_update=8 * 300, minibatch_size=800,
        stagger_starts=True, horizon_end=horizon_end,
    )  # fmt: skip
    buf = trainer.buf
    terminal = horizon_end == "terminal"
    assert bool(buf["terminated"][249, 7]) == terminal and bool(buf["truncated"][249, 7]) != terminal
    assert not (buf["truncated"] if terminal else buf["terminated"]).any()


def test_the_xy_goals_high_level_takes_the_mean_entropy_over_its_goal_coordinates(tmp_path, monkeypatch):
    import combrl.rl.hierarchy as hierarchy

    trainer = _collected_hierarchy(
        tmp_path, "xy-goals", num_envs=4, steps_per_update=4 * 60, minibatch_size=60, time_limit=40, skill_length=5
    )
    captured = []
    monkeypatch.setattr(hierarchy, "ppo_epochs", lambda evaluate, *args: captured.append(evaluate) or {})
    trainer._update_high()
    (evaluate,) = captured
    idx = torch.arange(int(trainer.buf["decide"].sum()))
    _, entropy, _, _ = evaluate(idx)
    picked = {k: trainer.buf[k][trainer.buf["decide"]] for k in ("agent", "zones")}
    with torch.no_grad():
        dist, _ = trainer.high(picked["agent"], picked["zones"], None)
    per_coordinate = dist.base_dist.entropy()  # [decisions, 2]
    assert per_coordinate.shape[-1] == 2
    torch.testing.assert_close(entropy.detach(), per_coordinate.mean(-1))  # the reference's mean


def test_a_time_limit_below_the_horizon_still_bootstraps(tmp_path):
    config = PPOConfig(**SMALL, num_envs=4, steps_per_update=4 * 30, minibatch_size=60, epochs=1, time_limit=20)
    trainer = _trainer(tmp_path, config)
    trainer.collect()
    assert trainer.buf["truncated"].any() and not trainer.buf["terminated"].any()


# --------------------------------------------------------------------------------- collection
def _phase_histograms(trainer: Trainer, rollouts: int, bins: int) -> np.ndarray:
    """[rollouts, bins]: how many samples of each rollout lie in each slice of the episode (from
    the observation's time left, 1 − t/H)."""
    horizon, limit = envs.HORIZON, trainer.config.time_limit
    counts = []
    for _ in range(rollouts):
        trainer.collect()
        t = np.rint((1.0 - trainer.buf["agent"][..., 0].numpy().astype(np.float64)) * horizon).astype(int)
        counts.append(np.bincount(t.ravel() * bins // limit, minlength=bins))
    return np.array(counts)


def test_staggered_starts_put_every_phase_of_the_horizon_in_every_batch(tmp_path):
    # 64 envs × 25 steps on a 200-step episode: the shape of 256 × 250 on H = 2 000, scaled down.
    config = PPOConfig(**SMALL, num_envs=64, steps_per_update=64 * 25, minibatch_size=800, epochs=1, time_limit=200)
    counts = _phase_histograms(_trainer(tmp_path, config), rollouts=8, bins=8)
    per_bin = 64 * 25 / 8
    assert (np.abs(counts - per_bin) <= 0.1 * per_bin).all(), counts
    # All envs started together: each batch holds one eighth of the episode, in turn.
    locked = _phase_histograms(_trainer(tmp_path / "locked", dataclasses.replace(config, stagger_starts=False)), 8, 8)
    assert ((locked > 0).sum(axis=1) == 1).all(), locked


def test_the_staggered_first_episodes_are_not_logged_as_returns(tmp_path):
    config = PPOConfig(**SMALL, num_envs=8, steps_per_update=8 * 300, minibatch_size=800, epochs=1)
    row = _trainer(tmp_path, config).collect()
    assert row["episodes"] == 0  # env 7's short first episode ended, and is not a training return


# ------------------------------------------------------------------------- the high level, DIAYN
def test_every_minibatch_is_used_the_last_partial_one_too():
    weight = nn.Parameter(torch.zeros(1))
    sizes, seen = [], []

    def evaluate(idx):
        sizes.append(len(idx))
        seen.append(idx)
        out = weight.expand(len(idx))
        return out, out, out, None

    n = 170
    settings = preset("zone-goals").high  # epochs 5, minibatch 80
    zeros = torch.zeros(n)
    ppo_epochs(evaluate, zeros, zeros, zeros, zeros, settings, torch.optim.SGD([weight], lr=0.0), [weight],
               torch.Generator().manual_seed(0))  # fmt: skip
    assert sizes == [80, 80, 10] * settings.epochs  # range(0, n, size), as the reference cuts
    for epoch in range(settings.epochs):
        assert sorted(torch.cat(seen[3 * epoch : 3 * epoch + 3]).tolist()) == list(range(n))


def test_the_diayn_bonus_is_zero_on_an_episodes_final_step(tmp_path):
    trainer = _collected_hierarchy(
        tmp_path, "diayn", num_envs=4, steps_per_update=4 * 30, minibatch_size=60, time_limit=12, skill_length=5
    )
    config, buf = trainer.config, trainer.buf
    bonus, prior = trainer._diayn_rewards()
    skills = buf["context"].argmax(dim=-1)
    with torch.no_grad():
        logits = trainer.discriminator(buf["next_agent"].flatten(0, 1), buf["next_zones"].flatten(0, 1))
    log_q = torch.log_softmax(logits, dim=-1).gather(1, skills.reshape(-1, 1)).reshape(skills.shape)
    done = buf["terminated"] | buf["truncated"]
    expected = config.diayn_alpha * (log_q - prior.log()[skills]) * (~done).float()  # the reference's × mask
    assert done.any()
    torch.testing.assert_close(bonus, expected)
    assert not bonus[done].any()


# ------------------------------------------------------------------------------ the TSP-solver
def test_the_tsp_solvers_order_is_or_tools_closed_tour_from_the_start():
    from combrl.planners import SolverOptions, TSPProblem, solve
    from combrl.planners.robot import ortools_zone_order
    from combrl.rl.training import make_env

    ratios = []
    for seed in range(1_000_000, 1_000_020):
        instance = envs.make_instance("PointTSP", seed)
        order = ortools_zone_order(instance)
        assert sorted(order) == list(range(instance.n_zones))
        # The reference's problem: a closed tour start -> zones -> start on straight-line
        # distances. OR-Tools' first solution and descent stop at a local optimum: on the 100
        # evaluation maps 0.9 % above the exact optimum on average, 7 % at most, optimal on 58.
        points = np.vstack([instance.robot_xy, instance.zones])
        distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
        tour = [0, *(z + 1 for z in order), 0]
        length = sum(distances[a, b] for a, b in zip(tour, tour[1:], strict=False))
        best = solve(TSPProblem(distances, closed=True), SolverOptions(method="exact")).cost
        ratios.append(length / best)
    ratios = np.array(ratios)
    assert ratios.min() >= 1 - 1e-9 and ratios.max() <= 1.1 and ratios.mean() <= 1.03
    assert (ratios <= 1 + 1e-9).mean() >= 0.4  # a descent, not a random order
    env = make_env("PointTSP", 1, "ordered")
    assert env._batch._planner is ortools_zone_order
    env.close()
