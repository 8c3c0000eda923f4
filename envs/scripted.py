"""A greedy scripted policy: steer to the nearest zone that still needs a visit.

No learning, no planning: it is the demo's policy and a sanity check that every task can be solved
through the physics. (The planners' plan-following controller is the serious baseline.)
"""

from __future__ import annotations

import numpy as np

from .rules import N_COLOURS, TaskState, hamming_distance

__all__ = ["greedy_targets", "steer"]


def greedy_targets(state: TaskState, robot_xy: np.ndarray) -> np.ndarray:
    """[B] index of the nearest zone worth entering next (-1 if none)."""
    dist = np.linalg.norm(state.zones - robot_xy[:, None, :], axis=-1)
    if state.colours is None:
        wanted = ~state.visited
    else:
        # Aim for the colour that needs the fewest changes; zones off that colour are wanted.
        targets = np.arange(N_COLOURS)[:, None, None]
        cost = ((targets - state.colours[None]) % N_COLOURS).sum(axis=-1)  # [3, B]
        best = cost.argmin(axis=0)
        wanted = (state.colours != best[:, None]) & (hamming_distance(state.colours) > 0)[:, None]
    dist = np.where(wanted, dist, np.inf)
    target = dist.argmin(axis=1)
    return np.where(np.isfinite(dist.min(axis=1)), target, -1)


def steer(robot_xy: np.ndarray, robot_yaw: np.ndarray, goal_xy: np.ndarray, gain: float = 4.0) -> np.ndarray:
    """[B, 2] actions that turn toward ``goal_xy`` [B, 2] and thrust when roughly facing it."""
    delta = goal_xy - robot_xy
    bearing = np.arctan2(delta[:, 1], delta[:, 0])
    error = (bearing - robot_yaw + np.pi) % (2 * np.pi) - np.pi
    turn = np.clip(gain * error, -1.0, 1.0)
    thrust = np.clip(np.cos(error), 0.0, 1.0) ** 3
    return np.stack([thrust, turn], axis=1)
