"""Does a recorded episode hang on the last bit? Its return under perturbations that change nothing.

A best-known episode is a list of actions, and its return is a claim that anyone can check by
re-playing them (:func:`planners.robot.optimise.replay_actions`). That check is only worth something
if the return does not depend on one machine's arithmetic: under Euler, partial yaw commands
chatter and a 1e-12 difference of state grows to half a metre within 200 steps (SPEC section 1),
so an episode that used them may re-play to its return on the machine that found it and to
another elsewhere (a libm with or without FMA is enough).

:func:`check_robust` re-plays the actions open loop under perturbations whose effect in exact
arithmetic is nil or negligible, and reports each return:

- the start moved by ±``shift`` (1e-9 m) in x and in y;
- the slides rotated by the start heading, as in the reference's model (its body is placed at
  the start pose and its slide axes lie in that frame), where this toolkit's model keeps them
  world-aligned: with equal damping on both slides the dynamics are the same in exact
  arithmetic, but every product is rounded differently.

The physics runs in ``mujoco.rollout`` (one call for the whole episode of every row) and the
rules are :func:`envs.rules.step`, so this shares the env's rules and nothing of its stepping
code: a second, independent replay of each episode.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import rollout

from combrl.envs import HORIZON, Instance, rules
from combrl.envs.world import SUBSTEPS, load_model_xml

__all__ = ["PERTURBATIONS", "RobustCheck", "check_robust"]

PERTURBATIONS = ("as recorded", "x + shift", "x - shift", "y + shift", "y - shift", "slides along the start heading")
"""The variants :func:`check_robust` plays, in the order of :attr:`RobustCheck.returns`."""

_BATCH = 32
"""Rows per ``mujoco.rollout`` call: its state output is [rows, steps x 10, nstate] float64
(about 1.3 MB a row for a whole episode)."""


@dataclasses.dataclass(frozen=True)
class RobustCheck:
    """The returns of one episode under :data:`PERTURBATIONS`."""

    instance_seed: int | None
    returns: tuple[float, ...]
    """One return per perturbation, :data:`PERTURBATIONS`' order ("as recorded" first)."""

    @property
    def robust(self) -> bool:
        """Every perturbation gives the recorded episode's return (to 1e-9)."""
        return max(self.returns) - min(self.returns) <= 1e-9

    @property
    def worst(self) -> float:
        """The lowest of the returns: what the episode is worth on any arithmetic."""
        return min(self.returns)

    def differing(self) -> list[str]:
        """The perturbations whose return differs from the unperturbed one."""
        return [name for name, r in zip(PERTURBATIONS, self.returns, strict=True) if abs(r - self.returns[0]) > 1e-9]


def _model_for(instance: Instance, base: mujoco.MjModel, rotated: bool) -> mujoco.MjModel:
    """``base``, or a copy whose slide axes are rotated by the instance's start heading."""
    if not rotated:
        return base
    model = copy.copy(base)
    c, s = np.cos(instance.robot_yaw), np.sin(instance.robot_yaw)
    model.jnt_axis[model.joint("x").id] = (c, s, 0.0)
    model.jnt_axis[model.joint("y").id] = (-s, c, 0.0)
    return model


def _play(
    instances: Sequence[Instance], actions: Sequence[np.ndarray], variant: int, shift: float, base: mujoco.MjModel
) -> np.ndarray:
    """[B] returns of the actions under perturbation ``variant`` (an index into PERTURBATIONS)."""
    rotated = PERTURBATIONS[variant] == "slides along the start heading"
    nudge = {1: (shift, 0.0), 2: (-shift, 0.0), 3: (0.0, shift), 4: (0.0, -shift)}.get(variant, (0.0, 0.0))
    qpos0 = mujoco.mj_stateSize(base, mujoco.mjtState.mjSTATE_TIME)
    x, y, z = (base.joint(name).qposadr[0] + qpos0 for name in ("x", "y", "z"))
    nstate = mujoco.mj_stateSize(base, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    thrust, yaw = base.actuator("thrust").id, base.actuator("yaw").id
    steps = max(len(a) for a in actions)
    start = np.zeros((len(instances), nstate))
    control = np.zeros((len(instances), steps * SUBSTEPS, base.nu))
    models = []
    for row, (inst, acts) in enumerate(zip(instances, actions, strict=True)):
        xy0 = np.asarray(inst.robot_xy, dtype=np.float64) + nudge
        c, s = (np.cos(inst.robot_yaw), np.sin(inst.robot_yaw)) if rotated else (1.0, 0.0)
        start[row, [x, y]] = (c * xy0[0] + s * xy0[1], -s * xy0[0] + c * xy0[1])  # the start in the slides' frame
        start[row, z] = inst.robot_yaw
        # The env clips actions to [-1, 1] and steps them as float64 from their float32 values.
        clipped = np.clip(np.asarray(acts, dtype=np.float32).astype(np.float64), -1.0, 1.0)
        control[row, : len(acts) * SUBSTEPS, thrust] = np.repeat(clipped[:, 0], SUBSTEPS)
        control[row, : len(acts) * SUBSTEPS, yaw] = np.repeat(clipped[:, 1], SUBSTEPS)
        models.append(_model_for(inst, base, rotated))
    with rollout.Rollout(nthread=0) as pool:
        states, _ = pool.rollout(
            models,
            [mujoco.MjData(base)],
            start,
            control,
            control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
            nstep=steps * SUBSTEPS,
        )
    slides = states[:, SUBSTEPS - 1 :: SUBSTEPS][..., [x, y]]  # [B, steps, 2] after each env step
    if rotated:
        c = np.cos([inst.robot_yaw for inst in instances])[:, None]
        s = np.sin([inst.robot_yaw for inst in instances])[:, None]
        xy = np.stack([c * slides[..., 0] - s * slides[..., 1], s * slides[..., 0] + c * slides[..., 1]], axis=-1)
    else:
        xy = slides
    state = rules.initial_state(list(instances))
    returns = np.zeros(len(instances))
    live = np.ones(len(instances), dtype=bool)
    lengths = np.array([len(a) for a in actions])
    for t in range(steps):
        state, outcome = rules.step(state, xy[:, t], horizon=HORIZON)
        playing = live & (t < lengths)
        returns[playing] += (outcome.reward_dense + outcome.reward_sparse)[playing]
        live &= ~(outcome.terminated | outcome.truncated)
    return returns


def check_robust(
    instances: Sequence[Instance], actions: Sequence[np.ndarray], shift: float = 1e-9
) -> list[RobustCheck]:
    """The return of each recorded episode (``actions[i]`` [T, 2] on ``instances[i]``) under every
    perturbation of :data:`PERTURBATIONS`; ``shift`` is the start's displacement in metres."""
    if len(instances) != len(actions) or not instances:
        raise ValueError("check_robust needs one action sequence per instance, and at least one")
    if not 0 < shift < 1e-3:
        raise ValueError(f"shift must be a displacement in (0, 1e-3) m, got {shift}")
    base = mujoco.MjModel.from_xml_string(load_model_xml())
    table = np.zeros((len(instances), len(PERTURBATIONS)))
    for lo in range(0, len(instances), _BATCH):
        part = slice(lo, lo + _BATCH)
        for variant in range(len(PERTURBATIONS)):
            table[part, variant] = _play(instances[part], actions[part], variant, shift, base)
    return [RobustCheck(inst.seed, tuple(float(r) for r in row)) for inst, row in zip(instances, table, strict=True)]
