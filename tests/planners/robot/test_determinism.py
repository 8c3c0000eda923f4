"""The same seeds give the same episodes on any machine, and a recorded episode does not hang on the
last bit.

The machine dependence that issue 26 found: under Euler the yaw servo chatters on partial yaw
commands and amplifies a 1e-12 difference of state to a different episode, and glibc's libm picks
its sin/cos/exp variants by the CPU (with or without FMA), which differ in the last bit. So the
scripted controller's episodes differed between machines of one kind. The controller and the
optimiser now command the yaw at -1, 0 or +1 only. These tests pin that down: golden digests of one
scripted episode per task, the same digests in a process whose libm and numpy are made to take
their non-FMA, non-AVX2 paths, and robustness under planners.check_robust's perturbations.
"""

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from combrl import envs
from combrl.planners.robot import replay_actions
from combrl.planners.robot.controller import ControllerParams, bang_bang, steer
from combrl.planners.robot.optimise import drive_plans
from combrl.planners.robot.robustness import PERTURBATIONS, check_robust
from combrl.planners.robot.tasks import plan_instance

# Computed once (MuJoCo 4.0.1, numpy 2.4) and committed: eval map 1000000, the default plan.
GOLDEN = {
    "PointTSP": (25.41, 959, "55dd3d5202d7b7fcde0cc062269a764e7673321360d15e382b99e1a63f784593"),
    "TimedTSP": (25.0, 1000, "1abe828638f7018eec9ce155fd4b191ff7b42c7465eff7acedf9797b031cdf20"),
    "ColourMatch": (16.62, 838, "2355af300d255d40da04e4cfe0c7a6425de7052f1ac258c5d4a0262431a6def0"),
}

# glibc (>= 2.33) tunable names and numpy's feature names: the other arithmetic a machine of this
# kind without FMA / AVX2 / AVX-512 would run.
OTHER_ARITHMETIC = {
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4,-AVX512F,-AVX512DQ,-AVX512VL,-AVX512BW",
    "NPY_DISABLE_CPU_FEATURES": "AVX2 FMA3 AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR",
}

_DIGESTS = """
import hashlib, json, sys
import numpy as np
from combrl import envs
from combrl.planners.robot.optimise import drive_plans
from combrl.planners.robot.tasks import plan_instance
out = {}
for task in envs.TASKS:
    insts = [envs.make_instance(task, s) for s in (1000000, 1000001, 1000002)]
    for inst, (r, _, a) in zip(insts, drive_plans(insts, [plan_instance(i) for i in insts])):
        out[f"{task} {inst.seed}"] = [r, hashlib.sha256(np.ascontiguousarray(a, dtype="<f4").tobytes()).hexdigest()]
json.dump(out, sys.stdout)
"""


def _digest(actions: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(actions, dtype="<f4").tobytes()).hexdigest()


@pytest.mark.parametrize("task", list(envs.TASKS))
def test_one_scripted_episode_per_task_is_the_golden_one(task):
    inst = envs.make_instance(task, 1_000_000)
    [(value, _, actions)] = drive_plans([inst], [plan_instance(inst)])
    assert (round(value, 9), len(actions), _digest(actions)) == GOLDEN[task]
    assert replay_actions([inst], [actions])[0][0] == value


def test_the_same_episodes_under_another_libm_and_numpy_kernel():
    """Nine scripted episodes, here and in a process whose glibc and numpy are held to their
    non-FMA kernels: bit for bit the same actions and returns. (With the yaw command of before,
    clip(40 x error), map 1000005's scripted PointTSP return was 25.240 here and 25.220 there.)"""

    def run(extra: dict[str, str]) -> dict:
        env = {**os.environ, **extra}
        done = subprocess.run([sys.executable, "-c", _DIGESTS], env=env, capture_output=True, text=True, check=True)
        return json.loads(done.stdout)

    assert run({}) == run(OTHER_ARITHMETIC)


def test_the_yaw_command_is_bang_bang():
    commands = bang_bang(np.array([-3.0, -0.51, -0.5, -0.2, -0.0, 0.3, 0.5, 0.51, 7.0]))
    assert commands.tolist() == [-1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
    assert not np.signbit(commands).any() or np.signbit(commands).sum() == 2  # -0 written as 0
    rng = np.random.default_rng(0)
    xy, aim = rng.uniform(-2, 2, (64, 2)), rng.uniform(-2, 2, (64, 2))
    turns = steer(xy, rng.uniform(-np.pi, np.pi, 64), rng.normal(0, 0.5, (64, 2)), aim, params=ControllerParams())
    assert set(np.unique(turns[:, 1])) <= {-1.0, 0.0, 1.0}


@pytest.mark.parametrize("task", list(envs.TASKS))
def test_scripted_episodes_are_robust_and_the_check_replays_like_the_env(task):
    insts = [envs.make_instance(task, s) for s in (1_000_003, 1_000_004)]
    driven = drive_plans(insts, [plan_instance(i) for i in insts])
    checks = check_robust(insts, [a for _, _, a in driven])
    for (value, _, _), check in zip(driven, checks, strict=True):
        assert len(check.returns) == len(PERTURBATIONS)
        assert check.returns[0] == value  # the independent replay (rollout + rules) agrees with the env
        assert check.robust, check.differing()


def test_the_check_finds_episodes_that_hang_on_the_last_bit(monkeypatch):
    """A mutation back to the partial yaw commands of before (clip(40 x error)): the check
    sees their returns change under the perturbations (measured: 77 of 100 PointTSP maps)."""
    import combrl.planners.robot.controller
    import combrl.planners.robot.optimise

    def partial(command):
        return np.clip(command, -1.0, 1.0)

    monkeypatch.setattr(combrl.planners.robot.controller, "bang_bang", partial)
    monkeypatch.setattr(combrl.planners.robot.optimise, "bang_bang", partial)
    insts = [envs.make_instance("PointTSP", s) for s in (1_000_000, 1_000_001, 1_000_002)]
    driven = drive_plans(insts, [plan_instance(i) for i in insts], ControllerParams(turn_gain=40.0))
    assert any(((0 < abs(a[:, 1])) & (abs(a[:, 1]) < 1)).any() for _, _, a in driven)  # partial commands were stepped
    checks = check_robust(insts, [a for _, _, a in driven])
    assert not all(c.robust for c in checks)
    assert all(c.returns[0] == value for c, (value, _, _) in zip(checks, driven, strict=True))
