"""The MuJoCo world: one Point-robot model per process, stepped for a whole batch in one call.

The physics state of B robots lives in one [B, nstate] array (MuJoCo's ``mjSTATE_FULLPHYSICS``
layout: time, qpos, qvel). A step hands that array and the controls to ``mujoco.rollout``, which
runs the 10 substeps of every robot in C, on a thread pool when the batch is large enough to pay
for it. The single env and the batched env both step this way, so they run the same arithmetic.
"""

from __future__ import annotations

import os
from importlib import resources

import mujoco
import numpy as np
from mujoco import rollout

from .instances import Instance

__all__ = ["INTEGRATORS", "SUBSTEPS", "PointWorld", "load_model_xml"]

SUBSTEPS = 10
"""Physics steps of 2 ms per env step: env dt = 0.02 s."""
MAX_SPEED = 1.5
"""Terminal speed under full thrust (m/s); the velocity features are scaled by it."""
MAX_YAW_RATE = 3.0
"""Yaw rate under a full yaw command (rad/s)."""
INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
_THREADED_BATCH = 64
"""Below this batch size the thread pool's hand-off costs more than it saves (measured)."""
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL_SPEC = mujoco.mjtState.mjSTATE_CTRL


def load_model_xml() -> str:
    """The robot's MJCF, shipped as package data."""
    return resources.files("combrl.envs").joinpath("assets/point.xml").read_text()


def _default_threads() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _as_slice(indices: list[int]) -> slice | list[int]:
    """Adjacent state columns as a slice, so that reading them is a view, not a gather."""
    if indices[1] == indices[0] + 1:
        return slice(int(indices[0]), int(indices[0]) + 2)
    return [int(i) for i in indices]


class PointWorld:
    """Physics for a batch of B Point robots sharing one ``MjModel``.

    Args:
        batch_size: B.
        integrator: ``"Euler"`` (the reference's; partial yaw commands chatter, SPEC section 1) or
            ``"implicitfast"`` (the intended first-order yaw servo).
        num_threads: threads for ``mujoco.rollout``; default: all cores when B >= 64, else the
            calling thread only.
    """

    def __init__(self, batch_size: int, integrator: str = "Euler", num_threads: int | None = None):
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {integrator!r}; choose one of {list(INTEGRATORS)}")
        self.batch_size = batch_size
        self.integrator = integrator
        self.model = mujoco.MjModel.from_xml_string(load_model_xml())
        self.model.opt.integrator = INTEGRATORS[integrator]
        if num_threads is None:
            num_threads = _default_threads() if batch_size >= _THREADED_BATCH else 0
        if num_threads < 0:
            raise ValueError(f"num_threads must be >= 0, got {num_threads}")
        self.num_threads = num_threads

        # MuJoCo names resolved once: state offsets of the joints and the actuator order.
        model = self.model
        self.nstate = mujoco.mj_stateSize(model, _STATE_SPEC)
        qpos0 = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
        qvel0 = qpos0 + model.nq
        x, y, z = (model.joint(name).id for name in ("x", "y", "z"))
        self._qpos_xy = _as_slice([qpos0 + model.jnt_qposadr[x], qpos0 + model.jnt_qposadr[y]])
        self._qpos_yaw = qpos0 + model.jnt_qposadr[z]
        self._qvel_xy = _as_slice([qvel0 + model.jnt_dofadr[x], qvel0 + model.jnt_dofadr[y]])
        self._qvel_yaw = qvel0 + model.jnt_dofadr[z]
        self._ctrl_thrust = model.actuator("thrust").id
        self._ctrl_yaw = model.actuator("yaw").id

        # Preallocated buffers: the hot path allocates nothing but the returned state.
        self._pool = rollout.Rollout(nthread=num_threads)
        self._models = [model] * batch_size
        self._datas = [mujoco.MjData(model) for _ in range(max(1, num_threads))]
        self._control = np.zeros((batch_size, SUBSTEPS, model.nu))
        self._trajectory = np.zeros((batch_size, SUBSTEPS, self.nstate))
        self._sensordata = np.zeros((batch_size, SUBSTEPS, model.nsensordata))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def initial_state(self, instances: list[Instance]) -> np.ndarray:
        """[K, nstate] robots at rest at each instance's start pose."""
        state = np.zeros((len(instances), self.nstate))
        for row, inst in zip(state, instances, strict=True):
            row[self._qpos_xy] = inst.robot_xy
            row[self._qpos_yaw] = inst.robot_yaw
        return state

    def step(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Advance [B, nstate] by one env step under [B, 2] actions already clipped to [-1, 1]."""
        if self._pool is None:
            raise RuntimeError("this world was closed")
        self._control[:, :, self._ctrl_thrust] = actions[:, None, 0]
        self._control[:, :, self._ctrl_yaw] = actions[:, None, 1]
        self._pool.rollout(
            self._models,
            self._datas,
            np.ascontiguousarray(state),
            self._control,
            control_spec=_CTRL_SPEC.value,
            skip_checks=True,
            nstep=SUBSTEPS,
            initial_warmstart=None,
            state=self._trajectory,
            sensordata=self._sensordata,
            chunk_size=max(1, self.batch_size // (10 * max(1, self.num_threads))),
        )
        return self._trajectory[:, -1].copy()

    # --- readouts from the [B, nstate] array --------------------------------------------------
    def robot_xy(self, state: np.ndarray) -> np.ndarray:
        return state[:, self._qpos_xy]

    def robot_yaw(self, state: np.ndarray) -> np.ndarray:
        return state[:, self._qpos_yaw]

    def robot_velocity(self, state: np.ndarray) -> np.ndarray:
        """[B, 2] world-frame velocity of the robot body (the slides are world-aligned here)."""
        return state[:, self._qvel_xy]

    def robot_yaw_rate(self, state: np.ndarray) -> np.ndarray:
        return state[:, self._qvel_yaw]

    def agent_observation(self, state: np.ndarray, t: np.ndarray, horizon: int) -> np.ndarray:
        """[B, 8] float32 [1 - t/H, x/3, y/3, cos θ, sin θ, vx/1.5, vy/1.5, ω/3] (SPEC section 4)."""
        yaw = state[:, self._qpos_yaw]
        out = np.empty((len(state), 8), dtype=np.float32)
        out[:, 0] = 1.0 - t / horizon
        out[:, 1:3] = state[:, self._qpos_xy] / 3.0
        out[:, 3] = np.cos(yaw)
        out[:, 4] = np.sin(yaw)
        out[:, 5:7] = state[:, self._qvel_xy] / MAX_SPEED
        out[:, 7] = state[:, self._qvel_yaw] / MAX_YAW_RATE
        return out
