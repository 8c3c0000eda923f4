"""The evaluation runner: a policy on an instance set, every episode recorded.

All episodes of one evaluation (instances × episodes, 500 by default) run as one batched env,
so the physics is one ``mujoco.rollout`` call per step whatever the policy. Every episode goes
into the store's ``episodes`` table and is offered to the best-known scores, which only rise.

Policies are named by a spec string:

* ``scripted`` — the exact planner + the scripted plan-following controller (no learning);
* ``random`` — uniform random actions;
* ``package.module:factory`` — any callable: ``factory(env)`` returns ``policy(obs, env) ->
  actions [B, 2]`` (optionally with ``observe(info, env, live)``);
* the path of a training checkpoint (``checkpoint.pt`` of ``combrl train``): its Gaussian
  policy, sampled from a generator seeded by the evaluation seed.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import importlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from combrl import envs
from combrl.envs import Instance, TaskVectorEnv
from combrl.envs.play import Policy, play_episodes

from .references import ensure_references
from .store import BestKnownStore, EpisodeRow

if TYPE_CHECKING:  # planners and rl load only for the policies that need them
    from combrl.planners import Plan
    from combrl.planners.robot import PlanFollower
    from combrl.rl.policy import CheckpointPolicy, Network

__all__ = [
    "EvaluationResult",
    "PolicyError",
    "RandomPolicy",
    "distinct_maps",
    "evaluate",
    "policy_env",
    "policy_factory",
]

EVAL_GAMMA = 0.99
"""γ_eval of the discounted return recorded beside the undiscounted one (the paper's Table 1)."""

PolicyFactory = Callable[[TaskVectorEnv, int], Policy]
"""``factory(env, seed) -> policy`` for :func:`envs.play.play_episodes` (see :func:`policy_factory`)."""


class PolicyError(ValueError):
    """A policy spec names nothing usable: the message says what was looked for."""


class RandomPolicy:
    """Uniform random actions in [-1, 1]², from its own generator."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: dict[str, np.ndarray], env: TaskVectorEnv) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(env.num_envs, 2))


def _scripted_factory(env: TaskVectorEnv, seed: int) -> PlanFollower:
    from combrl.planners.robot import PlanFollower, plan_instance

    instances = [inst for inst in env.instances if inst is not None]
    if len(instances) != env.num_envs:
        raise RuntimeError("the scripted policy plans the instances of the env: reset it first")
    # Plan each distinct instance once and reuse it for every episode. Keyed on the Instance
    # itself (hashable, compared field by field), not its seed: an edited map keeps its seed.
    plans: dict[Instance, Plan] = {}
    for inst in instances:
        if inst not in plans:
            plans[inst] = plan_instance(inst)
    return PlanFollower(env, [plans[inst] for inst in instances])


class _CheckpointFactory:
    """``factory(env, seed)`` of a flat checkpoint's policy; ``controller`` says which env it drives."""

    def __init__(self, model: Network, controller: str) -> None:
        self.model = model
        self.controller = controller  # a plan-following policy drives in the goal env (policy_env)

    def __call__(self, env: TaskVectorEnv, seed: int) -> CheckpointPolicy:
        from combrl.rl.policy import CheckpointPolicy

        return CheckpointPolicy(self.model, seed)


class _HierarchyFactory:
    """``factory(env, seed)`` of a hierarchical checkpoint's policy (both levels sampled)."""

    def __init__(self, loaded: tuple) -> None:
        self.controller, self.high, self.low, self.config, _ = loaded
        self.high_level = "learned"
        """Zone-goals: its learned high level, or a rule in its place (``rl.hierarchy.HIGH_LEVEL_RULES``)."""

    def __call__(self, env: TaskVectorEnv, seed: int) -> Policy:
        from combrl.rl.hierarchy import HierarchicalPolicy

        return HierarchicalPolicy(self.controller, self.high, self.low, self.config, env, seed, self.high_level)


def _checkpoint_factory(path: Path, task: str) -> tuple[PolicyFactory, str]:
    from combrl.rl import HRL_CONTROLLERS
    from combrl.rl.checkpoint import CheckpointError, load_checkpoint
    from combrl.rl.hierarchy import hierarchy_from_checkpoint
    from combrl.rl.policy import policy_from_checkpoint
    from combrl.rl.training import controller_of

    try:
        data = load_checkpoint(path, task=task)  # read once, then built as what it holds
        if controller_of(data) in HRL_CONTROLLERS:
            loaded = hierarchy_from_checkpoint(data, path)
            return _HierarchyFactory(loaded), f"{loaded[4]['preset']}@{loaded[4]['frames']}"
        model, meta = policy_from_checkpoint(data, path)
    except CheckpointError as error:
        raise PolicyError(str(error)) from None
    factory = _CheckpointFactory(model, meta["controller"])
    name = "plan-following" if meta["controller"] == "plan-following" else meta["preset"]
    return factory, f"{name}@{meta['frames']}"


def policy_identity(spec: str) -> str:
    """What an evaluation evaluated, as the store keeps it (``policy_id``): the spec, and for a
    checkpoint (file or run folder) the start of its file's SHA-256, so that two checkpoints
    with one method name (``ppo-0.99@1024``, say) are never taken for the same evaluation."""
    path = Path(spec)
    file = path / "checkpoint.pt" if path.is_dir() else path
    if not file.is_file():
        return spec
    digest = hashlib.sha256()
    with open(file, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return f"{spec}@sha256:{digest.hexdigest()[:16]}"


def policy_factory(spec: str, task: str) -> tuple[PolicyFactory, str]:
    """(factory(env, seed) -> policy, method name) for a policy spec (see the module doc)."""
    if spec == "scripted":
        return _scripted_factory, "scripted"
    if spec == "random":
        return (lambda env, seed: RandomPolicy(seed)), "random"
    path = Path(spec)
    if path.is_dir() and (path / "checkpoint.pt").is_file():  # a run folder, as train --resume takes
        return _checkpoint_factory(path / "checkpoint.pt", task)
    if path.is_dir():
        raise PolicyError(
            f"{spec} is a folder without a checkpoint.pt: pass a training run folder or its checkpoint file"
        )
    if path.exists():
        return _checkpoint_factory(path, task)
    if ":" in spec:
        module_name, _, attr = spec.partition(":")
        try:
            factory = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as error:
            raise PolicyError(f"cannot load policy {spec!r}: {error}") from None
        if not callable(factory):
            raise PolicyError(f"policy {spec!r} is not callable")
        return (lambda env, seed: _UserPolicy(spec, factory, env)), spec
    raise PolicyError(
        f"unknown policy {spec!r}: expected 'scripted', 'random', a module:callable, or the path "
        "of an existing checkpoint file or training run folder"
    )


class _UserPolicy:
    """A ``module:callable`` policy, held to its contract: ``factory(env)`` returns
    ``policy(obs, env) -> actions [B, 2]``. What the user's code gets wrong (a signature, an
    exception, a wrong shape) becomes a PolicyError naming the spec, not a traceback from the
    middle of the evaluation."""

    def __init__(self, spec: str, factory: Callable[[TaskVectorEnv], Any], env: TaskVectorEnv) -> None:
        self.spec = spec
        try:
            self.policy = factory(env)
        except Exception as error:
            raise PolicyError(f"policy {spec!r}: factory(env) failed: {type(error).__name__}: {error}") from error
        if not callable(self.policy):
            raise PolicyError(
                f"policy {spec!r}: factory(env) must return a callable policy(obs, env), "
                f"got {type(self.policy).__name__}"
            )
        if hasattr(self.policy, "observe"):
            self.observe = self._observe

    def __call__(self, obs: dict[str, np.ndarray], env: TaskVectorEnv) -> np.ndarray:
        try:
            actions = np.asarray(self.policy(obs, env), dtype=np.float64)
        except Exception as error:
            raise PolicyError(f"policy {self.spec!r} raised {type(error).__name__}: {error}") from error
        if actions.shape != (env.num_envs, 2):
            raise PolicyError(
                f"policy {self.spec!r} returned actions of shape {actions.shape}; "
                f"expected ({env.num_envs}, 2), one [thrust, turn] row per env"
            )
        return actions

    def _observe(self, info: dict[str, Any], env: TaskVectorEnv, live: np.ndarray) -> None:
        try:
            self.policy.observe(info, env, live)
        except Exception as error:
            raise PolicyError(
                f"policy {self.spec!r}: observe(info, env, live) raised {type(error).__name__}: {error}"
            ) from error


def distinct_maps(seeds: Sequence[int], hint: str = "") -> None:
    """Refuse a list of instance seeds that names a map twice, naming those maps."""
    repeated = sorted(s for s, n in collections.Counter(seeds).items() if n > 1)
    if repeated:
        raise ValueError(
            f"maps {repeated[:5]} are listed more than once: list each map once" + (f", and {hint}" if hint else "")
        )


def policy_env(factory: PolicyFactory, task: str, num_envs: int, **env_kwargs: Any) -> TaskVectorEnv:
    """The batched env that a factory of :func:`policy_factory` drives, ``num_envs`` wide
    (``env_kwargs``, e.g. ``render_mode``, go to the env): a checkpoint's training env in its
    evaluation form (the goal env of a plan-following or Zone-goals agent, the Ordered env of
    the TSP-solver, each returning the task's reward, which is what counts), the task env for
    every other policy. The evaluation and the videos both use it."""
    controller = getattr(factory, "controller", "flat")
    if controller == "flat":
        return TaskVectorEnv(task, num_envs, **env_kwargs)
    from combrl.rl.training import make_env

    return make_env(task, num_envs, controller, evaluation=True, **env_kwargs)


@dataclasses.dataclass(frozen=True)
class EvaluationResult:
    """Scores of one evaluation. Arrays are [I, E] (instances × episodes)."""

    method: str
    task: str
    instance_seeds: tuple[int, ...]
    returns: np.ndarray
    returns_099: np.ndarray
    lengths: np.ndarray
    success: np.ndarray
    new_best: int
    """Episodes that raised their instance's best-known score."""
    added: int = 0
    """Episode rows new to the store (0 without a store)."""
    replaced: int = 0
    """Rows of this same evaluation run before (same method, seeds, maps), now replaced."""
    episodes: tuple[EpisodeRow, ...] = ()
    """Every episode as the store keeps it, instance-major."""


MAX_STORED_SEED = 2**63 - 1
"""The largest seed the store can keep (an SQLite INTEGER)."""
MAX_EPISODES = 100_000
"""The most episodes one evaluation plays (all in one batched env: about 500 bytes a row)."""


def evaluate(
    policy: str,
    task: str,
    *,
    seeds: Sequence[int] = envs.EVALUATION_SEEDS,
    episodes: int = 5,
    seed: int = 0,
    store: BestKnownStore | None = None,
    method: str | None = None,
    train_seed: int = 0,
    version: str = "unknown",
    progress: bool = False,
    high_level: str = "learned",
    traces: bool = True,
) -> EvaluationResult:
    """Evaluate ``policy`` on ``task``: ``episodes`` episodes on each instance seed.

    ``seed`` seeds the env and the policy: the same arguments give identical numbers.
    With a ``store``, every episode is recorded and offered to the best-known scores.
    ``progress`` shows a bar of episodes on a terminal. ``high_level``: a Zone-goals checkpoint's
    goals from its learned high level or from a rule with the same low level (``uniform``,
    ``nearest``, ``earliest-deadline``: an ablation, recorded as ``<method>[<rule>]``).
    ``traces``: record each episode's rewards, and the robot's path on the first map, for a
    report's figures (False: the returns and entries only, about a tenth of the bytes).
    """
    task = envs.canonical_task_name(task)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    # Checked before anything runs: the store keeps seeds as SQLite integers (signed 64-bit),
    # so a larger one would only fail at the write, after the whole evaluation.
    for name, value in (("seed", seed), ("train_seed", train_seed)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value <= MAX_STORED_SEED:
            raise ValueError(f"{name} must be an integer in 0 … {MAX_STORED_SEED} (2**63 - 1), got {value!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no instances to evaluate on")
    if len(seeds) * episodes > MAX_EPISODES:
        raise ValueError(
            f"{len(seeds)} maps x {episodes} episodes is {len(seeds) * episodes:,} episodes, more than the "
            f"{MAX_EPISODES:,} one evaluation plays in one batch: ask for fewer episodes, or split the maps"
        )
    # The episodes of a repeated map would share keys in the store.
    distinct_maps(seeds, hint="ask for more episodes per map instead")
    factory, default_method = policy_factory(policy, task)
    identity = policy_identity(policy)
    if high_level != "learned":
        from combrl.rl.hierarchy import ZoneGoals, hierarchy_class

        if not isinstance(factory, _HierarchyFactory) or hierarchy_class(factory.controller) is not ZoneGoals:
            raise PolicyError(f"--high-level {high_level}: a rule stands in for a Zone-goals agent's high level only")
        factory.high_level = high_level
        default_method, identity = f"{default_method}[{high_level}]", f"{identity}[{high_level}]"
    method = method or default_method
    instances = [envs.make_instance(task, s) for s in seeds]
    batch = [inst for inst in instances for _ in range(episodes)]  # [I * E], instance-major
    env = policy_env(factory, task, len(batch))
    obs, _ = env.reset(seed=seed, options={"instances": batch})
    # Every episode's rewards, and the robot's path in the episodes on the first map, are recorded
    # with them, so that a report draws its figures without playing anything again.
    records = play_episodes(
        env,
        factory(env, seed),
        obs,
        gamma=EVAL_GAMMA,
        record_trajectories=range(episodes) if traces else False,
        record_rewards=traces,
        progress=f"{method} on {task}" if progress else None,
    )
    env.close()

    shape = (len(instances), episodes)
    map_seeds = [rec.instance_seed for rec in records]
    assert None not in map_seeds  # every map here is envs.make_instance(task, seed)
    rows = tuple(
        EpisodeRow(
            method=method,
            train_seed=train_seed,
            task=task,
            instance_seed=int(map_seed or 0),
            episode=k % episodes,
            eval_seed=seed,
            policy_id=identity,
            episode_return=rec.episode_return,
            return_099=rec.discounted_return,
            length=rec.steps,
            success=rec.success,
            entries=rec.entries,
            path=rec.trajectory,
            rewards=rec.rewards,
        )
        for k, (rec, map_seed) in enumerate(zip(records, map_seeds, strict=True))
    )
    result = EvaluationResult(
        method=method,
        task=task,
        instance_seeds=tuple(seeds),
        returns=np.array([r.episode_return for r in records]).reshape(shape),
        returns_099=np.array([r.discounted_return for r in records]).reshape(shape),
        lengths=np.array([r.steps for r in records]).reshape(shape),
        success=np.array([r.success for r in records]).reshape(shape),
        new_best=0,
        episodes=rows,
    )
    return record_evaluation(result, store, version=version) if store is not None else result


def record_evaluation(result: EvaluationResult, store: BestKnownStore, *, version: str = "unknown") -> EvaluationResult:
    """Record an evaluation's episodes in ``store`` and offer each to its map's best-known score
    (one writer: a grid's workers evaluate, its driver records). Returns the result with what
    the store did (new best scores, rows added and replaced)."""
    ensure_references(store)  # a first use: normalise by the shipped references from here on
    rows = []
    for row in result.episodes:
        improved = store.offer(
            row.task,
            row.instance_seed,
            row.episode_return,
            method=row.method,
            version=version,
            plan={"policy": row.policy_id, "episode": row.episode},
        )
        rows.append(dataclasses.replace(row, set_best=improved))
    recorded = store.record_episodes(rows)
    return dataclasses.replace(
        result,
        episodes=tuple(rows),
        new_best=sum(row.set_best for row in rows),
        added=recorded.added,
        replaced=recorded.replaced,
    )
