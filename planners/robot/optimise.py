"""Trajectory optimisation on the real env: predictive sampling around the scripted controller.

Best-known scores are returns that really happened in the MuJoCo env. The scripted controller
(:mod:`planners.robot.controller`) drives a plan well but not perfectly; this module searches action
sequences near it, in the env itself, for episodes that score more:

1. The **incumbent** of each map starts as the scripted controller's episode, its actions rounded
   to float32 (what is recorded is exactly what was stepped, so a replay is bit-for-bit).
2. A **sweep** walks the incumbent from the start in windows of ``window`` steps. At each window
   start the env's state (physics, rules, controller) is copied into ``samples`` rows; each row
   adds its own smooth noise to the controller's actions for the window, then lets the scripted
   controller finish the episode from wherever that leaves it. The first row adds no noise (the
   controller's own continuation). Every row's score is the episode's true return.
3. If a row's return beats the incumbent's, the incumbent becomes that episode (its prefix and the
   row's recorded actions), and the sweep goes on from the next window along it. Sweeps repeat,
   with fresh noise, until each map has spent ``budget`` env steps.

So the incumbent never gets worse, and whatever it holds is one concrete action sequence. The
order of zones is the plan's; the noise may make the robot enter a zone out of turn, and the
controller then simply carries on with the rest (a zone entered is done), so an order that
works better is kept when it scores more. This is predictive sampling (as in MuJoCo MPC) with the
scripted controller as both the nominal policy and the rollout that scores a sample to the end.

Everything runs batched: every map's samples are rows of one ``TaskVectorEnv``. Noise comes from
a generator seeded by (``seed``, map seed, sweep, window), so a map's result does not depend on
which other maps share the batch (a hand-made instance without a seed is keyed by its position
in the call instead). :func:`replay_actions` re-plays recorded actions in a fresh
env and is what confirms a return before it is offered anywhere.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import sys
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from combrl.envs import HORIZON, Instance, TaskVectorEnv

from ..problems import Plan
from .controller import ControllerParams, PlanFollower, bang_bang

__all__ = [
    "OptimisedEpisode",
    "OptimiserOptions",
    "ReplayMismatch",
    "controller_variants",
    "decode_actions",
    "drive_plans",
    "encode_actions",
    "optimise_episodes",
    "replay_actions",
]


class ReplayMismatch(RuntimeError):
    """Recorded actions, re-played in a fresh env, did not give the recorded return."""


@dataclasses.dataclass(frozen=True)
class OptimiserOptions:
    """How hard and how to search (``budget`` is the knob; the rest rarely needs changing)."""

    budget: int = 200_000
    """Env steps per map spent on samples and on the scripted episodes it starts from (a
    scripted episode is about 1 000). A window begun under budget runs to its end; the walk
    along the incumbent and the final replay are not counted."""
    samples: int = 16
    """Rows per window, the noise-free continuation among them."""
    window: int = 50
    """Steps of noise per sample, and how far a sweep moves along the incumbent per window."""
    knot: int = 10
    """The noise holds each value for this many steps (smooth enough for the robot to follow)."""
    noise: tuple[float, float] = (0.3, 0.3)
    """Standard deviation of the noise on (thrust, yaw command), in action units."""
    plans: str = "best"
    """With several candidate plans per map: ``best`` searches from the plan whose scripted
    episode scores most; ``each`` searches from every plan with an equal share of the budget
    and keeps the best result (for TimedTSP, where a plan that ends early when driven as it is
    may still be the one that meets every deadline after the search)."""
    variants: int = 8
    """Controller gains to finish a sample with: the given ones and ``variants - 1`` with some
    gains drawn afresh (:func:`controller_variants`); each sample but the noise-free one picks one."""
    seed: int = 0

    def __post_init__(self) -> None:
        for name, low in (("budget", 1), ("samples", 2), ("window", 1), ("knot", 1), ("variants", 1), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.plans not in ("best", "each"):
            raise ValueError(f"plans must be 'best' or 'each', got {self.plans!r}")
        noise = np.asarray(self.noise, dtype=object)
        if noise.shape != (2,) or not all(isinstance(s, int | float) and np.isfinite(s) and s > 0 for s in noise):
            raise ValueError(f"noise must be two finite standard deviations > 0, got {self.noise!r}")

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "noise": list(self.noise)}


@dataclasses.dataclass(frozen=True)
class OptimisedEpisode:
    """The best episode found on one map, and what it took."""

    instance: Instance
    episode_return: float
    actions: np.ndarray
    """[steps, 2] float32: the episode's actions, from reset to its end."""
    success: bool
    scripted_return: float
    """The scripted controller's best return on this map over the plans given (where the
    search started)."""
    plan: Plan
    """The plan the search started from and followed."""
    env_steps: int
    """Env steps the search spent on this map (the scripted episode included)."""
    improvements: int
    """How many times the incumbent was replaced."""

    @property
    def steps(self) -> int:
        return len(self.actions)


def encode_actions(actions: np.ndarray) -> str:
    """[T, 2] float32 actions as text (zlib-compressed, base64) for a JSON provenance record."""
    data = np.ascontiguousarray(actions, dtype="<f4")
    if data.ndim != 2 or data.shape[1] != 2:
        raise ValueError(f"actions must be [T, 2], got shape {data.shape}")
    return base64.b64encode(zlib.compress(data.tobytes(), 9)).decode("ascii")


def decode_actions(text: str) -> np.ndarray:
    """The inverse of :func:`encode_actions`; anything else is a ``ValueError`` saying what it is."""
    if not isinstance(text, str):
        raise ValueError(f"encoded actions must be a base64 text, got {type(text).__name__}")
    try:
        raw = zlib.decompress(base64.b64decode(text.encode("ascii"), validate=True))
    except (binascii.Error, UnicodeEncodeError, zlib.error) as error:
        raise ValueError(f"encoded actions are not zlib-compressed base64 ({error})") from None
    if len(raw) % 8:
        raise ValueError(f"encoded actions hold {len(raw)} bytes, not a whole number of (thrust, yaw) pairs")
    return np.frombuffer(raw, dtype="<f4").reshape(-1, 2).astype(np.float32)


def _as_float32(actions: np.ndarray) -> np.ndarray:
    """Actions clipped and rounded to float32 (returned as float64 for the env), the yaw command
    to -1, 0 or +1 (:func:`planners.robot.controller.bang_bang`: a searched episode must reproduce under
    any arithmetic, and partial yaw commands would make it hang on the last bit). The values that
    are stepped are exactly the values that are recorded."""
    clean = np.clip(actions, -1.0, 1.0)
    clean[..., 1] = bang_bang(clean[..., 1])
    return clean.astype(np.float32).astype(np.float64)


def replay_actions(instances: Sequence[Instance], actions: Sequence[np.ndarray]) -> list[tuple[float, bool]]:
    """(return, success) of each recorded action sequence, re-played from reset in a fresh env.

    Each sequence must be a whole episode: a ``ValueError`` names one that ends before its last
    action or has not ended after it."""
    if len(instances) != len(actions) or not instances:
        raise ValueError("replay_actions needs one action sequence per instance, and at least one")
    for seq in actions:
        if np.asarray(seq).ndim != 2 or np.asarray(seq).shape[1] != 2 or not 1 <= len(seq) <= HORIZON:
            raise ValueError(f"an action sequence must be [T, 2] with 1 <= T <= {HORIZON}, got {np.shape(seq)}")
    env = TaskVectorEnv(instances[0].task, len(instances), n_zones=instances[0].n_zones)
    env.reset(seed=0, options={"instances": list(instances)})
    lengths = np.array([len(a) for a in actions])
    table = np.zeros((len(instances), int(lengths.max()), 2))
    for i, seq in enumerate(actions):
        table[i, : len(seq)] = np.asarray(seq, dtype=np.float32)
    returns = np.zeros(len(instances))
    success = np.zeros(len(instances), dtype=bool)
    ended_at = np.zeros(len(instances), dtype=np.int64)  # 0: still running
    for t in range(table.shape[1]):
        _, reward, terminated, truncated, info = env.step(table[:, t])
        live = (ended_at == 0) & (t < lengths)
        returns[live] += reward[live]
        ended = live & (terminated | truncated)
        success[ended] = info["is_success"][ended]
        ended_at[ended] = t + 1
    env.close()
    # A recorded episode is a whole one: its actions stop exactly where it ended. A shorter list
    # would certify the return of an episode cut off (ColourMatch rewards can be negative).
    wrong = np.flatnonzero(ended_at != lengths)
    if len(wrong):
        i = int(wrong[0])
        raise ValueError(
            f"{instances[i].task} map {instances[i].seed}: {lengths[i]} recorded actions, but the episode "
            + (f"ended after {ended_at[i]}" if ended_at[i] else "had not ended after them")
            + "; a recorded episode holds every action up to its end, and none after"
        )
    return [(float(r), bool(s)) for r, s in zip(returns, success, strict=True)]


def drive_plans(
    instances: Sequence[Instance], plans: Sequence[Plan], params: ControllerParams | None = None
) -> list[tuple[float, bool, np.ndarray]]:
    """(return, success, actions [T, 2] float32) of the scripted controller driving ``plans[i]`` on
    ``instances[i]``, with the actions recorded as :func:`optimise_episodes` records them, so that
    :func:`replay_actions` gives each return back exactly. This is how a best-known score stored
    with its plan alone (the scripted baseline) becomes an episode that can be retimed."""
    if len(instances) != len(plans) or not instances:
        raise ValueError("drive_plans needs one plan per instance, and at least one instance")
    env = TaskVectorEnv(instances[0].task, len(instances), n_zones=instances[0].n_zones)
    env.reset(seed=0, options={"instances": list(instances)})
    returns, success, lengths, actions = _drive(env, PlanFollower(env, plans, params))
    env.close()
    return [(float(returns[i]), bool(success[i]), actions[i, : lengths[i]].copy()) for i in range(len(instances))]


def controller_variants(params: ControllerParams | None, count: int, seed: int) -> list[ControllerParams]:
    """``params`` (default gains if None) and ``count - 1`` variants of them from ``seed``: the
    corner speed, braking, speed gain, thrust power, look-ahead and entry margin, the gains that
    trade safety for time, are drawn from fixed ranges (where the default controller still
    works); the other gains stay as given."""
    base = params or ControllerParams()
    rng = np.random.default_rng([seed, 0x5EED])
    variants = [base]
    for _ in range(count - 1):
        variants.append(
            dataclasses.replace(
                base,
                entry_margin=float(rng.uniform(-0.12, 0.0)),
                corner_speed=float(rng.uniform(0.2, 0.8)),
                braking=float(rng.uniform(3.0, 8.0)),
                speed_gain=float(rng.uniform(3.0, 9.0)),
                thrust_power=float(rng.uniform(1.5, 3.5)),
                lookahead=float(rng.uniform(0.0, 0.06)),
            )
        )
    return variants


class _Mixture:
    """One policy over the rows of an env: row i follows ``followers[choice[i]]``.

    The followers differ in their gains only. Where a plan stands (the queues, the last zone
    entered) depends on what happened in the env, not on the gains, so they share one plan
    state: only the first observes the steps (a ColourMatch episode that goes off plan is planned
    again once, not once per follower), and a TSP queue's visited zones, dropped by whichever
    follower looks first, are the same for all."""

    def __init__(self, followers: list[PlanFollower], choice: np.ndarray) -> None:
        self.followers, self.choice = followers, choice
        for f in followers[1:]:
            f.queues, f.last_entered = followers[0].queues, followers[0].last_entered

    def __call__(self, obs: dict[str, np.ndarray], env: TaskVectorEnv) -> np.ndarray:
        actions = np.stack([f(obs, env) for f in self.followers])  # [P, B, 2]
        return actions[self.choice, np.arange(len(self.choice))]

    def observe(self, info: dict[str, Any], env: TaskVectorEnv, live: np.ndarray) -> None:
        self.followers[0].observe(info, env, live)


def _drive(
    env: TaskVectorEnv,
    follower: PlanFollower | _Mixture,
    noise: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step ``env`` under the controller (plus ``noise`` [B, W, 2] for its first W steps) until
    every row's episode ends. Returns the rows' (returns, success, lengths, actions [B, L, 2]
    float32)."""
    b = env.num_envs
    t0 = int(env.task_state.t.max()) if env.task_state is not None else 0
    horizon = HORIZON - t0
    returns, success = np.zeros(b), np.zeros(b, dtype=bool)
    lengths = np.full(b, horizon)
    done = np.zeros(b, dtype=bool)
    recorded = np.zeros((b, horizon, 2), dtype=np.float32)
    obs = env.observation()
    for k in range(horizon):
        actions = np.asarray(follower(obs, env), dtype=np.float64)
        if noise is not None and k < noise.shape[1]:
            actions = actions + noise[:, k]
        actions = np.where(done[:, None], 0.0, _as_float32(actions))
        recorded[:, k] = actions
        obs, reward, terminated, truncated, info = env.step(actions)
        live = ~done
        returns[live] += reward[live]
        ended = live & (terminated | truncated)
        success[ended] = info["is_success"][ended]
        lengths[ended] = k + 1
        follower.observe(info, env, live)
        done |= ended
        if done.all():
            break
    return returns, success, lengths, recorded


def _copy_follower_rows(source: PlanFollower, target: PlanFollower, rows: np.ndarray) -> None:
    """Make ``target``'s row j follow the plan where ``source``'s row ``rows[j]`` stands."""
    target.queues = [list(source.queues[r]) for r in rows]
    target.last_entered = source.last_entered[rows].copy()


def _map_generator(
    seed: int, instance: Instance, index: int, stream: int, sweep: int, start: int
) -> np.random.Generator:
    # A hand-made instance has no seed: its position in the call stands in for one. ``stream``
    # tells apart the searches of one map from different plans (0 keeps the key of one search).
    key = instance.seed if instance.seed is not None else -1 - index
    return np.random.default_rng(
        [seed, key & 0xFFFFFFFF, key >> 32 & 0xFFFFFFFF, sweep, start] + ([stream] if stream else [])
    )


def optimise_episodes(
    instances: Sequence[Instance],
    plans: Sequence[Plan | Sequence[Plan]],
    options: OptimiserOptions | None = None,
    params: ControllerParams | None = None,
    *,
    progress: str | None = None,
) -> list[OptimisedEpisode]:
    """The best episode found on each instance by predictive sampling (module docstring).

    ``plans``: one plan per instance, or several: the scripted controller drives each, and the
    search starts from the best of them (``planners.candidate_plans`` makes such a set). Every
    returned episode has been re-played from its recorded actions in a fresh env and gave
    exactly its return (else :class:`ReplayMismatch`). ``progress``: a label for a bar on a
    terminal (env steps spent, summed over maps)."""
    options = options or OptimiserOptions()
    if len(instances) != len(plans) or not instances:
        raise ValueError("optimise_episodes needs one plan per instance, and at least one instance")
    task = instances[0].task
    if any(inst.task != task for inst in instances):
        raise ValueError("optimise_episodes takes instances of one task at a time")
    candidates = [[p] if isinstance(p, Plan) else list(p) for p in plans]
    if any(not c for c in candidates):
        raise ValueError("every instance needs at least one plan")
    everyone = np.full(len(instances), options.budget, dtype=np.int64)
    if options.plans == "best" or all(len(c) == 1 for c in candidates):
        return _search(instances, candidates, everyone, [0] * len(instances), options, params, progress)
    # One search per (map, plan), the map's budget shared out; the best of a map's searches wins.
    entries = [(i, j) for i, c in enumerate(candidates) for j in range(len(c))]
    budgets = np.array([max(1, options.budget // len(candidates[i])) for i, _ in entries], dtype=np.int64)
    found = _search(
        [instances[i] for i, _ in entries],
        [[candidates[i][j]] for i, j in entries],
        budgets,
        [j for _, j in entries],
        options,
        params,
        progress,
    )
    results = []
    for i in range(len(instances)):
        mine = [found[e] for e, (owner, _) in enumerate(entries) if owner == i]
        winner = max(mine, key=lambda e: e.episode_return)  # the first of equals: the earlier plan
        results.append(
            dataclasses.replace(
                winner,
                scripted_return=max(e.scripted_return for e in mine),
                env_steps=sum(e.env_steps for e in mine),
            )
        )
    return results


def _search(
    instances: Sequence[Instance],
    candidates: list[list[Plan]],
    budgets: np.ndarray,
    streams: list[int],
    options: OptimiserOptions,
    params: ControllerParams | None,
    progress: str | None,
) -> list[OptimisedEpisode]:
    """The search of :func:`optimise_episodes`: map i starts from the best scripted episode of
    ``candidates[i]`` and spends ``budgets[i]`` env steps; ``streams[i]`` keys its noise."""
    task, n_zones = instances[0].task, instances[0].n_zones
    m, k = len(instances), options.samples

    # The scripted episode of every candidate plan; each map's best is its first incumbent,
    # and its plan the one the search follows.
    owner = np.repeat(np.arange(m), [len(c) for c in candidates])
    flat = [p for c in candidates for p in c]
    driven = drive_plans([instances[int(i)] for i in owner], flat, params)
    returns = np.array([r for r, _, _ in driven])
    lengths = np.array([len(a) for _, _, a in driven])
    chosen = [int(np.flatnonzero(owner == i)[np.argmax(returns[owner == i])]) for i in range(m)]
    followed = [flat[c] for c in chosen]
    scripted = returns[chosen]
    best = scripted.copy()
    incumbent = [driven[c][2] for c in chosen]
    used = np.array([lengths[owner == i].sum() for i in range(m)], dtype=np.int64)
    nominal = TaskVectorEnv(task, m, n_zones=n_zones)
    improvements = np.zeros(m, dtype=np.int64)
    bar = tqdm(
        total=int(budgets.sum()),
        desc=progress,
        unit="step",
        unit_scale=True,
        leave=False,
        disable=progress is None or not sys.stderr.isatty(),
    )
    bar.update(int(used.sum()))
    samples_env: TaskVectorEnv | None = None
    variants = controller_variants(params, options.variants, options.seed)
    sweep = 0
    while (used < budgets).any():
        # One sweep: the nominal rows walk along their incumbents window by window.
        nominal.reset(seed=0, options={"instances": list(instances)})
        walker = PlanFollower(nominal, followed, params)
        prefix = np.zeros(m)  # return collected by each incumbent before the window
        start = 0
        while True:
            active = np.flatnonzero((used < budgets) & (np.array([len(a) for a in incumbent]) > start))
            if start >= HORIZON or not len(active):
                break
            rows = np.repeat(active, k)
            if samples_env is None or samples_env.num_envs != len(rows):
                if samples_env is not None:  # fewer maps left: a smaller batch (and thread pool)
                    samples_env.close()
                samples_env = TaskVectorEnv(task, len(rows), n_zones=n_zones)
            env = samples_env
            env.restore(nominal.snapshot(rows))
            followers = [PlanFollower(env, [followed[r] for r in rows], v) for v in variants]
            for follower in followers:
                _copy_follower_rows(walker, follower, rows)
            noise = np.zeros((len(rows), options.window, 2))
            choice = np.zeros(len(rows), dtype=np.intp)
            for j, i in enumerate(active):
                rng = _map_generator(options.seed, instances[int(i)], int(i), streams[int(i)], sweep, start)
                draws = rng.normal(0.0, options.noise, size=(k - 1, -(-options.window // options.knot), 2))
                noise[j * k + 1 : (j + 1) * k] = np.repeat(draws, options.knot, axis=1)[:, : options.window]
                choice[j * k + 1 : (j + 1) * k] = rng.integers(len(variants), size=k - 1)
            policy = followers[0] if len(variants) == 1 else _Mixture(followers, choice)
            returns, _, lengths, actions = _drive(env, policy, noise)
            for j, i in enumerate(active):
                block = slice(j * k, (j + 1) * k)
                spent_here = int(lengths[block].sum())
                used[i] += spent_here
                bar.update(spent_here)
                totals = prefix[i] + returns[block]
                winner = int(np.argmax(totals))
                if totals[winner] > best[i] + 1e-9:
                    row = j * k + winner
                    incumbent[i] = np.concatenate([incumbent[i][:start], actions[row, : lengths[row]]])
                    best[i] = float(totals[winner])
                    improvements[i] += 1
            bar.set_postfix(mean_return=f"{best.mean():.3f}", refresh=False)
            # Advance the nominal rows one window along their (possibly new) incumbents: the
            # window's actions gathered once (zero past an episode's end), then stepped.
            ends = np.array([len(a) for a in incumbent])
            window = np.zeros((m, options.window, 2))
            for row, episode in enumerate(incumbent):
                segment = episode[start : start + options.window]
                window[row, : len(segment)] = segment
            for s in range(options.window):
                walker(nominal.observation(), nominal)  # keeps the walker's plan queues where the nominal stands
                _, reward, _, _, info = nominal.step(window[:, s])
                live = start + s < ends
                prefix[live] += reward[live]
                walker.observe(info, nominal, live)
            start += options.window
        sweep += 1
    bar.close()
    if samples_env is not None:
        samples_env.close()
    nominal.close()

    replayed = replay_actions(instances, incumbent)
    for inst, (ret, _), claimed in zip(instances, replayed, best, strict=True):
        # The search summed the prefix and the rest apart, so the last bit may differ; what is
        # returned is the replay's sum, from reset, as every later replay adds it up.
        if abs(ret - claimed) > 1e-9:
            raise ReplayMismatch(
                f"{task} map {inst.seed}: the optimised actions re-played to {ret:.6f}, not the "
                f"{claimed:.6f} the search recorded; the env does not step reproducibly here"
            )
    return [
        OptimisedEpisode(
            instance=instances[i],
            episode_return=replayed[i][0],
            actions=incumbent[i],
            success=bool(replayed[i][1]),
            scripted_return=float(scripted[i]),
            plan=followed[i],
            env_steps=int(used[i]),
            improvements=int(improvements[i]),
        )
        for i in range(m)
    ]
