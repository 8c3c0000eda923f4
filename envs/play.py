"""Play one episode in every sub-env of a batched env with any policy, and record what happened.

A policy is a callable ``policy(obs, env) -> actions [B, 2]``; if it has ``observe(info, env, live)``
(``live`` [B] bool: the sub-envs whose recorded episode was still running at that step), that is
called after every step (a plan follower uses it to advance its plan). Each sub-env's
first episode is recorded; a sub-env that has ended keeps stepping with zero actions until the
last one ends (its later autoreset episode is ignored), so the batch stays one MuJoCo call.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence

import numpy as np
from tqdm import tqdm

from .env import TaskVectorEnv
from .instances import HORIZON

__all__ = ["EpisodeRecord", "play_episodes"]

Policy = Callable[[dict, TaskVectorEnv], np.ndarray]


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    """One recorded episode."""

    instance_seed: int | None
    episode_return: float
    """Undiscounted return."""
    discounted_return: float
    """Return under ``gamma`` (0.99 by default), discounting from the first step."""
    steps: int
    success: bool
    entries: tuple[int, ...]
    """Env step of each zone change, in order (the step at which the i-th zone was entered)."""
    trajectory: np.ndarray | None = None
    """[steps + 1, 2] robot positions, when recorded."""
    rewards: np.ndarray | None = None
    """[steps] rewards, when recorded."""


def _rows(record: bool | Sequence[int], b: int) -> np.ndarray:
    """The rows ``record`` asks for (True: all of the batch of ``b``), checked."""
    if isinstance(record, bool):
        return np.arange(b) if record else np.zeros(0, dtype=np.int64)
    rows = np.unique(np.asarray(record, dtype=np.int64))
    if len(rows) and not 0 <= rows[0] <= rows[-1] < b:
        raise ValueError(f"rows to record must be rows of the batch of {b}, got {list(record)}")
    return rows


def play_episodes(
    env: TaskVectorEnv,
    policy: Policy,
    obs: dict,
    *,
    gamma: float = 0.99,
    record_trajectories: bool | Sequence[int] = False,
    record_rewards: bool | Sequence[int] = False,
    progress: str | None = None,
) -> list[EpisodeRecord]:
    """Step ``env`` (just reset, its observation ``obs``) until every sub-env's episode ended.

    ``record_trajectories`` / ``record_rewards``: keep the positions / rewards of every episode
    (True) or of the rows listed (the others' records hold None). Recording reads the env and
    changes nothing in it. ``progress``: a label for a bar of env steps (and episodes ended),
    shown on a terminal only."""
    b = env.num_envs
    returns = np.zeros(b)
    discounted = np.zeros(b)
    discount = np.ones(b)
    done = np.zeros(b, dtype=bool)
    steps = np.zeros(b, dtype=np.int64)
    success = np.zeros(b, dtype=bool)
    entries: list[list[int]] = [[] for _ in range(b)]
    seeds: list[int | None] = []
    for inst in env.instances:
        if inst is None:
            raise RuntimeError("play_episodes needs an env that was just reset: reset it first")
        seeds.append(inst.seed)
    path_rows, reward_rows = _rows(record_trajectories, b), _rows(record_rewards, b)
    start = env.world.robot_xy(env.physics_state)
    paths = {int(i): [start[i].copy()] for i in path_rows}
    # [B, H]: each step's reward, of every row (one write per step); the rows asked for are kept.
    rewards_seen = np.zeros((b, HORIZON)) if len(reward_rows) else None
    kept = set(reward_rows.tolist())
    observe = getattr(policy, "observe", None)
    shown = progress is not None and sys.stderr.isatty()
    bar = tqdm(total=HORIZON, desc=progress, unit="step", leave=False, disable=not shown)
    for _ in range(HORIZON):
        actions = np.asarray(policy(obs, env), dtype=np.float64)
        actions = np.where(done[:, None], 0.0, actions)
        obs, reward, terminated, truncated, info = env.step(actions)
        live = ~done
        returns[live] += reward[live]
        discounted[live] += discount[live] * reward[live]
        discount[live] *= gamma
        steps[live] += 1
        for i in np.flatnonzero(live & (info["entered"] >= 0)):
            entries[i].append(int(steps[i]))
        if paths:
            xy = env.world.robot_xy(env.physics_state)
            for i in path_rows[live[path_rows]]:
                paths[int(i)].append(xy[i].copy())
        if rewards_seen is not None:
            rewards_seen[live, steps[live] - 1] = reward[live]
        ended = live & (terminated | truncated)
        success[ended] = info["is_success"][ended]
        if observe is not None:
            observe(info, env, live)
        done |= ended
        if shown:  # nothing to format per step when no bar is drawn
            bar.update(1)
            bar.set_postfix(ended=f"{int(done.sum())}/{b}", refresh=False)
        if done.all():
            break
    bar.close()
    return [
        EpisodeRecord(
            instance_seed=seeds[i],
            episode_return=float(returns[i]),
            discounted_return=float(discounted[i]),
            steps=int(steps[i]),
            success=bool(success[i]),
            entries=tuple(entries[i]),
            trajectory=np.array(paths[i]) if i in paths else None,
            rewards=rewards_seen[i, : steps[i]].copy() if rewards_seen is not None and i in kept else None,
        )
        for i in range(b)
    ]
