"""The training loop: collect from the batched env into preallocated storage, update with PPO,
log (TensorBoard + CSV), checkpoint atomically, resume exactly.

The learner is the reference's (SPEC §8) unless the configuration says otherwise: the horizon's
end is terminal (the observation holds the time left), a time limit below the horizon is a cut
that bootstraps from the episode's final observation (SAME_STEP autoreset keeps it at hand), and
with staggered starts each env's first episode begins part-way through the horizon, so that a
rollout of 250 steps per env holds every phase of the 2 000-step episode.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import dataclasses
import fcntl
import io
import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from tqdm import tqdm

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.envs._version import combrl_version

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import (
    HRL_CONTROLLERS,
    PRESET_CONTROLLERS,
    ConfigError,
    PPOConfig,
    config_from_dict,
    preset,
    resolve_device,
)
from .ppo import gae, ppo_epochs

if TYPE_CHECKING:  # tensorboard loads slowly: imported when a run first logs
    from torch.utils.tensorboard import SummaryWriter

__all__ = ["CONTROLLERS", "RunFolderError", "TrainResult", "Trainer", "resume", "train"]

SCALARS = [
    "frames",
    "update",
    "episode_return_mean",
    "success_rate",
    "episodes",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "value_std_mean",
    "policy_std",
    "eval_return_mean",
    "frames_per_s",
    "collect_s",
    "update_s",
]


CONTROLLERS = ("flat", "plan-following", "ordered", "ordered-exact", *HRL_CONTROLLERS)
"""What a run trains. ``flat``: a policy on the task env (the paper's PPO baselines).
``plan-following``: a goal-conditioned low-level policy on the goal env (SPEC §5), trained on the
shaped reward while the exact planner picks each next goal. ``ordered``: a flat policy on the
Ordered env's shaped reward, the zones ordered by OR-Tools as in the reference (the paper's
TSP-solver, TSP tasks); ``ordered-exact``: the same with the exact planner's order under the
calibrated travel model (any task). The rest: the hierarchical agents of SPEC §9
(:mod:`rl.hierarchy`)."""

RUN_FILES = ("checkpoint.pt", "progress.csv", "config.json", "tensorboard")
LOCK_FILE = ".lock"
"""The run folder's lock (:func:`_run_folder_lock`): not part of the run, never deleted."""
"""What a run writes in its folder; a folder holding any of them holds a run."""


class RunFolderError(ValueError):
    """A fresh run was pointed at a folder that already holds one: the message names the fix."""


def controller_of(data: dict) -> str:
    """The controller a checkpoint trained (checkpoints before the rename said ``env_kind``; an
    ``ordered`` one from before the reference's learner followed the exact planner's order)."""
    if "controller" in data:
        if data["controller"] == "ordered" and "entropy" not in data.get("config", {}):
            return "ordered-exact"
        return data["controller"]
    return "plan-following" if data.get("env_kind") == "goal" else "flat"


def make_env(
    task: str, num_envs: int, controller: str, *, evaluation: bool = False, **kwargs: Any
) -> envs.TaskVectorEnv:
    """The batched env a policy of ``controller`` acts in. ``evaluation``: the env returns the
    task's reward (what evaluation counts) where training learns from a shaped one."""
    if controller == "flat" or (controller in HRL_CONTROLLERS and controller != "zone-goals"):
        return envs.TaskVectorEnv(task, num_envs, **kwargs)
    reward = "task" if evaluation else "shaped"
    if controller == "plan-following":
        from combrl.envs.variants import GoalVectorEnv
        from combrl.planners.robot import zone_order

        return GoalVectorEnv(task, num_envs, reward=reward, planner=zone_order, **kwargs)
    if controller in ("ordered", "ordered-exact"):
        from combrl.envs.variants import OrderedVectorEnv
        from combrl.planners.robot import ortools_zone_order, zone_order

        if controller == "ordered" and envs.task_spec(task).has_colours:
            raise ConfigError(
                f"the TSP-solver's OR-Tools order is a tour of the TSP tasks; {task} has none: train "
                "controller ordered-exact (preset tsp-solver-exact: the exact planner's order)"
            )
        planner = ortools_zone_order if controller == "ordered" else zone_order
        return OrderedVectorEnv(task, num_envs, reward=reward, planner=planner, **kwargs)
    if controller == "zone-goals":  # the high level sets the goals
        from combrl.envs.variants import GoalVectorEnv

        return GoalVectorEnv(task, num_envs, reward=reward, auto_goals=False, **kwargs)
    raise ConfigError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLERS)}")


def obs_tensors(obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """The network's inputs: agent features (with the goal's x/3, y/3 appended when there is one)
    [B, 8 or 10] and zone rows [B, N, d]."""
    agent = obs["agent"]
    if "goal" in obs:
        agent = np.concatenate([agent, obs["goal"].astype(np.float32)], axis=-1)
    return torch.from_numpy(np.ascontiguousarray(agent)), torch.from_numpy(np.ascontiguousarray(obs["zones"]))


class Trainer:
    """One training run of one preset on one task, in ``out``.

    A subclass that trains other controllers names them (``class HierarchicalTrainer(Trainer,
    controllers=HRL_CONTROLLERS)``) and :func:`trainer_class` finds it, so this module never
    imports the modules that build on it."""

    _by_controller: dict[str, type[Trainer]] = {}

    def __init_subclass__(cls, controllers: tuple[str, ...] = (), **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for controller in controllers:
            Trainer._by_controller[controller] = cls

    def __init__(
        self,
        task: str,
        config: PPOConfig,
        *,
        seed: int = 0,
        out: str | Path = "runs/run",
        preset: str = "custom",
        log: bool = True,
        controller: str = "flat",
    ) -> None:
        self.task = envs.canonical_task_name(task)
        self.config, self.seed, self.preset, self.controller = config, int(seed), preset, controller
        self.out = Path(out)
        torch.set_num_threads(config.threads)
        torch.manual_seed(self.seed)
        self.device = torch.device(resolve_device(config.device))
        # Sampling and shuffling draw from a generator where the tensors live; on the CPU this is
        # the generator of every earlier run, so CPU results are unchanged bit for bit.
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed)
        self.env = make_env(
            self.task,
            config.num_envs,
            controller,
            autoreset_mode=AutoresetMode.SAME_STEP,
            integrator=config.integrator,
            max_episode_steps=config.time_limit,
        )
        elapsed = staggered_starts(config)
        options = None if elapsed is None else {"elapsed": elapsed}
        self.obs, _ = self.env.reset(seed=self.seed, options=options)
        # The staggered first episodes are shorter than the rest: their returns are not logged.
        self.partial_episode = np.zeros(config.num_envs, dtype=bool) if elapsed is None else elapsed > 0
        self.horizon_is_terminal = config.horizon_end == "terminal" and config.time_limit == envs.HORIZON
        spec = envs.task_spec(self.task)
        agent_dim = obs_tensors(self.obs)[0].shape[1]
        zone_dim = int(self.obs["zones"].shape[-1])  # d of the [B, N, d] zone rows
        self.agent_dim, self.zone_dim = agent_dim, zone_dim
        self.frames = 0
        self.updates = 0
        self.episode_return = np.zeros(config.num_envs)
        self.scalars = SCALARS
        self._build(spec.n_zones)
        self.log = log
        self._writer: SummaryWriter | None = None
        self._start_frames = 0
        self.eval_every = 0
        """Every this many updates, play one episode on each of the first ``eval_maps`` evaluation
        maps and log their mean return as ``eval_return_mean`` (0: never)."""
        self.eval_maps = 10

    def _build(self, n_zones: int) -> None:
        """The network, its optimiser and the rollout storage (allocated once, where the update runs)."""
        config, dev = self.config, self.device
        self.model = config.build_network(self.agent_dim, self.zone_dim).to(dev)
        # fused: one kernel for all parameters instead of one per tensor and step (the same update;
        # a few per cent of the update's time at the paper's size).
        self.optimizer = torch.optim.Adam(
            self.model.parameters(), lr=config.learning_rate, eps=config.adam_eps, fused=True
        )
        t, b, n, d = config.rollout_length, config.num_envs, n_zones, self.zone_dim
        self.buf = {
            "agent": torch.zeros(t, b, self.agent_dim, device=dev),
            "zones": torch.zeros(t, b, n, d, device=dev),
            "actions": torch.zeros(t, b, 2, device=dev),
            "logp": torch.zeros(t, b, device=dev),
            "values": torch.zeros(t, b, device=dev),
            "rewards": torch.zeros(t, b, device=dev),
            "next_values": torch.zeros(t, b, device=dev),
            "terminated": torch.zeros(t, b, dtype=torch.bool, device=dev),
            "truncated": torch.zeros(t, b, dtype=torch.bool, device=dev),
        }

    # ---------------------------------------------------------------- collection
    def collect(self) -> dict:
        """Fill the rollout storage with ``steps_per_update`` env steps."""
        cfg, buf, model = self.config, self.buf, self.model
        finished: list[tuple[float, bool]] = []
        std_sum = torch.zeros((), device=self.device)
        with torch.inference_mode():
            agent, zones = self._tensors(self.obs)
            for t in range(cfg.rollout_length):
                mean, std, value, _ = model(agent, zones)
                std_sum += std.mean()
                action = mean + std * torch.randn(mean.shape, generator=self.generator, device=self.device)
                logp = model.distribution(mean, std).log_prob(action).sum(-1)
                obs, reward, terminated, truncated, info = self.env.step(action.cpu().numpy())
                episode_ended = terminated | truncated
                terminated, truncated = self.learner_ends(terminated, truncated)
                buf["agent"][t], buf["zones"][t] = agent, zones
                buf["actions"][t], buf["logp"][t], buf["values"][t] = action, logp, value
                buf["rewards"][t] = torch.from_numpy(reward).float()
                buf["terminated"][t] = torch.from_numpy(terminated)
                buf["truncated"][t] = torch.from_numpy(truncated)
                agent, zones = self._tensors(obs)
                next_value = model(agent, zones).value
                if truncated.any():  # bootstrap from the episode's own final observation
                    rows = np.flatnonzero(truncated)
                    final = final_observations(info, rows)
                    next_value[torch.from_numpy(rows).to(self.device)] = model(*self._tensors(final)).value
                buf["next_values"][t] = next_value
                self._tally_episodes(info.get("task_reward", reward), episode_ended, info, finished)
                self.obs = obs
        self.frames += cfg.steps_per_update
        return episode_summary(finished) | {"policy_std": float(std_sum) / cfg.rollout_length}

    def _tally_episodes(
        self, task_reward: np.ndarray, done: np.ndarray, info: dict, finished: list[tuple[float, bool]]
    ) -> None:
        """Add a step's task reward to each env's running return (logged returns are the task's,
        whatever reward the policy learns from) and append (return, success) of the episodes that
        ``done`` [B] ended to ``finished``."""
        self.episode_return += task_reward
        for r in np.flatnonzero(done):
            if not self.partial_episode[r]:
                finished.append((float(self.episode_return[r]), bool(info["final_info"]["is_success"][r])))
        self.episode_return[done] = 0.0
        self.partial_episode[done] = False

    def learner_ends(self, terminated: np.ndarray, truncated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The env's episode ends as the learner reads them: (terminal, bootstrapped cut) [B]. With
        a terminal horizon (the reference) the time limit's truncation at H is terminal; a time
        limit below H (or ``horizon_end="bootstrap"``) is a cut that bootstraps."""
        if self.horizon_is_terminal:
            return terminated | truncated, np.zeros_like(truncated)
        return terminated, truncated

    def _tensors(self, obs: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`obs_tensors` on the run's device (no copy on the CPU)."""
        agent, zones = obs_tensors(obs)
        return agent.to(self.device), zones.to(self.device)

    # -------------------------------------------------------------------- update
    def update(self) -> dict:
        cfg, buf = self.config, self.buf
        advantages, returns = gae(
            buf["rewards"],
            buf["values"],
            buf["next_values"],
            buf["terminated"],
            buf["truncated"],
            cfg.gamma,
            cfg.gae_lambda,
        )
        stats = self._policy_update(advantages, returns)
        self.updates += 1
        return stats

    def _policy_inputs(self, flat: dict[str, torch.Tensor], idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's inputs for the samples ``idx`` of the flattened rollout."""
        return flat["agent"][idx], flat["zones"][idx]

    def _policy_update(self, advantages: torch.Tensor, returns: torch.Tensor) -> dict:
        """PPO's epochs for the policy network on the rollout, given its [T, B] targets."""
        cfg, buf, model = self.config, self.buf, self.model
        n = cfg.steps_per_update
        keys = ("agent", "zones", "actions", "logp", "values", *(k for k in ("context",) if k in buf))
        flat = {k: buf[k].reshape(n, *buf[k].shape[2:]) for k in keys}

        def evaluate(idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
            mean, std, value, value_std = model(*self._policy_inputs(flat, idx))
            dist = model.distribution(mean, std)
            entropy = reduce_entropy(dist.entropy(), cfg.entropy)
            return dist.log_prob(flat["actions"][idx]).sum(-1), entropy, value, value_std

        return ppo_epochs(
            evaluate,
            flat["logp"],
            flat["values"],
            advantages.reshape(n),
            returns.reshape(n),
            cfg,
            self.optimizer,
            model.parameters(),
            self.generator,
        )

    # ------------------------------------------------------------------- running
    @property
    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.model.parameters())

    def resolved_config(self) -> dict:
        """Everything that defines the run, as written to ``config.json`` and TensorBoard."""
        return {
            "task": self.task,
            "preset": self.preset,
            "seed": self.seed,
            "controller": self.controller,
            "config": dataclasses.asdict(self.config),
            "network": {
                "name": self.config.network,
                "hidden": self.config.width,
                "heads": self.config.policy_heads,
                "parameters": self.parameter_count,
            },
            "combrl_version": combrl_version(),
            "torch_version": torch.__version__,
        }

    def train(
        self,
        frames: int,
        *,
        checkpoint_every: int = 1,
        progress: bool = False,
        on_update: Callable[[dict], object] | None = None,
    ) -> list[dict]:
        """Train until ``frames`` env steps in total; returns the logged rows of this call.

        ``progress`` shows a bar (frames, frames/s, return) on a terminal; ``on_update(row)`` is
        called after each update's log and checkpoint (a grid reports its metrics with it)."""
        if frames < 1:
            raise ConfigError(f"frames must be >= 1, got {frames}")
        rows = []
        bar = tqdm(
            total=frames,
            initial=self.frames,
            unit="frame",
            unit_scale=True,
            desc=self.task,
            disable=not (progress and sys.stderr.isatty()),
        )
        with bar:
            while self.frames < frames:
                start = time.perf_counter()
                row = self.collect()
                collected = time.perf_counter()
                row.update(self.update())
                done = time.perf_counter()
                row.update(
                    frames=self.frames,
                    update=self.updates,
                    collect_s=collected - start,
                    update_s=done - collected,
                    frames_per_s=self.config.steps_per_update / (done - start),
                )
                if self.eval_every and self.updates % self.eval_every == 0:
                    row["eval_return_mean"] = self.evaluation_return(self.eval_maps)
                rows.append(row)
                if self.log:
                    self._log(row)
                if checkpoint_every and self.updates % checkpoint_every == 0:
                    self.save()
                if on_update is not None:
                    on_update(row)
                bar.update(self.config.steps_per_update)
                bar.set_postfix(ret=f"{row['episode_return_mean']:.2f}", fps=f"{row['frames_per_s']:,.0f}")
        return rows

    def acting_policy(self, env: envs.TaskVectorEnv, seed: int) -> Callable[[dict, Any], np.ndarray]:
        """A sampling policy of the current weights for ``envs.play_episodes`` in ``env`` (a copy:
        acting never touches the learner's network or its generator)."""
        from .policy import CheckpointPolicy

        return CheckpointPolicy(copy.deepcopy(self.model), seed=seed)

    def evaluation_return(self, maps: int, seed: int = 0) -> float:
        """The mean undiscounted return of one stochastic episode on each of the first ``maps``
        evaluation maps (SPEC §7's maps; the episode the task's reward counts), under the current
        weights: a learning curve on the evaluation maps beside the training return."""
        instances = [envs.make_instance(self.task, s) for s in envs.EVALUATION_SEEDS[:maps]]
        env = make_env(self.task, len(instances), self.controller, evaluation=True, integrator=self.config.integrator)
        try:
            obs, _ = env.reset(seed=seed, options={"instances": instances})
            records = envs.play_episodes(env, self.acting_policy(env, seed), obs)
        finally:
            env.close()
        return float(np.mean([r.episode_return for r in records]))

    def truncate_logs(self) -> None:
        """Drop logged rows past the checkpoint's frames: a run killed between its log append
        and its checkpoint write must not log that update twice once it resumes."""
        path = self.out / "progress.csv"
        if not path.exists():
            return
        with open(path, newline="") as handle:
            rows = list(csv.DictReader(handle))
        kept = [r for r in rows if (frames := _int_or_none(r.get("frames"))) is not None and frames <= self.frames]
        if len(kept) == len(rows):
            return
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=self.scalars, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(kept)
        atomic_write(path, text.getvalue(), newline="")

    def _log(self, row: dict) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        path = self.out / "progress.csv"
        new = not path.exists()
        with open(path, "a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=self.scalars)
            if new:
                writer.writeheader()
            writer.writerow({k: row.get(k, "") for k in self.scalars})
        board = self._tensorboard()
        for key in self.scalars:
            if key != "frames" and isinstance(row.get(key), (int, float)) and math.isfinite(row[key]):
                board.add_scalar(key, row[key], self.frames)
        board.flush()

    def _tensorboard(self) -> SummaryWriter:
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step: TensorBoard drops the events that a killed earlier attempt logged past
            # the checkpoint this run starts from.
            self._writer = SummaryWriter(str(self.out / "tensorboard"), purge_step=self._start_frames + 1)
        return self._writer

    def write_config_text(self, resolved: dict) -> None:
        """The resolved configuration in TensorBoard's text tab (indented: Markdown code)."""
        text = "\n".join("    " + line for line in json.dumps(resolved, indent=1).splitlines())
        self._tensorboard().add_text("config", text, 0)
        self._tensorboard().flush()

    # --------------------------------------------------------------- checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.pt"

    def save(self) -> Path:
        return save_checkpoint(self.checkpoint_path, self.state())

    RESUME_ONLY = ("optimizer", "generator", "torch_rng", "env", "obs", "episode_return", "partial_episode")
    """What :meth:`state` holds only to resume (optimiser moments, generators, the env's state)."""

    def save_weights(self, path: str | Path) -> Path:
        """A checkpoint of the weights only (what evaluating and replaying need, not resuming):
        about a third of the full one's size, for the points of a study that are kept."""
        weights = {k: v for k, v in self.state().items() if k not in self.RESUME_ONLY and not k.endswith("_optimizer")}
        return save_checkpoint(Path(path), weights | {"weights_only": True})

    def state(self) -> dict:
        """Everything an exact resume needs, as plain data (the checkpoint's payload)."""
        return {
            "task": self.task,
            "preset": self.preset,
            "seed": self.seed,
            "controller": self.controller,
            "agent_dim": self.agent_dim,
            "zone_dim": self.zone_dim,
            "config": dataclasses.asdict(self.config),
            "frames": self.frames,
            "updates": self.updates,
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "device": self.device.type,
            "torch_rng": torch.get_rng_state(),
            "env": self.env.snapshot(),
            "obs": self.obs,
            "episode_return": self.episode_return,
            "partial_episode": self.partial_episode,
        }

    def load_state(self, data: dict) -> None:
        """Take up the state that :meth:`state` returned."""
        self.model.load_state_dict(data["model"])
        self.optimizer.load_state_dict(data["optimizer"])
        self.generator.set_state(data["generator"])
        torch.set_rng_state(data["torch_rng"])
        self.env.restore(data["env"])
        self.obs = data["obs"]
        self.episode_return = np.array(data["episode_return"], dtype=np.float64)
        # A checkpoint from before staggered starts had none.
        self.partial_episode = np.array(data.get("partial_episode", np.zeros(len(self.episode_return))), dtype=bool)
        self.frames, self.updates = int(data["frames"]), int(data["updates"])

    @classmethod
    def resume(cls, out: str | Path, *, log: bool = True) -> Trainer:
        """Continue the run in ``out`` exactly where its last checkpoint left it."""
        data = load_checkpoint(Path(out) / "checkpoint.pt")
        if data.get("weights_only"):
            raise CheckpointError(
                f"{out}: its checkpoint.pt holds the weights only (a study point): it evaluates, but a run "
                "resumes only from the full checkpoint a training run writes"
            )
        try:
            config = config_from_dict(data["config"])
        except (TypeError, ValueError) as error:
            raise CheckpointError(f"{out}: the checkpoint's configuration is invalid: {error}") from None
        saved, here = data.get("device", "cpu"), resolve_device(config.device)
        if saved != here:  # a generator's state restores only on its own kind of device
            raise CheckpointError(
                f"{out} was trained on {saved} and this machine would resume it on {here}: exact resume "
                f"needs the same device (its sampling generator is a {saved} one); resume it where a "
                f"{saved} device is available. Evaluating the checkpoint works on either."
            )
        controller = controller_of(data)
        trainer = trainer_class(controller)(
            data["task"],
            config,
            seed=data["seed"],
            out=out,
            preset=data["preset"],
            log=log,
            controller=controller,
        )
        trainer.load_state(data)
        trainer._start_frames = trainer.frames
        if log:
            trainer.truncate_logs()
        return trainer

    def close(self) -> None:
        self.env.close()
        if self._writer is not None:
            self._writer.close()


def trainer_class(controller: str) -> type[Trainer]:
    """The trainer of ``controller``: hierarchical agents have their own (:mod:`rl.hierarchy`,
    which ``combrl.rl`` imports, so it is registered before anything here runs)."""
    if controller in HRL_CONTROLLERS and controller not in Trainer._by_controller:
        raise RuntimeError(f"no trainer registered for {controller!r}: import combrl.rl.hierarchy")
    return Trainer._by_controller.get(controller, Trainer)


def staggered_starts(config: PPOConfig) -> np.ndarray | None:
    """The steps already elapsed in each env's first episode under ``config.stagger_starts``:
    env b of B starts ⌊b · time_limit / B⌋ steps in, so the B episodes end at evenly spread
    phases of the rollout; None when nothing is staggered (the option is off, or a rollout holds
    a whole episode per env anyway, as the reference's 16 × 4 000 does)."""
    if not config.stagger_starts or config.rollout_length >= config.time_limit:
        return None
    return np.arange(config.num_envs, dtype=np.int64) * config.time_limit // config.num_envs


def reduce_entropy(per_dimension: torch.Tensor, how: str) -> torch.Tensor:
    """Entropies [M, A] of a factorised Gaussian per action dimension -> [M]: their ``mean`` (the
    reference's ``dist.entropy().mean()``) or their ``sum`` (the joint distribution's entropy)."""
    return per_dimension.mean(-1) if how == "mean" else per_dimension.sum(-1)


def final_observations(info: dict, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The final observations of the episodes that ended in the envs ``rows`` this step, stacked
    per key (SAME_STEP autoreset returns the reset observation in their place)."""
    return {k: np.stack([info["final_obs"][r][k] for r in rows]) for k in info["final_obs"][rows[0]]}


def episode_summary(finished: list[tuple[float, bool]]) -> dict:
    """The logged episode scalars of a rollout's (return, success) pairs."""
    return {
        "episode_return_mean": float(np.mean([r for r, _ in finished])) if finished else math.nan,
        "success_rate": float(np.mean([ok for _, ok in finished])) if finished else math.nan,
        "episodes": len(finished),
    }


def _int_or_none(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        return int(text)
    except (TypeError, ValueError):
        return None


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """Where a run ended: its folder, checkpoint, frames, and the last logged row."""

    out: Path
    checkpoint: Path
    frames: int
    updates: int
    parameters: int
    last: dict


def _held_run_files(out: Path, overwrite: bool) -> list[str]:
    """The files of an earlier run in ``out`` (to delete, with ``overwrite``); a fresh run in a used
    folder without ``overwrite`` is refused. Deletes nothing: the caller does, once the new run
    has been built and every check has passed."""
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"{out} is a file, not a run folder: choose another --out")
    held = [name for name in RUN_FILES if (out / name).exists()]
    if held and not overwrite:
        raise RunFolderError(
            f"{out} already holds a run ({', '.join(held)}): continue it with --resume {out}, "
            f"or start afresh with --overwrite (deletes that run's checkpoint and logs)"
        )
    return held


@contextlib.contextmanager
def _run_folder_lock(out: Path) -> Iterator[None]:
    """One process trains in a run folder at a time: an advisory lock on ``out/.lock``, held for
    the whole run (the OS drops it when the process dies, so a killed run never blocks a resume)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK_FILE, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunFolderError(
                f"another process is training in {out} (it holds {out / LOCK_FILE}): "
                "wait for it, or choose another --out"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def train(
    task: str,
    config: PPOConfig | str = "ppo-0.99",
    *,
    frames: int,
    seed: int = 0,
    out: str | Path = "runs/run",
    controller: str | None = None,
    preset_name: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    announce: Callable[[str], object] | None = None,
    on_update: Callable[[dict], object] | None = None,
    eval_every: int = 0,
    eval_maps: int = 10,
) -> TrainResult:
    """Train a fresh run of ``config`` (a :class:`PPOConfig` or a preset name) on ``task`` for
    ``frames`` env steps into the folder ``out``, which must not hold a run unless ``overwrite``.

    The folder receives ``config.json`` (the full resolved configuration, also in TensorBoard's
    text tab), ``progress.csv``, TensorBoard events and ``checkpoint.pt`` after every update.
    ``announce(text)``, if given, is called once with the run's set-up line (network size);
    ``on_update(row)`` after every update, once its checkpoint is written. Every ``eval_every``
    updates (0: never) the run plays one episode on each of the first ``eval_maps`` evaluation
    maps and logs their mean return as ``eval_return_mean``. ``controller``
    (see :data:`CONTROLLERS`): what is trained; None: the preset's (a hierarchical preset its
    agent, ``tsp-solver`` the Ordered env's policy, the others a flat policy).
    """
    task = envs.canonical_task_name(task)
    if isinstance(config, str):
        preset_name, config = config, preset(config, task)
    if controller is None:  # the preset's own: a hierarchical preset trains its agent
        controller = PRESET_CONTROLLERS.get(preset_name or "", "flat")
    if controller not in CONTROLLERS:
        raise ConfigError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLERS)}")
    if frames < 1:
        raise ConfigError(f"frames must be >= 1, got {frames}")
    out = Path(out)
    _held_run_files(out, overwrite)  # refused here, before anything is built
    _check_eval_settings(eval_every, eval_maps)
    trainer = trainer_class(controller)(
        task, config, seed=seed, out=out, preset=preset_name or "custom", controller=controller
    )
    trainer.eval_every, trainer.eval_maps = eval_every, eval_maps
    try:
        resolved = trainer.resolved_config()
        # Everything is built and checked: only now may an earlier run's files go.
        with _run_folder_lock(out):
            for name in _held_run_files(out, overwrite):  # again under the lock: what is there now
                path = out / name
                shutil.rmtree(path) if path.is_dir() else path.unlink()
            atomic_write(out / "config.json", json.dumps(resolved, indent=1) + "\n")
            trainer.write_config_text(resolved)
            if announce is not None:
                levels = resolved["network"].get("parameters_per_level")
                per_level = f" ({', '.join(f'{k} {v:,}' for k, v in levels.items())})" if levels else ""
                announce(
                    f"{task}, {trainer.preset}, {controller}: {config.network} network, width {config.width}, "
                    f"{trainer.parameter_count:,} parameters{per_level}; run folder {out}"
                )
            trainer.train(frames, progress=progress, on_update=on_update)
        return _result(trainer)
    finally:
        trainer.close()


def resume(
    out: str | Path,
    *,
    frames: int,
    progress: bool = False,
    on_update: Callable[[dict], object] | None = None,
    eval_every: int = 0,
    eval_maps: int = 10,
) -> TrainResult:
    """Continue the run in ``out`` from its checkpoint, bit for bit, until ``frames`` in total
    (``eval_every``, ``eval_maps``: as :func:`train`'s; playing them changes no training state)."""
    _check_eval_settings(eval_every, eval_maps)
    trainer = Trainer.resume(out)
    trainer.eval_every, trainer.eval_maps = eval_every, eval_maps
    try:
        with _run_folder_lock(trainer.out):
            trainer.train(frames, progress=progress, on_update=on_update)
        return _result(trainer)
    finally:
        trainer.close()


def _check_eval_settings(eval_every: int, eval_maps: int) -> None:
    if eval_every < 0:
        raise ConfigError(f"eval_every must be >= 0 updates (0: no evaluation-map curve), got {eval_every}")
    if not 1 <= eval_maps <= len(envs.EVALUATION_SEEDS):
        raise ConfigError(f"eval_maps must be in 1 … {len(envs.EVALUATION_SEEDS)} evaluation maps, got {eval_maps}")


def _result(trainer: Trainer) -> TrainResult:
    last = {}
    path = trainer.out / "progress.csv"
    if path.exists():
        with open(path, newline="") as handle:
            rows = list(csv.DictReader(handle))
        last = rows[-1] if rows else {}
    return TrainResult(
        out=trainer.out,
        checkpoint=trainer.checkpoint_path,
        frames=trainer.frames,
        updates=trainer.updates,
        parameters=trainer.parameter_count,
        last=last,
    )
