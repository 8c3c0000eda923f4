"""The hierarchical agents (SPEC §9) against independent answers: the high level's GAE over
decision points and the low level's GAE against hand loops, DIAYN's reward against hand-computed
log-probabilities, the Zone-goals mask, options' termination rate; training, exact resume,
evaluation and bad input."""

from __future__ import annotations

import csv
import math
import typing

import numpy as np
import pytest
import torch

from combrl import envs, rl
from combrl.evaluation.runner import evaluate
from combrl.rl import ConfigError, preset
from combrl.rl.checkpoint import CheckpointError
from combrl.rl.hierarchy import (
    HierarchicalTrainer,
    HighLevelNetwork,
    _sample,
    build_levels,
    decision_gae,
    diayn_bonus,
    hierarchy_class,
    load_hierarchy,
    termination_probability,
)

TASKS = ("PointTSP", "TimedTSP", "ColourMatch")
HRL_PRESETS = (*rl.HRL_CONTROLLERS, "tsp-solver", "tsp-solver-exact")
# Small enough for the default suite: 4 envs × 100 steps per update, 20-step skills.
TINY = dict(
    num_envs=4,
    steps_per_update=400,
    minibatch_size=100,
    epochs=2,
    high_minibatch_size=4,
    high_epochs=2,
    hidden=16,
    skill_length=20,
    time_limit=60,
    threads=1,
)


# ----------------------------------------------------------------------------- high-level GAE
def hand_decision_gae(rewards, decide, values, final, last, terminated, truncated, gamma, lam):
    """Per env: list its decisions, find each segment's end, then GAE backward over the list."""
    t_steps, b = rewards.shape
    adv = np.zeros((t_steps, b))
    for env in range(b):
        points = [t for t in range(t_steps) if decide[t, env]]
        segments = []  # (start, reward sum, next value, continues into the next decision)
        for start in points:
            total, s = 0.0, start
            while True:
                total += rewards[s, env]
                if terminated[s, env]:
                    segments.append((start, total, 0.0, False))
                    break
                if truncated[s, env]:
                    segments.append((start, total, final[s, env], False))
                    break
                if s == t_steps - 1:
                    segments.append((start, total, last[env], False))
                    break
                if decide[s + 1, env]:
                    segments.append((start, total, values[s + 1, env], True))
                    break
                s += 1
        running = 0.0
        for start, total, next_value, continues in reversed(segments):
            running = total + gamma * next_value - values[start, env] + (gamma * lam * running if continues else 0.0)
            adv[start, env] = running
    return adv


def test_decision_gae_matches_a_hand_loop_over_decision_points():
    rng = np.random.default_rng(0)
    for trial in range(20):
        t_steps, b = 17, 3
        decide = rng.random((t_steps, b)) < 0.3
        terminated = rng.random((t_steps, b)) < 0.08
        truncated = (rng.random((t_steps, b)) < 0.08) & ~terminated
        # After an episode end the next step opens a new episode, which starts with a decision.
        decide[1:] |= terminated[:-1] | truncated[:-1]
        decide[0, trial % b] = False  # a segment running from before the rollout: its rewards are no one's
        rewards, values, final = (rng.normal(size=(t_steps, b)) for _ in range(3))
        last = rng.normal(size=b)
        gamma, lam = (1.0, 0.95) if trial % 2 else (0.9, 0.7)
        expected = hand_decision_gae(rewards, decide, values, final, last, terminated, truncated, gamma, lam)
        t = {
            k: torch.as_tensor(v)
            for k, v in dict(r=rewards, d=decide, v=values, f=final, x=terminated, u=truncated).items()
        }
        adv, ret = decision_gae(t["r"], t["d"], t["v"], t["f"], torch.as_tensor(last), t["x"], t["u"], gamma, lam)
        np.testing.assert_allclose(adv.numpy(), expected, atol=1e-12)
        np.testing.assert_allclose(ret.numpy()[decide], (expected + values)[decide], atol=1e-12)


def test_decision_gae_sums_the_segment_undiscounted_with_gamma_one():
    """One env, decisions at 0 and 3, a termination at step 4: by hand."""
    r = torch.tensor([[1.0], [2.0], [4.0], [8.0], [16.0]])
    decide = torch.tensor([[True], [False], [False], [True], [False]])
    v = torch.tensor([[0.5], [0.0], [0.0], [3.0], [0.0]])
    term = torch.tensor([[False], [False], [False], [False], [True]])
    zeros = torch.zeros(5, 1)
    adv, _ = decision_gae(r, decide, v, zeros, torch.zeros(1), term, torch.zeros(5, 1, dtype=torch.bool), 1.0, 0.5)
    second = 8 + 16 - 3.0  # terminal: nothing after it
    first = (1 + 2 + 4) + 3.0 - 0.5 + 0.5 * second
    assert adv[3, 0].item() == pytest.approx(second) and adv[0, 0].item() == pytest.approx(first)


# ----------------------------------------------------------------------------- low-level GAE
def recorded_collect(trainer) -> list[tuple]:
    """``trainer.collect()``, returning what every env step returned (obs, reward, terminated,
    truncated, info), so that a test can recompute from the env's own outputs."""
    steps, step = [], trainer.env.step

    def recording(actions):
        steps.append(step(actions))
        return steps[-1]

    trainer.env.step = recording
    try:
        trainer.collect()
    finally:
        trainer.env.step = step
    return steps


def test_low_level_values_run_through_skill_boundaries_and_bootstrap_at_the_time_limit(tmp_path):
    """The low level's next value is the next step's value (under the next skill) also at skill
    boundaries; at a time-limit end both levels bootstrap from the final observation (under the
    skill in force); and the advantages are GAE cut at episode ends only."""
    config = preset("fixed-skills", "PointTSP", **(TINY | {"skill_length": 7}))
    trainer = HierarchicalTrainer("PointTSP", config, seed=0, out=tmp_path, controller="fixed-skills", log=False)
    steps = recorded_collect(trainer)
    buf = trainer.buf
    decide, trunc, term = buf["decide"], buf["truncated"], buf["terminated"]
    assert decide[1:].sum() > 2 * config.num_envs and trunc.any()  # boundaries and time limits inside
    t_steps = decide.shape[0]
    inside = ~(trunc | term)[:-1]
    boundary = inside & decide[1:]
    assert boundary.any()
    torch.testing.assert_close(buf["next_values"][:-1][inside], buf["values"][1:][inside], rtol=0, atol=0)
    with torch.no_grad():
        for t, r in trunc.nonzero().tolist():
            final = steps[t][4]["final_obs"][r]
            agent, zones = torch.from_numpy(final["agent"])[None], torch.from_numpy(final["zones"])[None]
            low_in = torch.cat([agent, buf["context"][t, r][None]], dim=-1)
            assert buf["next_values"][t, r].item() == pytest.approx(trainer.model(low_in, zones).value.item(), abs=1e-5)
            high = trainer.high(agent, zones)[1].item()
            assert buf["high_final_values"][t, r].item() == pytest.approx(high, abs=1e-5)
    advantages, _ = trainer.low_level_targets()
    r, v, nv = (buf[k].double().numpy() for k in ("rewards", "values", "next_values"))
    term_np, trunc_np = term.numpy(), trunc.numpy()
    expected = np.zeros_like(r)
    running = np.zeros(r.shape[1])
    for t in range(t_steps - 1, -1, -1):
        delta = r[t] + config.gamma * nv[t] * (1 - term_np[t]) - v[t]
        running = delta + config.gamma * config.gae_lambda * (1 - (term_np[t] | trunc_np[t])) * running
        expected[t] = running
    np.testing.assert_allclose(advantages.numpy(), expected, rtol=1e-4, atol=1e-5)
    trainer.close()


def test_xy_goal_reward_is_the_distance_decrease_and_zero_on_the_segments_last_step(tmp_path):
    config = preset("xy-goals", "PointTSP", **(TINY | {"skill_length": 9}))
    trainer = HierarchicalTrainer("PointTSP", config, seed=1, out=tmp_path, controller="xy-goals", log=False)
    steps = recorded_collect(trainer)
    buf = trainer.buf
    checked = 0
    for t in range(buf["decide"].shape[0] - 1):
        for r in range(config.num_envs):
            _, _, terminated, truncated, info = steps[t]
            done = terminated[r] or truncated[r]
            after = info["final_obs"][r]["agent"] if done else steps[t][0]["agent"][r]
            goal = buf["context"][t, r].numpy()
            before = buf["agent"][t, r, 1:3].numpy()
            hand = 3.0 * (np.linalg.norm(before - goal) - np.linalg.norm(after[1:3] - goal))
            last = done or bool(buf["decide"][t + 1, r])
            assert buf["rewards"][t, r].item() == pytest.approx(0.0 if last else hand, abs=1e-5)
            checked += last
    assert checked > config.num_envs  # segment ends were among the steps checked
    trainer.close()


def test_zone_goals_decide_at_reset_and_exactly_where_the_goal_was_reached(tmp_path):
    config = preset("zone-goals", "PointTSP", **(TINY | {"time_limit": 2000}))
    trainer = HierarchicalTrainer("PointTSP", config, seed=3, out=tmp_path, controller="zone-goals", log=False)
    steps = recorded_collect(trainer)
    decide = trainer.buf["decide"]
    assert decide[0].all()  # at reset
    needs = torch.from_numpy(np.stack([info["needs_goal"] for *_, info in steps[:-1]]))
    assert torch.equal(decide[1:], needs)
    # every decision picked a valid goal
    picked = trainer.buf["high_actions"][decide][:, 0].long()
    assert trainer.buf["goal_mask"][decide][torch.arange(len(picked)), picked].all()
    trainer.close()


# ----------------------------------------------------------------------------- DIAYN
def test_diayn_bonus_against_hand_computed_log_probabilities():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.5, 0.5, 3.0]], dtype=torch.float64)
    skills = torch.tensor([0, 2])
    prior = torch.tensor([0.5, 0.3, 0.2], dtype=torch.float64)
    expected = []
    for row, z in zip(logits.tolist(), skills.tolist(), strict=True):
        log_q = row[z] - math.log(sum(math.exp(x) for x in row))
        expected.append(0.01 * (log_q - math.log(prior[z].item())))
    assert diayn_bonus(logits, skills, prior, 0.01).tolist() == pytest.approx(expected, abs=1e-12)


def test_diayn_reward_uses_the_rollouts_skill_distribution_and_the_final_observation(tmp_path):
    config = preset("diayn", "PointTSP", **(TINY | {"skill_length": 7}))
    trainer = HierarchicalTrainer("PointTSP", config, seed=2, out=tmp_path, controller="diayn", log=False)
    trainer.collect()  # a first rollout, so that the second begins mid-segment
    steps = recorded_collect(trainer)
    buf = trainer.buf
    assert not buf["decide"][0].all()
    skills = buf["context"].argmax(-1)
    counts = np.zeros(config.skills)
    for r in range(config.num_envs):
        for t in range(buf["decide"].shape[0]):
            if buf["decide"][t, r] or t == 0:  # a decision, or the skill running when the rollout began
                counts[skills[t, r]] += 1
    bonus, prior = trainer._diayn_rewards()
    np.testing.assert_allclose(prior.numpy(), counts / counts.sum(), rtol=1e-6)
    ended = 0
    for t, (_, _, terminated, truncated, info) in enumerate(steps):
        for r in np.flatnonzero(terminated | truncated):
            np.testing.assert_array_equal(buf["next_agent"][t, r].numpy(), info["final_obs"][r]["agent"])
            ended += 1
    assert ended > 0
    with torch.no_grad():
        logits = trainer.discriminator(buf["next_agent"][5], buf["next_zones"][5])
    torch.testing.assert_close(bonus[5], diayn_bonus(logits, skills[5], prior, config.diayn_alpha))
    row = trainer.update()
    assert 0.0 <= row["discriminator_accuracy"] <= 1.0 and math.isfinite(row["discriminator_loss"])
    trainer.close()


# ----------------------------------------------------------------------------- Zone-goals mask
def test_a_masked_zone_is_never_chosen_and_only_it_has_log_probability_minus_inf():
    torch.manual_seed(0)
    net = HighLevelNetwork("zone", 8, 3, 16)
    n = 6
    agent, zones = torch.randn(4, 8), torch.randn(4, n, 3)
    mask = torch.tensor(
        [[1, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1], [1, 1, 1, 1, 1, 1], [0, 1, 1, 1, 0, 1]], dtype=torch.bool
    )
    reps = 2500  # 4 × 2 500 = 10 000 samples
    dist, _ = net(agent.repeat(reps, 1), zones.repeat(reps, 1, 1), mask.repeat(reps, 1))
    picks = _sample(dist, torch.Generator().manual_seed(1))[:, 0].long()
    assert mask.repeat(reps, 1)[torch.arange(4 * reps), picks].all()
    dist, _ = net(agent, zones, mask)
    logp = torch.stack([dist.log_prob(torch.full((4,), z)) for z in range(n)], dim=1)
    assert torch.isneginf(logp[~mask]).all() and torch.isfinite(logp[mask]).all()


# ----------------------------------------------------------------------------- options
def test_options_terminate_at_the_rate_sigmoid_4a2_minus_3_and_at_every_episode_end():
    config = preset("options", "PointTSP", **TINY)
    high, low, _ = build_levels("options", config, 8, 3)
    b = 20_000
    hierarchy = hierarchy_class("options")(high, low, config, b)
    gen = torch.Generator().manual_seed(0)
    for a2 in (-1.0, 0.5, 1.2):
        action = torch.zeros(b, 3)
        action[:, 2] = a2
        hierarchy.active[:] = True
        ended = hierarchy.advance(action, torch.zeros(b, dtype=torch.bool), None, gen)
        p = termination_probability(torch.tensor(a2)).item()
        assert p == pytest.approx(1 / (1 + math.exp(-(4 * a2 - 3))))
        assert abs(ended.float().mean().item() - p) < 4 * math.sqrt(p * (1 - p) / b)
        assert (hierarchy.active == ~ended).all()
    action = torch.full((b, 3), -10.0)  # would (almost) never end by itself
    hierarchy.active[:] = True
    done = torch.arange(b) % 3 == 0
    ended = hierarchy.advance(action, done, None, gen)
    assert ended[done].all() and not hierarchy.active[done].any()


# ----------------------------------------------------------------------------- training
@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("name", HRL_PRESETS)
def test_every_hierarchical_preset_trains_two_updates_with_finite_logged_scalars(name, task, tmp_path):
    if (name, task) == ("tsp-solver", "ColourMatch"):  # OR-Tools' tour orders TSP zones only
        with pytest.raises(rl.ConfigError, match="tsp-solver-exact"):
            rl.train(task, preset(name, task, **TINY), frames=800, out=tmp_path, preset_name=name)
        return
    result = rl.train(task, preset(name, task, **TINY), frames=800, out=tmp_path, preset_name=name)
    assert result.updates == 2
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert len(rows) == 2
    # no PPO-VD; no episode ended yet; no evaluation-map curve asked for
    optional = {"value_std_mean", "episode_return_mean", "success_rate", "eval_return_mean"}
    for row in rows:
        for key, value in row.items():
            if value == "" and key in optional:
                continue
            assert math.isfinite(float(value)), (name, key, value)
    header = rows[0].keys()
    if not name.startswith("tsp-solver"):
        assert {"high_policy_loss", "high_entropy", "high_approx_kl", "segment_length"} <= header
    if name == "diayn":
        assert "discriminator_accuracy" in header


def parameters(trainer) -> list[torch.Tensor]:
    modules = [trainer.model, trainer.high] + ([trainer.discriminator] if trainer.discriminator else [])
    return [p.detach().clone() for m in modules for p in m.parameters()]


@pytest.mark.parametrize("name", ["diayn", "options", "zone-goals"])
def test_four_updates_equal_two_then_resume_then_two_bit_for_bit(name, tmp_path):
    task = "TimedTSP" if name == "zone-goals" else "PointTSP"
    # 7-step skills in 60-step episodes and 100-step rollouts: segments run across the checkpoint.
    config = preset(name, task, **(TINY | {"skill_length": 7}))
    straight = rl.train(task, config, frames=1600, out=tmp_path / "a", preset_name=name)
    rl.train(task, config, frames=800, out=tmp_path / "b", preset_name=name)
    halfway = HierarchicalTrainer.resume(tmp_path / "b", log=False)
    if name != "zone-goals":  # (Zone-goals' segment state is the env's goal, in the env's snapshot)
        assert halfway.hierarchy.active.any() and (halfway.hierarchy.clock > 0).any()
    halfway.close()
    resumed = rl.resume(tmp_path / "b", frames=1600)
    assert straight.frames == resumed.frames == 1600
    a = HierarchicalTrainer.resume(tmp_path / "a", log=False)
    b = HierarchicalTrainer.resume(tmp_path / "b", log=False)
    for x, y in zip(parameters(a), parameters(b), strict=True):
        assert torch.equal(x, y)
    for key in ("skill", "goal", "clock", "active"):
        assert torch.equal(getattr(a.hierarchy, key), getattr(b.hierarchy, key))
    timing = {"frames_per_s", "collect_s", "update_s"}

    def logged(folder):
        return [{k: v for k, v in r.items() if k not in timing} for r in csv.DictReader(open(folder / "progress.csv"))]

    assert logged(tmp_path / "a") == logged(tmp_path / "b")
    a.close()
    b.close()


# ----------------------------------------------------------------------------- evaluation
# Two methods in the fast suite (a fixed-length skill and a goal-choosing high level), all in make test-slow.
@pytest.mark.parametrize(
    "name", [n if n in ("fixed-skills", "zone-goals") else pytest.param(n, marks=pytest.mark.slow) for n in HRL_PRESETS]
)
def test_a_checkpoint_of_any_method_is_a_policy_recorded_under_its_method_name(name, tmp_path):
    from combrl.evaluation.store import BestKnownStore

    task = "ColourMatch" if name == "zone-goals" else "PointTSP"
    rl.train(task, preset(name, task, **TINY), frames=400, out=tmp_path / "run", preset_name=name)
    store = BestKnownStore(tmp_path / "store.sqlite")
    result = evaluate(str(tmp_path / "run"), task, seeds=[1, 2], episodes=2, store=store)
    assert result.method == f"{name}@400" and result.added == 4
    assert np.isfinite(result.returns).all()
    again = evaluate(str(tmp_path / "run"), task, seeds=[1, 2], episodes=2)
    np.testing.assert_array_equal(result.returns, again.returns)  # seeded: the same episodes


# ----------------------------------------------------------------------------- bad input
def test_a_hierarchical_checkpoint_for_another_task_or_as_a_flat_policy_is_refused(tmp_path):
    rl.train(
        "PointTSP", preset("fixed-skills", "PointTSP", **TINY), frames=400, out=tmp_path, preset_name="fixed-skills"
    )
    with pytest.raises(CheckpointError, match="hierarchical .fixed-skills. agent.*load_hierarchy"):
        rl.load_policy(tmp_path / "checkpoint.pt", "PointTSP")
    with pytest.raises(CheckpointError, match="trained on PointTSP, not TimedTSP"):
        load_hierarchy(tmp_path / "checkpoint.pt", "TimedTSP")
    from combrl.rl.checkpoint import load_checkpoint, save_checkpoint

    data = load_checkpoint(tmp_path / "checkpoint.pt")
    data["high_model"].pop("logits.weight")
    save_checkpoint(tmp_path / "old.pt", {k: v for k, v in data.items() if k not in ("format", "version")})
    with pytest.raises(CheckpointError, match="high-level weights do not fit .*another version of combrl"):
        load_hierarchy(tmp_path / "old.pt", "PointTSP")
    flat = tmp_path / "flat"
    rl.train("PointTSP", preset("ppo-0.99", "PointTSP", **TINY | {"num_envs": 4}), frames=400, out=flat)
    with pytest.raises(CheckpointError, match="not a hierarchical agent"):
        load_hierarchy(flat / "checkpoint.pt", "PointTSP")


def test_impossible_skills_are_refused_with_the_fix_named(tmp_path):
    with pytest.raises(ConfigError, match="skills must be >= 1"):
        preset("fixed-skills", "PointTSP", skills=0)
    with pytest.raises(ConfigError, match="skill_length .* must be in \\[1, 2000\\]"):
        preset("fixed-skills", "PointTSP", skill_length=2001)
    with pytest.raises(ConfigError, match="longer than the episode .*--skill-length"):
        HierarchicalTrainer(
            "PointTSP",
            preset("xy-goals", "PointTSP", **TINY | {"skill_length": 61}),
            out=tmp_path,
            controller="xy-goals",
        )


def test_a_zone_goals_agent_on_an_env_without_goals_is_refused():
    from combrl import envs

    config = preset("zone-goals", "PointTSP", **TINY)
    high, low, _ = build_levels("zone-goals", config, 8, 3)
    env = envs.TaskVectorEnv("PointTSP", 2)
    with pytest.raises(ConfigError, match="GoalVectorEnv"):
        hierarchy_class("zone-goals")(high, low, config, 2).check_env(env)
    env.close()


def test_the_cli_offers_every_controller():
    from combrl import cli

    hints = typing.get_type_hints(cli._train_command("ppo-0.99", "PointTSP"))
    (literal,) = [a for a in typing.get_args(hints["controller"]) if a is not type(None)]
    assert set(typing.get_args(literal)) == set(rl.CONTROLLERS)


def test_each_hierarchical_method_is_a_class_of_its_own():
    from combrl.rl.hierarchy import Hierarchy

    classes = [hierarchy_class(controller) for controller in rl.HRL_CONTROLLERS]
    assert len(set(classes)) == len(classes)
    for controller, method in zip(rl.HRL_CONTROLLERS, classes, strict=True):
        assert issubclass(method, Hierarchy) and method.controller == controller
    with pytest.raises(rl.ConfigError, match="unknown hierarchical agent 'flat'"):
        hierarchy_class("flat")


def test_parameter_counts_per_level_near_spec_8():
    """SPEC §8: each HRL level h = 128, ≈ 86–88 k parameters on PointTSP."""
    config = preset("fixed-skills", "PointTSP")
    for controller in rl.HRL_CONTROLLERS:
        high, low, _ = build_levels(controller, config, 8, 3)
        for level in (high, low):
            count = sum(p.numel() for p in level.parameters())
            assert 85_000 <= count <= 89_000, (controller, count)


def test_rules_in_place_of_the_zone_goals_high_level_pick_valid_goals_by_their_rule():
    from combrl.rl.hierarchy import rule_goals

    agent = torch.zeros(2, 8)
    agent[:, 1:3] = torch.tensor([[0.0, 0.0], [0.5, 0.5]])  # robot at x/3, y/3
    zones = torch.zeros(2, 3, 4)
    zones[:, :, :2] = torch.tensor([[0.1, 0.0], [0.6, 0.5], [-0.9, 0.0]])  # the same three zones
    zones[:, :, 3] = torch.tensor([0.5, 0.2, 0.05])  # τ = (T_i − t) / H
    mask = torch.tensor([[True, True, True], [True, False, True]])
    gen = torch.Generator().manual_seed(0)
    assert rule_goals("nearest", agent, zones, mask, gen).tolist() == [0, 0]  # zone 1 is masked in row 1
    assert rule_goals("earliest-deadline", agent, zones, mask, gen).tolist() == [2, 2]
    picks = torch.stack([rule_goals("uniform", agent, zones, mask, gen) for _ in range(200)])
    assert set(picks[:, 0].tolist()) == {0, 1, 2} and set(picks[:, 1].tolist()) == {0, 2}
    with pytest.raises(rl.ConfigError, match="TimedTSP"):
        rule_goals("earliest-deadline", agent, zones[..., :3], mask, gen)


def test_evaluate_ablates_a_zone_goals_high_level_and_records_it_under_its_own_name(tmp_path):
    from combrl.evaluation import BestKnownStore
    from combrl.evaluation.runner import PolicyError, evaluate

    rl.train(
        "TimedTSP", preset("zone-goals", "TimedTSP", **TINY), frames=400, out=tmp_path / "zg", preset_name="zone-goals"
    )
    seeds = envs.EVALUATION_SEEDS[:2]
    with BestKnownStore(tmp_path / "store.sqlite") as store:
        learned = evaluate(str(tmp_path / "zg"), "TimedTSP", seeds=seeds, episodes=1, store=store)
        edf = evaluate(
            str(tmp_path / "zg"), "TimedTSP", seeds=seeds, episodes=1, store=store, high_level="earliest-deadline"
        )
        methods = {e.method for e in store.episodes(task="TimedTSP")}
    assert edf.method == f"{learned.method}[earliest-deadline]" and methods == {learned.method, edf.method}
    rl.train(
        "TimedTSP",
        preset("fixed-skills", "TimedTSP", **TINY),
        frames=400,
        out=tmp_path / "fs",
        preset_name="fixed-skills",
    )
    with pytest.raises(PolicyError, match="Zone-goals"):
        evaluate(str(tmp_path / "fs"), "TimedTSP", seeds=seeds, episodes=1, high_level="nearest")
