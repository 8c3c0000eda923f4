"""The training loop end to end on tiny budgets: logging, checkpoints, exact resume, bad input."""

import csv
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch

from combrl import envs
from combrl.rl import (
    PRESETS,
    CheckpointError,
    ConfigError,
    PPOConfig,
    Trainer,
    load_checkpoint,
    preset,
    save_checkpoint,
)

TINY = dict(steps_per_update=256, num_envs=16, minibatch_size=64, epochs=2, time_limit=10, hidden=16)


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_trains_logs_finite_scalars_and_checkpoints(name, tmp_path):
    task = "ColourMatch" if name == "ppo-vd-1" else "PointTSP"
    trainer = Trainer(task, preset(name, task, **TINY), seed=1, out=tmp_path, preset=name)
    trainer.train(3 * 256)
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert len(rows) == 3 and int(rows[-1]["frames"]) == 768
    for row in rows:
        for key, value in row.items():
            if key == "value_std_mean" and not PRESETS[name].value_distribution:
                assert value == ""  # PPO has no value distribution to report
                continue
            if key == "eval_return_mean":
                assert value == ""  # no evaluation-map curve was asked for
                continue
            assert math.isfinite(float(value)), (key, value)
    assert any((tmp_path / "tensorboard").iterdir())
    # The checkpoint loads back into a model with the same outputs.
    restored = Trainer.resume(tmp_path, log=False)
    agent, zones = (
        torch.randn(4, 8),
        torch.randn(
            4,
            trainer.env.single_observation_space["zones"].shape[0],
            trainer.env.single_observation_space["zones"].shape[1],
        ),
    )
    for a, b in zip(trainer.model(agent, zones), restored.model(agent, zones), strict=True):
        if a is not None:
            torch.testing.assert_close(a, b, rtol=0, atol=0)
    trainer.close()
    restored.close()


def test_resume_continues_exactly(tmp_path):
    config = PPOConfig(**TINY, threads=1)
    straight = Trainer("TimedTSP", config, seed=3, out=tmp_path / "a", log=False)
    straight.train(4 * 256, checkpoint_every=0)
    halves = Trainer("TimedTSP", config, seed=3, out=tmp_path / "b", log=False)
    halves.train(2 * 256)
    halves.close()
    resumed = Trainer.resume(tmp_path / "b", log=False)
    resumed.train(4 * 256)
    for (name, p), q in zip(straight.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.equal(p, q), name


def test_sigkill_while_writing_leaves_the_previous_checkpoint(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"task": "PointTSP", "preset": "x", "weights": torch.zeros(10)})
    script = textwrap.dedent(f"""
        import torch
        from combrl.rl.checkpoint import save_checkpoint
        big = torch.randn(50_000_000)  # 200 MB: the write takes a while
        while True:
            save_checkpoint({str(path)!r}, {{"task": "PointTSP", "preset": "x", "weights": big}})
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=os.getcwd())
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not any(p.name.startswith(".checkpoint.pt.tmp") for p in tmp_path.iterdir()):
            time.sleep(0.05)
        time.sleep(0.3)  # well inside a write
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    data = load_checkpoint(path, task="PointTSP")
    assert data["weights"].shape in ((10,), (50_000_000,))  # an old or a complete new one, never half


def test_bad_checkpoints_and_configs(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(os.urandom(1000))
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(CheckpointError, match="not a combrl checkpoint"):
        load_checkpoint(foreign)
    ours = tmp_path / "ours.pt"
    save_checkpoint(ours, {"task": "PointTSP", "preset": "ppo-0.99"})
    with pytest.raises(CheckpointError, match="trained on PointTSP, not ColourMatch"):
        load_checkpoint(ours, task="ColourMatch")
    with pytest.raises(CheckpointError, match="preset 'ppo-0.99', not 'ppo-1'"):
        load_checkpoint(ours, preset="ppo-1")
    with pytest.raises(ConfigError, match="minibatch_size .* larger than the batch"):
        PPOConfig(steps_per_update=1000, num_envs=10, minibatch_size=2000)
    with pytest.raises(ConfigError, match="multiple of num_envs"):
        PPOConfig(steps_per_update=1000, num_envs=7)
    with pytest.raises(ConfigError, match="gamma"):
        PPOConfig(gamma=0.0)
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("sac")


def test_paper_presets():
    assert preset("ppo-vd-1", "PointTSP").epochs == 6
    assert preset("ppo-0.99", "ColourMatch").steps_per_update == 128_000
    vd = PRESETS["ppo-vd-0.99"]
    assert vd.value_distribution and vd.value_coef == 0.005
    assert PRESETS["ppo-1"].gamma == 1.0 and PRESETS["ppo-0.9975"].minibatch_size == 1600


@pytest.mark.parametrize(
    "task", [t if t == "PointTSP" else pytest.param(t, marks=pytest.mark.slow) for t in envs.TASKS]
)
def test_plan_following_controller_trains_on_the_goal_env_and_evaluates(tmp_path, task):
    from combrl.evaluation.runner import evaluate

    config = preset("ppo-0.99", task, **TINY)
    trainer = Trainer(task, config, seed=0, out=tmp_path, preset="ppo-0.99", controller="plan-following")
    trainer.train(2 * 256)
    assert trainer.agent_dim == 10 and trainer.model.f_agent.in_features == 10  # agent features + the goal x, y
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert all(math.isfinite(float(rows[-1][k])) for k in ("policy_loss", "episode_return_mean"))
    trainer.close()
    result = evaluate(str(trainer.checkpoint_path), task, seeds=[1_000_000, 1_000_001], episodes=1)
    assert result.method == "plan-following@512" and result.returns.shape == (2, 1)
    resumed = Trainer.resume(tmp_path, log=False)
    assert resumed.controller == "plan-following" and resumed.frames == 512
    resumed.train(3 * 256)  # the goal env's plans and goals came back with the snapshot
    assert resumed.frames == 768


def test_a_run_logs_returns_on_the_evaluation_maps_and_keeps_weights_only_points(tmp_path):
    from combrl.evaluation.runner import evaluate

    trainer = Trainer("PointTSP", PPOConfig(**TINY), seed=1, out=tmp_path / "run")
    # Two updates, evaluated every second: one row without the figure, one with it (each
    # evaluation plays a whole horizon, the suite's cost).
    trainer.eval_every, trainer.eval_maps = 2, 2
    rows = trainer.train(2 * TINY["steps_per_update"])
    logged = [r.get("eval_return_mean") for r in rows]
    assert len(logged) == 2 and logged[0] is None and math.isfinite(logged[1])
    with open(tmp_path / "run" / "progress.csv", newline="") as handle:
        column = [r["eval_return_mean"] for r in csv.DictReader(handle)]
    assert column[0] == "" and float(column[1]) == pytest.approx(logged[1])
    # The point's weights alone, evaluated by the evaluation runner on the same maps and seed,
    # give the logged figure exactly; the file is not a run to resume.
    point = trainer.save_weights(tmp_path / "point.pt")
    trainer.close()
    again = evaluate(str(point), "PointTSP", seeds=envs.EVALUATION_SEEDS[:2], episodes=1, seed=0)
    assert float(again.returns.mean()) == logged[1]
    assert point.stat().st_size < 0.5 * (tmp_path / "run" / "checkpoint.pt").stat().st_size
    (tmp_path / "point").mkdir()
    point.rename(tmp_path / "point" / "checkpoint.pt")
    with pytest.raises(CheckpointError, match="weights only"):
        Trainer.resume(tmp_path / "point")
