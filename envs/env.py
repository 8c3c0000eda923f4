"""Gymnasium envs for PointTSP, TimedTSP and ColourMatch: single and batched, one engine."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypeGuard

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._batch import TaskBatch, action_space, check_integer, check_rows, observation_space, resolve_instance
from .instances import HORIZON, MAX_INSTANCE_SEED, TRAINING_SEEDS, Instance, task_spec
from .rules import TaskState
from .world import PointWorld

if TYPE_CHECKING:  # rendering loads only when a frame is asked for
    from .rendering import MujocoRenderer

__all__ = ["TaskEnv", "TaskVectorEnv"]

_COMMON_DOC = """
    ## Action Space
    ``Box(-1, 1, (2,), float32)``: a[0] thrust along the heading, a[1] yaw-rate command. Finite
    values outside [-1, 1] are clipped; a NaN or infinite value raises ``ValueError``.

    ## Observation Space
    ``Dict(agent=Box(8,), zones=Box(N, d))``, float32. ``agent`` = [1 - t/H, x/3, y/3, cos θ,
    sin θ, vx/1.5, vy/1.5, ω/3] with the world-frame body velocity. One ``zones`` row per zone in
    index order: PointTSP [x/3, y/3, visited] (N = 15); TimedTSP [x/3, y/3, visited, τ] with
    τ = (T_i - t)/H while unvisited, else 1 (N = 15); ColourMatch [x/3, y/3, one-hot colour,
    cooldown/150] (N = 6). The rows are a set: models should not depend on their order.

    ## Rewards
    A zone is entered when the robot is within 0.2 m of its centre after the step's physics;
    at most one zone (the lowest index) changes per step. TSP tasks: +1 per new zone.
    ColourMatch: entering a zone advances its colour (blue → green → red → blue) unless it is
    cooling down (150 steps after a change); the reward is H(before) - H(after) of the Hamming
    distance to a single colour. Reaching the goal adds 0.01·(2000 - t). ``info`` splits the
    reward into ``reward_dense`` and ``reward_sparse``, which add up to it.

    ## Episode End
    ``terminated``: every zone visited, every zone one colour, or (TimedTSP) a zone still
    unvisited at its deadline. ``truncated``: 2000 steps without either.

    ## Arguments
    ``task``; ``integrator`` "Euler" (default, as the reference) or "implicitfast";
    ``instance_seeds``: the seeds ``reset`` draws instances from (default 1 … 100 000, the
    training seeds); ``reset(options={"instance": Instance | seed})`` plays a given instance;
    ``render_size``: frame side in pixels, 16 … 1024 (the model's offscreen buffer). Counts and
    seeds must be integers (numpy integers too); a bad argument, or a ``reset`` option key the
    env does not read, raises ``ValueError`` naming it.

    ## Version History
    * v0: first release. Post-step zone entry and a redrawn solved ColourMatch start (SPEC §3, §2).
"""


def _renderer_for(env: TaskEnv | TaskVectorEnv) -> MujocoRenderer:
    """The env's offscreen renderer, made on first use (it needs a GL context)."""
    if env._batch.state is None:
        raise RuntimeError("call reset() before render()")
    if env._renderer is None:
        from .rendering import MujocoRenderer

        env._renderer = MujocoRenderer(env._batch.n_zones, env._render_size, env._render_size)
    return env._renderer


MIN_RENDER_SIZE = 16
"""Smallest frame side: at 16 px a 0.2 m zone of the 6 m arena is about one pixel; below, frames
show nothing (and 0 gives an empty array rather than an error)."""


def _check_seed_pool(instance_seeds: Sequence[int] | None) -> np.ndarray:
    """The seeds ``reset`` draws from as int64, each checked here rather than at the draw that
    hits a bad one (a plain cast to int64 would turn 1.5 and True into 1 without a word)."""
    if instance_seeds is None:
        instance_seeds = TRAINING_SEEDS
    usage = "instance_seeds must be a non-empty sequence of integer seeds, e.g. range(1, 101)"
    if isinstance(instance_seeds, (str, bytes, Mapping)) or not hasattr(instance_seeds, "__iter__"):
        raise ValueError(f"{usage}; got {type(instance_seeds).__name__}")
    if isinstance(instance_seeds, np.ndarray) and instance_seeds.ndim != 1:
        raise ValueError(f"{usage}; got an array of shape {instance_seeds.shape}")
    values: Sequence[int]
    if isinstance(instance_seeds, range):
        values = instance_seeds  # integers by construction: only its two ends need a look
        ends = sorted((values[0], values[-1])) if len(values) else [0, 0]
        if ends[0] < 0 or ends[1] > MAX_INSTANCE_SEED:
            bad = ends[0] if ends[0] < 0 else ends[1]
            raise ValueError(f"every seed in instance_seeds must be an integer in 0 … {MAX_INSTANCE_SEED}, got {bad}")
    else:
        # One check per seed (about 0.4 µs each): 100 000 seeds cost 40 ms once, at construction.
        values = [
            check_integer(s, "every seed in instance_seeds", minimum=0, maximum=MAX_INSTANCE_SEED)
            for s in (instance_seeds.tolist() if isinstance(instance_seeds, np.ndarray) else instance_seeds)
        ]
    if len(values) == 0:
        raise ValueError(f"{usage}; got an empty one")
    return np.asarray(values, dtype=np.int64)


def _is_sequence(value: object) -> TypeGuard[Sequence[Any] | np.ndarray]:
    """A list, tuple, range or 1-d+ array: what may hold one entry per sub-env (a str may not)."""
    if isinstance(value, np.ndarray):
        return value.ndim > 0
    return isinstance(value, Sequence) and not isinstance(value, (str, bytes))


def _check_render_size(render_size: int, world: PointWorld) -> int:
    """A frame side that MuJoCo's offscreen framebuffer (the model's ``offwidth``/``offheight``,
    which the renderer shares) can hold; checked now, not at the first ``render()``."""
    limit = min(world.model.vis.global_.offwidth, world.model.vis.global_.offheight)
    return check_integer(render_size, "render_size", minimum=MIN_RENDER_SIZE, maximum=limit)


def _check_options(
    options: Mapping[str, Any] | None, valid: Sequence[str], env_name: str, hint: str
) -> Mapping[str, Any]:
    """``reset``'s options, refusing keys the env does not read: a misspelt key would otherwise
    be ignored and the episode would play a random map instead of the one asked for."""
    if options is None:
        return {}
    listing = ", ".join(map(repr, valid))
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict with keys {listing}, got {type(options).__name__}")
    unknown = [key for key in options if key not in valid]
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}: {env_name} takes only {listing} ({hint})")
    return options


def _check_autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    """NEXT_STEP or SAME_STEP, as the enum or its value; DISABLED would be stepped as SAME_STEP
    without a word, so it is refused with the rest."""
    supported = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
    for choice in supported:
        if mode is choice or mode == choice.value:
            return choice
    raise ValueError(
        f"autoreset_mode must be AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP "
        f"(or {supported[0].value!r}, {supported[1].value!r}), got {mode!r}"
    )


class TaskEnv(gymnasium.Env):
    __doc__ = "One episode of a combrl task (a :class:`TaskBatch` of one).\n" + _COMMON_DOC

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    reset_options: tuple[str, ...] = ("instance",)
    """The keys ``reset(options=...)`` reads; any other key is an error."""

    def __init__(
        self,
        task: str = "PointTSP",
        *,
        render_mode: str | None = None,
        integrator: str = "Euler",
        instance_seeds: Sequence[int] | None = None,
        n_zones: int | None = None,
        render_size: int = 480,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.spec_task = task_spec(task)
        self.render_mode = render_mode
        self._seeds = _check_seed_pool(instance_seeds)
        self._batch = TaskBatch(task, 1, n_zones=n_zones, integrator=integrator, num_threads=0)
        try:
            self._render_size = _check_render_size(render_size, self._batch.world)
        except ValueError:
            self._batch.close()
            raise
        self.observation_space = observation_space(self.spec_task, self._batch.n_zones)
        self.action_space = action_space()
        self._renderer: MujocoRenderer | None = None
        self._done = True

    @property
    def instance(self) -> Instance | None:
        """The instance being played (``None`` before the first reset)."""
        return self._batch.instances[0]

    @property
    def task_state(self) -> TaskState | None:
        """The rules' state of this episode, a batch of one (``None`` before the first reset)."""
        return self._batch.state

    @property
    def world(self) -> PointWorld:
        return self._batch.world

    @property
    def physics_state(self) -> np.ndarray:
        """[nstate] MuJoCo full-physics state (time, qpos, qvel)."""
        return self._batch.physics[0].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        # Gymnasium takes only Python ints (a numpy seed fails with its own non-ValueError error).
        super().reset(seed=None if seed is None else check_integer(seed, "seed", minimum=0))
        chosen = _check_options(
            options,
            self.reset_options,
            type(self).__name__,
            "the single env takes options={'instance': an Instance or a seed}",
        )
        if "instance" in chosen:
            inst = resolve_instance(self.spec_task.name, chosen["instance"], self._batch.n_zones)
        else:
            inst = resolve_instance(self.spec_task.name, int(self.np_random.choice(self._seeds)), self._batch.n_zones)
        self._batch.reset_rows(np.array([0]), [inst])
        self._done = False
        obs = {k: v[0] for k, v in self._batch.observation().items()}
        info = {k: v[0].item() for k, v in self._batch.reset_info().items()}
        return obs, info

    def step(self, action: npt.ArrayLike) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("the episode has ended (or never began): call reset() first")
        array = np.asarray(action)
        if array.shape != (2,):
            raise ValueError(f"action has shape {array.shape}, expected (2,) as [thrust, yaw-rate]")
        outcome = self._batch.step(self._batch.check_actions(array[None]))
        self._done = bool(outcome.terminated[0] or outcome.truncated[0])
        obs = {k: v[0] for k, v in self._batch.observation().items()}
        info = {k: v[0].item() for k, v in self._batch.info(outcome).items()}
        return (
            obs,
            float(outcome.reward[0]),
            bool(outcome.terminated[0]),
            bool(outcome.truncated[0]),
            info,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return _renderer_for(self).render(self._batch, 0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._batch.close()


class TaskVectorEnv(VectorEnv):
    __doc__ = (
        "B episodes of a combrl task stepped together: one ``mujoco.rollout`` call per step.\n\n"
        "Sub-env i seeded with ``seed + i`` plays exactly what ``TaskEnv`` seeded with "
        "``seed + i`` plays. ``autoreset_mode`` is ``NEXT_STEP`` (default) or ``SAME_STEP`` "
        "(the final observation and info are then in ``info['final_obs']`` / "
        "``info['final_info']``). ``reset(options={'instances': [...]})`` gives each sub-env "
        "an Instance or seed.\n" + _COMMON_DOC
    )

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}
    reset_options: tuple[str, ...] = ("instances", "elapsed")
    """The keys ``reset(options=...)`` reads; any other key is an error. ``instances``: one Instance
    or seed per sub-env; ``elapsed``: per sub-env, the steps of the horizon already gone when its
    first episode starts (0 ≤ elapsed < the time limit), so that sub-envs reset together do not
    all end their episodes at the same step (a learner's staggered starts)."""

    def __init__(
        self,
        task: str = "PointTSP",
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        integrator: str = "Euler",
        num_threads: int | None = None,
        instance_seeds: Sequence[int] | None = None,
        n_zones: int | None = None,
        render_size: int = 480,
    ) -> None:
        num_envs = check_integer(num_envs, "num_envs", minimum=1)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.autoreset_mode = _check_autoreset_mode(autoreset_mode)
        if max_episode_steps is not None:
            max_episode_steps = check_integer(max_episode_steps, "max_episode_steps", minimum=1, maximum=HORIZON)
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        self.spec_task = task_spec(task)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self._seeds = _check_seed_pool(instance_seeds)
        self._batch = TaskBatch(
            task,
            num_envs,
            n_zones=n_zones,
            integrator=integrator,
            num_threads=num_threads,
            time_limit=HORIZON if max_episode_steps is None else max_episode_steps,
        )
        try:
            self._render_size = _check_render_size(render_size, self._batch.world)
        except ValueError:
            self._batch.close()
            raise
        self.single_observation_space = observation_space(self.spec_task, self._batch.n_zones)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._renderer: MujocoRenderer | None = None

    @property
    def instances(self) -> list[Instance | None]:
        return list(self._batch.instances)

    @property
    def task_state(self) -> TaskState | None:
        """The rules' state of the B episodes (``None`` before the first reset)."""
        return self._batch.state

    @property
    def world(self) -> PointWorld:
        return self._batch.world

    @property
    def physics_state(self) -> np.ndarray:
        """[B, nstate] MuJoCo full-physics states (a copy)."""
        return self._batch.physics.copy()

    def snapshot(self, rows: npt.ArrayLike | None = None) -> dict[str, Any]:
        """The whole state of the batch (physics, rules, instances, every generator, pending
        autoresets) as picklable data: :meth:`restore` continues exactly from it.

        ``rows``: the snapshot of a batch made of these sub-envs, in this order (repeats
        allowed), to restore into an env of ``len(rows)`` sub-envs (e.g. many copies of one
        state to try different actions from); default every sub-env."""
        take = np.arange(self.num_envs) if rows is None else check_rows(rows, self.num_envs)
        return {
            "batch": self._batch.snapshot(take),
            "rngs": [self._rngs[r].bit_generator.state for r in take],
            "needs_reset": self._needs_reset[take],
            "autoreset_mode": self.autoreset_mode.value,
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        if AutoresetMode(snapshot["autoreset_mode"]) != self.autoreset_mode:
            raise ValueError("the snapshot was taken with another autoreset mode")
        if len(snapshot["rngs"]) != len(self._rngs):
            raise ValueError(f"the snapshot holds {len(snapshot['rngs'])} envs, this env {len(self._rngs)}")
        self._batch.restore(snapshot["batch"])
        for generator, state in zip(self._rngs, snapshot["rngs"], strict=True):
            generator.bit_generator.state = state
        self._needs_reset = np.array(snapshot["needs_reset"], dtype=bool)

    def observation(self) -> dict[str, np.ndarray]:
        """The current batched observation (what the last step or reset returned)."""
        return self._batch.observation()

    def _draw_instances(self, rows: np.ndarray) -> list[Instance]:
        return [
            resolve_instance(self.spec_task.name, int(self._rngs[r].choice(self._seeds)), self._batch.n_zones)
            for r in rows
        ]

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is not None:
            seeds = self._sub_env_seeds(seed)
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        rows = np.arange(self.num_envs)
        chosen = _check_options(
            options,
            self.reset_options,
            type(self).__name__,
            "the vector env takes options={'instances': [one Instance or seed per sub-env], "
            "'elapsed': [steps already gone per sub-env]}",
        )
        elapsed = self._check_elapsed(chosen["elapsed"]) if "elapsed" in chosen else None
        if "instances" in chosen:
            given = chosen["instances"]
            if not _is_sequence(given):
                raise ValueError(
                    f"options['instances'] must be a list of {self.num_envs} Instances or seeds, one "
                    f"per sub-env, got {type(given).__name__}"
                )
            given = list(given)
            if len(given) != self.num_envs:
                raise ValueError(f"got {len(given)} instances for {self.num_envs} envs")
            instances = [resolve_instance(self.spec_task.name, g, self._batch.n_zones) for g in given]
        else:
            instances = self._draw_instances(rows)
        self._batch.reset_rows(rows, instances)
        if elapsed is not None:
            self._batch.start_late(elapsed)
        self._needs_reset[:] = False
        return self._batch.observation(), self._with_masks(self._batch.reset_info())

    def _check_elapsed(self, given: Any) -> np.ndarray:
        """``options['elapsed']`` as [B] int64, or a ValueError naming what is wrong."""
        try:
            elapsed = np.asarray(given)
        except (TypeError, ValueError):
            elapsed = np.asarray(None)
        if elapsed.shape != (self.num_envs,) or not np.issubdtype(elapsed.dtype, np.integer):
            raise ValueError(f"options['elapsed'] must be {self.num_envs} integers, one per sub-env, got {given!r}")
        limit = self._batch.time_limit
        if elapsed.min() < 0 or elapsed.max() >= limit:
            raise ValueError(f"options['elapsed'] must lie in [0, {limit}) (the time limit), got {elapsed.tolist()}")
        return elapsed.astype(np.int64)

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        outcome = self._batch.step(self._batch.check_actions(actions))
        rewards = outcome.reward
        terminated = outcome.terminated.copy()
        truncated = outcome.truncated.copy()
        infos = self._batch.info(outcome)

        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # Rows whose episode ended last step start afresh now; their action is ignored.
            rows = np.flatnonzero(self._needs_reset)
            if len(rows):
                self._batch.reset_rows(rows, self._draw_instances(rows))
                rewards = rewards.copy()
                rewards[rows] = 0.0
                terminated[rows] = truncated[rows] = False
                for key, value in self._batch.reset_info().items():
                    infos[key][rows] = value[rows]
                for key in ("reward_dense", "reward_sparse"):
                    infos[key][rows] = 0.0
                infos["is_success"][rows] = False
            self._needs_reset = terminated | truncated
            return self._batch.observation(), rewards, terminated, truncated, self._with_masks(infos)

        # SAME_STEP: the finished rows are reset now and their last obs/info go into infos.
        done_rows = np.flatnonzero(terminated | truncated)
        if len(done_rows) == 0:
            return self._batch.observation(), rewards, terminated, truncated, self._with_masks(infos)
        final_obs_batch = self._batch.observation()
        final_obs = np.empty(self.num_envs, dtype=object)
        for r in done_rows:
            final_obs[r] = {k: v[r] for k, v in final_obs_batch.items()}
        done_mask = terminated | truncated
        final_info = {k: v.copy() for k, v in infos.items()}
        self._batch.reset_rows(done_rows, self._draw_instances(done_rows))
        for key, value in self._batch.reset_info().items():
            infos[key][done_rows] = value[done_rows]
        masked = self._with_masks(infos)
        masked["final_obs"], masked["_final_obs"] = final_obs, done_mask
        masked["final_info"] = {k: v for k, v in self._with_masks(final_info, done_mask).items()}
        masked["_final_info"] = done_mask
        return self._batch.observation(), rewards, terminated, truncated, masked

    def _sub_env_seeds(self, seed: int | Sequence[int]) -> list[int]:
        """One seed per sub-env: ``seed + i`` from one integer, or one from each of a sequence."""
        if not _is_sequence(seed):
            first = check_integer(seed, "seed", minimum=0)
            return [first + i for i in range(self.num_envs)]
        seeds = [check_integer(s, f"seed[{i}]", minimum=0) for i, s in enumerate(seed)]
        if len(seeds) != self.num_envs:
            raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        return seeds

    @staticmethod
    def _with_masks(infos: dict[str, np.ndarray], mask: np.ndarray | None = None) -> dict[str, Any]:
        """Gymnasium's vector info layout: every key has a ``_key`` mask of the envs it covers."""
        out: dict[str, Any] = {}
        for key, value in infos.items():
            out[key] = value
            out[f"_{key}"] = np.ones(len(value), dtype=bool) if mask is None else mask.copy()
        return out

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        renderer = _renderer_for(self)
        return tuple(renderer.render(self._batch, i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._batch.close()
