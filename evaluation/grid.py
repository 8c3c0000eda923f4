"""Grids of training runs on Ray Tune: every (preset, task, seed) one trial.

A trial runs the toolkit's own trainer (:func:`rl.train`, the code path of ``combrl train``) in
``<trial folder>/run`` — ``config.json``, ``progress.csv``, TensorBoard events, ``checkpoint.pt`` —
and reports its metrics to Tune after every update, with the checkpoint. A trial whose worker
dies is restarted by Tune (``max_failures`` times) and resumes from its last checkpoint, so it
ends where an uninterrupted run ends, bit for bit. When a trial has trained its frames it
evaluates its checkpoint on the evaluation maps (Ray work too) and returns the episodes in its
final checkpoint; the driver, the only writer, records them in the best-known store as the
trial's method, task and training seed.

The grid's folder holds ``grid.json`` (what was asked) and Tune's experiment ``grid/``;
``resume_grid`` continues a grid whose driver stopped, redoing no finished trial.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from combrl import envs, rl
from combrl.envs._io import atomic_write
from combrl.envs._version import combrl_version

from .runner import EvaluationResult, evaluate, record_evaluation
from .store import BestKnownStore, EpisodeRow, StoreError

__all__ = [
    "GridError",
    "GridResult",
    "GridSpec",
    "TrialOutcome",
    "grid_runs",
    "resume_grid",
    "run_grid",
    "trial_method",
]

EXPERIMENT = "grid"
SPEC_FILE = "grid.json"
EVALUATION_FILE = "evaluation.json"
_CHECKPOINT_FILES = ("checkpoint.pt", "config.json", "progress.csv")


class GridError(ValueError):
    """A grid that cannot run as asked (bad preset, task, seeds, resources or address)."""


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """What a grid trains: every preset × task × seed, each for ``frames`` env steps."""

    presets: tuple[str, ...]
    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    frames: int
    overrides: tuple[tuple[str, Any], ...] = ()
    """``PPOConfig`` fields set on top of every preset (the method's name then says so)."""
    cpus_per_run: int = 2
    """CPUs Tune reserves per trial; also the trial's torch threads unless overridden."""
    gpus_per_run: float = 0
    """GPUs per trial: with any, the trial trains on CUDA; with none, on the CPU."""
    eval_episodes: int = 5
    """Episodes per evaluation map (the protocol: 5)."""
    eval_maps: int = len(envs.EVALUATION_SEEDS)
    """How many of the evaluation maps each trial is evaluated on (the protocol: all 100)."""
    max_failures: int = 3
    """Restarts of a trial whose worker died before the trial counts as failed."""

    def trials(self) -> list[tuple[str, str, int]]:
        return [(p, t, s) for p in self.presets for t in self.tasks for s in self.seeds]

    def config(self, preset: str, task: str) -> rl.PPOConfig:
        """The trial's configuration: the preset on the task, the overrides, its threads and device."""
        values = dict(self.overrides)
        if "device" in values:
            raise GridError("--set device is the grid's to choose: a trial trains on CUDA with --gpus-per-run > 0")
        values.setdefault("threads", self.cpus_per_run)
        values["device"] = "cuda" if self.gpus_per_run > 0 else "cpu"  # auto would take a GPU Tune did not give
        return rl.preset(preset, task, **values)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {"overrides": dict(self.overrides)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> GridSpec:
        data = dict(data)
        return cls(
            presets=tuple(data.pop("presets")),
            tasks=tuple(data.pop("tasks")),
            seeds=tuple(int(s) for s in data.pop("seeds")),
            overrides=tuple(dict(data.pop("overrides", {})).items()),
            **data,
        )


def trial_method(preset: str, overrides: Sequence[tuple[str, Any]] = ()) -> str:
    """The store's method name of a grid's runs: the preset, plus any overrides (``ppo-0.99`` or
    ``ppo-0.99+hidden=128,network=small``), so a changed configuration is never filed as the preset."""
    if not overrides:
        return preset
    return preset + "+" + ",".join(f"{k}={v}" for k, v in sorted(overrides))


@dataclasses.dataclass(frozen=True)
class TrialOutcome:
    preset: str
    task: str
    seed: int
    method: str
    status: str
    """TERMINATED (trained and evaluated), ERROR, or UNFINISHED (the driver stopped first)."""
    frames: int
    eval_return_mean: float | None
    path: str
    error: str | None = None


@dataclasses.dataclass(frozen=True)
class GridResult:
    out: Path
    trials: tuple[TrialOutcome, ...]
    recorded_episodes: int
    """Episode rows the driver recorded in the store in this call."""

    @property
    def failed(self) -> tuple[TrialOutcome, ...]:
        """Trials that ended in an error (their workers failed ``max_failures`` times)."""
        return tuple(t for t in self.trials if t.status == "ERROR")

    @property
    def unfinished(self) -> tuple[TrialOutcome, ...]:
        """Trials neither finished nor failed: the driver was stopped (Ctrl-C) before they ended."""
        return tuple(t for t in self.trials if t.status == "UNFINISHED")


# ------------------------------------------------------------------------------ validation


def validate(spec: GridSpec) -> GridSpec:
    """Every trial's configuration built once (unknown presets, tasks and bad overrides fail
    here, before Ray starts); tasks in canonical spelling. Raises :class:`GridError`."""
    if not spec.presets:
        raise GridError("no presets: give --presets, e.g. ppo-0.99,ppo-vd-1")
    if not spec.tasks:
        raise GridError("no tasks: give --tasks, e.g. pointtsp")
    if not spec.seeds:
        raise GridError("no seeds: give --seeds, e.g. 0-4")
    if len(set(spec.seeds)) != len(spec.seeds):
        raise GridError(f"a seed is listed twice in {list(spec.seeds)}: two trials would be the same run")
    if spec.frames < 1:
        raise GridError(f"frames must be >= 1, got {spec.frames}")
    if spec.cpus_per_run < 1 or spec.gpus_per_run < 0 or spec.max_failures < 0:
        raise GridError("--cpus-per-run must be >= 1, --gpus-per-run and max_failures >= 0")
    if spec.eval_episodes < 1 or not 1 <= spec.eval_maps <= len(envs.EVALUATION_SEEDS):
        raise GridError(f"eval_episodes must be >= 1 and eval_maps in [1, {len(envs.EVALUATION_SEEDS)}]")
    try:
        tasks = tuple(envs.canonical_task_name(t) for t in spec.tasks)
        spec = dataclasses.replace(spec, tasks=tasks)
        for preset in spec.presets:
            for task in tasks:
                spec.config(preset, task)
    except (KeyError, ValueError, TypeError) as error:  # ConfigError is a ValueError
        raise GridError(str(error).strip("'\"")) from None
    return spec


def require_ray() -> None:
    """Ray Tune is an optional extra of combrl: say how to install it before anything is written."""
    import importlib.util

    if importlib.util.find_spec("ray") is None or importlib.util.find_spec("ray.tune") is None:
        raise GridError("combrl grid runs on Ray Tune, which is not installed: pip install 'combrl[grid]'")


def check_address(address: str, timeout_s: float = 3.0) -> None:
    """A ``host:port`` (or ``ray://host:port``) that nothing answers on is an error now, not a
    hang inside ``ray.init``. ``auto`` (a cluster this machine belongs to) is left to Ray."""
    if address.startswith("ray://"):
        raise GridError(
            f"--address {address}: Ray Client is not supported (the driver must run on a cluster node, "
            "which writes the store); run combrl grid on the head node with --address auto or host:port"
        )
    if address == "auto":
        return
    match = re.fullmatch(r"(?:ray://)?\[?([^\]]+?)\]?:(\d+)", address)
    if match is None:
        raise GridError(f"bad --address {address!r}: use host:port of a Ray head (e.g. 10.0.0.5:6379) or auto")
    host, port = match[1], int(match[2])
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as error:
        raise GridError(
            f"no Ray head answers at {address} ({error.strerror or error}); start one with "
            "'ray start --head' there, or leave --address out to run on this machine"
        ) from None


def _check_resources(spec: GridSpec, cluster: Mapping[str, float], where: str) -> None:
    """A trial must fit on one node: a request larger than every node would wait forever."""
    cpus, gpus = cluster.get("CPU", 0.0), cluster.get("GPU", 0.0)
    if spec.cpus_per_run > cpus:
        raise GridError(f"--cpus-per-run {spec.cpus_per_run} is more than {where} has ({cpus:g} CPUs)")
    if spec.gpus_per_run > gpus:
        raise GridError(f"--gpus-per-run {spec.gpus_per_run:g} is more than {where} has ({gpus:g} GPUs)")


# ------------------------------------------------------------------------------ the trial


def _trial(config: dict[str, Any]) -> None:
    """One Tune trial: train (or resume) the run in ``<trial folder>/run``, report every update,
    then evaluate and report the episodes in the final checkpoint."""
    from ray import tune

    spec = GridSpec.from_json(config["spec"])
    preset, task, seed = config["preset"], config["task"], int(config["seed"])
    method = trial_method(preset, spec.overrides)
    # Tune runs a trial in its working directory and, with sync_artifacts, copies that to the
    # storage on every checkpoint, from whichever node ran it.
    run = Path.cwd() / "run"

    def report(row: Mapping[str, Any], names: Sequence[str] = _CHECKPOINT_FILES) -> None:
        """Metrics and a Tune checkpoint of the run folder's ``names``."""
        metrics = {k: v for k, v in row.items() if isinstance(v, (int, float))}
        with tempfile.TemporaryDirectory() as tmp:
            _copy_files(run, Path(tmp), names)
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))

    if not (run / "checkpoint.pt").exists():
        restored = tune.get_checkpoint()  # another node, or a folder lost with its worker
        if restored is not None:
            with restored.as_directory() as folder:
                restore_run_folder(Path(folder), run)
    if (run / "checkpoint.pt").exists():
        result = rl.resume(run, frames=spec.frames, on_update=report)
    else:
        result = rl.train(
            task, spec.config(preset, task), frames=spec.frames, seed=seed, out=run, preset_name=preset,
            on_update=report, overwrite=True,  # a worker that died before its first checkpoint left a folder
        )  # fmt: skip
    evaluation = evaluate(
        str(result.checkpoint),
        task,
        seeds=list(envs.EVALUATION_SEEDS)[: spec.eval_maps],
        episodes=spec.eval_episodes,
        method=method,
        train_seed=seed,
    )
    policy_id = f"{config['experiment']}/{_trial_name_of(preset, task, seed, spec)}/run/checkpoint.pt"
    evaluation = dataclasses.replace(
        evaluation, episodes=tuple(dataclasses.replace(r, policy_id=policy_id) for r in evaluation.episodes)
    )
    atomic_write(run / EVALUATION_FILE, json.dumps([_episode_json(r) for r in evaluation.episodes]) + "\n")
    metrics = {"frames": result.frames, "eval_return_mean": float(evaluation.returns.mean()), "evaluated": 1}
    report(metrics, (*_CHECKPOINT_FILES, EVALUATION_FILE))


def restore_run_folder(checkpoint: Path, run: Path) -> None:
    """Put a Tune checkpoint's files (the trainer's checkpoint, configuration and log) into an
    empty run folder, from which :func:`rl.resume` continues the run exactly."""
    run.mkdir(parents=True, exist_ok=True)
    _copy_files(checkpoint, run, _CHECKPOINT_FILES)


def _copy_files(source: Path, target: Path, names: Sequence[str]) -> None:
    """Copy the files ``names`` that exist in ``source`` into ``target``."""
    for name in names:
        if (source / name).exists():
            shutil.copy2(source / name, target / name)


def _trial_name(trial: Any) -> str:
    c = trial.config
    return _trial_name_of(c["preset"], c["task"], int(c["seed"]), GridSpec.from_json(c["spec"]))


def _trial_name_of(preset: str, task: str, seed: int, spec: GridSpec) -> str:
    return re.sub(r"[^A-Za-z0-9_.+=,-]", "_", f"{task}_{trial_method(preset, spec.overrides)}_seed{seed}")


def grid_runs(out: str | Path) -> list[tuple[Path, str, str]]:
    """(run folder, task, method) of every trial of the grid in ``out`` that has started, where
    its storage is a local path (a URI's trials are read with Tune's own tools)."""
    out = Path(out)
    saved = json.loads((out / SPEC_FILE).read_text())
    spec = GridSpec.from_json(saved["spec"])
    experiment = Path(saved["storage"]) / EXPERIMENT
    runs = []
    for config_path in sorted(experiment.glob("*/run/config.json")):
        config = json.loads(config_path.read_text())
        runs.append((config_path.parent, config["task"], trial_method(config["preset"], spec.overrides)))
    return runs


# ------------------------------------------------------------------------------ the driver


def _read_evaluation(checkpoint: Any) -> list[EpisodeRow] | None:
    with checkpoint.as_directory() as folder:
        path = Path(folder) / EVALUATION_FILE
        if not path.exists():
            return None
        rows = json.loads(path.read_text())
    return [_episode_from_json(row) for row in rows]


def _episode_json(row: EpisodeRow) -> dict[str, Any]:
    """An episode as JSON (an example's path and rewards as lists), for the driver to read back."""
    value = dataclasses.asdict(row)
    for name in ("path", "rewards"):
        if value[name] is not None:
            value[name] = value[name].tolist()
    return value


def _episode_from_json(value: dict[str, Any]) -> EpisodeRow:
    import numpy as np

    fields: dict[str, Any] = dict(value, entries=tuple(value["entries"]))
    for name in ("path", "rewards"):
        fields[name] = None if value.get(name) is None else np.asarray(value[name])
    return EpisodeRow(**fields)


def _record(store: BestKnownStore, rows: list[EpisodeRow]) -> EvaluationResult:
    import numpy as np

    first = rows[0]
    result = EvaluationResult(
        method=first.method,
        task=first.task,
        instance_seeds=tuple(dict.fromkeys(r.instance_seed for r in rows)),
        returns=np.array([r.episode_return for r in rows]),
        returns_099=np.array([r.return_099 for r in rows]),
        lengths=np.array([r.length for r in rows]),
        success=np.array([r.success for r in rows]),
        new_best=0,
        episodes=tuple(rows),
    )
    return record_evaluation(result, store, version=combrl_version())


def _in_store(store: BestKnownStore, rows: list[EpisodeRow]) -> bool:
    """Whether every one of these episodes is already recorded (same key, same return)."""
    held = {
        (r.train_seed, r.instance_seed, r.eval_seed, r.episode): r.episode_return
        for r in store.episodes(method=rows[0].method, task=rows[0].task)
    }
    return all(held.get((r.train_seed, r.instance_seed, r.eval_seed, r.episode)) == r.episode_return for r in rows)


class _Recorder:
    """The driver's only writer: records each trial's evaluation in the store, once per call."""

    def __init__(self, store: Path, say: Callable[[str], object]) -> None:
        self.store, self.say, self.recorded = store, say, 0
        self._done: set[tuple[str, str, int]] = set()
        # Opened once now, before Ray starts: a store that cannot be written (a folder, a file
        # that is not a store) is refused before any trial trains, not after the whole grid.
        try:
            with BestKnownStore(store):
                pass
        except (StoreError, OSError) as error:
            raise GridError(f"--store {store}: {error}") from None

    def record(self, rows: list[EpisodeRow]) -> None:
        key = (rows[0].method, rows[0].task, rows[0].train_seed)
        if key in self._done:
            return
        with BestKnownStore(self.store) as store:
            if _in_store(store, rows):  # a resumed grid's finished trial: its rows keep their set_best
                self._done.add(key)
                return
            result = _record(store, rows)
        self._done.add(key)
        self.recorded += result.added + result.replaced
        maps = len(result.instance_seeds)
        self.say(
            f"{rows[0].task} {rows[0].method} seed {rows[0].train_seed}: mean return {result.returns.mean():.3f} "
            f"on {maps} maps × {len(rows) // maps} episodes, recorded"
        )

    def record_safely(self, rows: list[EpisodeRow]) -> None:
        """As :meth:`record`, but a store error (a locked file) is reported, not raised: raised
        inside Tune's loop it would stop every trial. The sweep after the grid tries again."""
        try:
            self.record(rows)
        except (OSError, RuntimeError, ValueError) as error:
            self.say(f"could not record {rows[0].method} seed {rows[0].train_seed} yet: {error}")

    def callback(self, key: str) -> Any:
        """A Tune callback that records a trial as soon as it completes (so a driver stopped
        later has lost nothing that finished). Tune pickles callbacks with the experiment and a
        resumed grid gets them back, so it holds only ``key`` and finds the live recorder."""
        from ray import tune

        class RecordOnComplete(tune.Callback):
            def __init__(self, key: str) -> None:
                self.key = key

            def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
                recorder = _RECORDERS.get(self.key)
                rows = _read_evaluation(trial.checkpoint) if trial.checkpoint is not None else None
                if recorder is not None and rows:
                    recorder.record_safely(rows)

        return RecordOnComplete(key)


_RECORDERS: dict[str, _Recorder] = {}
"""The driver's live recorder of each grid being fitted, by the grid's folder."""


def _init_ray(address: str | None) -> Callable[[], None]:
    """Start Ray here (quiet, no dashboard) or join ``address``; returns how to let go of it."""
    import ray

    if ray.is_initialized():  # the caller's session (a notebook, a test): use it, leave it up
        return lambda: None
    if address is None:
        # "local", not None: with None Ray first joins the cluster named in /tmp/ray/ray_current_cluster,
        # and a cluster that died without `ray stop` leaves that file behind; ray.init then waits on its
        # dead address for minutes. No --address means a Ray of this grid's own, always.
        ray.init(
            address="local",
            include_dashboard=False,
            logging_level=logging.ERROR,
            log_to_driver=False,
            configure_logging=False,
        )
    else:
        ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False, configure_logging=False)
    return ray.shutdown


def _cluster_check(spec: GridSpec, address: str | None) -> None:
    import ray

    nodes = [n["Resources"] for n in ray.nodes() if n.get("Alive")]
    largest = {
        "CPU": max((n.get("CPU", 0.0) for n in nodes), default=0.0),
        "GPU": max((n.get("GPU", 0.0) for n in nodes), default=0.0),
    }
    _check_resources(spec, largest, "this machine" if address is None else "any node of the cluster")


def run_grid(
    spec: GridSpec,
    out: str | Path,
    *,
    store: str | Path,
    address: str | None = None,
    storage: str | None = None,
    progress: Callable[[str], object] | None = None,
) -> GridResult:
    """Run every trial of ``spec`` on Ray Tune into ``out`` (a new or empty folder) and record
    the finished trials' evaluations in ``store``. ``address`` joins a running Ray cluster;
    ``storage`` (a path or URI shared by the cluster's nodes) is where Tune keeps trials and
    checkpoints, ``out`` by default."""
    require_ray()
    spec = validate(spec)
    out = Path(out).resolve()
    if (out / SPEC_FILE).exists():
        raise GridError(f"{out} already holds a grid: continue it with --resume {out}, or pick another --out")
    if address is None:
        _check_resources(spec, {"CPU": float(os.cpu_count() or 1), "GPU": _local_gpus()}, "this machine")
    else:
        check_address(address)
        if storage is None:
            raise GridError(
                "--address needs --storage: a path or URI every node of the cluster can reach (trials "
                "on other nodes write their checkpoints there)"
            )
    if storage is not None:
        check_storage(storage)  # before anything is written: a refused storage leaves nothing behind
    storage_path = storage or str(out)

    def claim() -> None:  # only once Ray is up and the resources are known to fit
        out.mkdir(parents=True, exist_ok=True)
        record = {"spec": spec.to_json(), "storage": storage_path}
        atomic_write(out / SPEC_FILE, json.dumps(record, indent=1) + "\n")

    return _fit(spec, out, storage_path, store=store, address=address, restore=False, progress=progress, ready=claim)


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def error_line(error: BaseException) -> str:
    """What went wrong in a trial, in one plain line: the exception the trial raised (Ray wraps it
    in a RayTaskError whose text opens with a coloured worker title and a traceback)."""
    cause = getattr(error, "cause", None) or error
    lines = [line.strip() for line in _ANSI.sub("", str(cause)).splitlines() if line.strip()]
    text = lines[-1] if lines and lines[0].startswith(("Traceback", "ray::")) else (lines[0] if lines else "")
    return f"{type(cause).__name__}: {text}" if text else type(cause).__name__


class _OneLineTrialErrors(logging.Filter):
    """Tune logs a failed trial attempt with the worker's whole traceback (coloured, naming the
    worker process); this keeps its message and the trial's own error in one plain line. The full
    traceback stays in the trial's folder (Tune's ``error.txt``)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and record.exc_info[1] is not None:
            record.msg = f"{record.getMessage()}: {error_line(record.exc_info[1])}"
            record.args, record.exc_info, record.exc_text = (), None, None
        return True


def check_storage(storage: str) -> None:
    """A ``--storage`` Tune could not write is an error now, before the grid claims its folder:
    a URI whose filesystem pyarrow (Tune's storage layer) does not know, or a local path that is a
    file or under one."""
    if "://" in storage:
        from pyarrow import fs

        try:
            fs.FileSystem.from_uri(storage)
        except Exception as error:  # pyarrow raises ArrowInvalid, ValueError or OSError by scheme
            raise GridError(f"--storage {storage}: Tune cannot use it ({error})") from None
        return
    path = Path(storage).expanduser().resolve()
    for folder in (path, *path.parents):
        if folder.exists():
            if not folder.is_dir():
                raise GridError(f"--storage {storage}: {folder} is a file, not a folder for Tune's trials")
            return


def resume_grid(
    out: str | Path, *, store: str | Path, address: str | None = None, progress: Callable[[str], object] | None = None
) -> GridResult:
    """Continue the grid in ``out`` whose driver stopped: finished trials stay finished,
    unfinished ones resume from their last checkpoints, failed ones are tried again."""
    require_ray()
    out = Path(out).resolve()
    if not (out / SPEC_FILE).exists():
        raise GridError(f"{out} holds no grid ({SPEC_FILE} is missing): start one with --presets/--tasks/--seeds")
    saved = json.loads((out / SPEC_FILE).read_text())
    spec = validate(GridSpec.from_json(saved["spec"]))
    if address is not None:
        check_address(address)
    return _fit(
        spec, out, saved["storage"], store=store, address=address, restore=True, progress=progress, ready=lambda: None
    )


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _local_gpus() -> float:
    import torch

    return float(torch.cuda.device_count())


def _fit(
    spec: GridSpec,
    out: Path,
    storage_path: str,
    *,
    store: str | Path,
    address: str | None,
    restore: bool,
    progress: Callable[[str], object] | None,
    ready: Callable[[], None],
) -> GridResult:
    from ray import tune

    say = progress or (lambda text: None)
    # Tune warns each time a checkpoint per update makes it snapshot the experiment: expected here.
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    recorder = _Recorder(Path(store), say)
    release = _init_ray(address)
    tune_logger, one_line = logging.getLogger("ray.tune.execution.tune_controller"), _OneLineTrialErrors()
    tune_logger.addFilter(one_line)
    try:
        _cluster_check(spec, address)
        ready()
        _RECORDERS[str(out)] = recorder
        trainable = tune.with_resources(_trial, {"cpu": spec.cpus_per_run, "gpu": spec.gpus_per_run})
        experiment = f"{storage_path.rstrip('/')}/{EXPERIMENT}"
        if restore and tune.Tuner.can_restore(experiment):
            tuner = tune.Tuner.restore(experiment, trainable, resume_unfinished=True, resume_errored=True)
        else:
            tuner = tune.Tuner(
                trainable,
                param_space={
                    "preset": tune.grid_search(list(spec.presets)),
                    "task": tune.grid_search(list(spec.tasks)),
                    "seed": tune.grid_search(list(spec.seeds)),
                    "spec": spec.to_json(),
                    "experiment": experiment,
                },
                tune_config=tune.TuneConfig(trial_dirname_creator=_trial_name, trial_name_creator=_trial_name),
                run_config=tune.RunConfig(
                    name=EXPERIMENT,
                    storage_path=storage_path,
                    failure_config=tune.FailureConfig(max_failures=spec.max_failures),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
                    sync_config=tune.SyncConfig(sync_artifacts=True),
                    callbacks=[recorder.callback(str(out))],
                    verbose=0,
                ),
            )
        counts = " × ".join(
            _count(len(x), name) for x, name in ((spec.presets, "preset"), (spec.tasks, "task"), (spec.seeds, "seed"))
        )
        say(f"grid: {_count(len(spec.trials()), 'trial')} ({counts}), {spec.frames:,} frames each; "
            f"Tune experiment {experiment}")  # fmt: skip
        results = tuner.fit()
        outcomes = []
        for result in (results[i] for i in range(len(results))):
            config = result.config or {}
            rows = _read_evaluation(result.checkpoint) if result.checkpoint is not None else None
            if rows:  # a trial the callback recorded is skipped
                recorder.record(rows)
            metrics = result.metrics or {}
            outcomes.append(
                TrialOutcome(
                    preset=config.get("preset", "?"),
                    task=config.get("task", "?"),
                    seed=int(config.get("seed", -1)),
                    method=trial_method(config.get("preset", "?"), spec.overrides),
                    status="TERMINATED" if rows else "ERROR" if result.error is not None else "UNFINISHED",
                    frames=int(metrics.get("frames", 0)),
                    eval_return_mean=metrics.get("eval_return_mean"),
                    path=str(result.path),
                    error=None if result.error is None else error_line(result.error),
                )
            )
        outcomes.sort(key=lambda t: (t.preset, t.task, t.seed))
        return GridResult(out=out, trials=tuple(outcomes), recorded_episodes=recorder.recorded)
    finally:
        tune_logger.removeFilter(one_line)
        _RECORDERS.pop(str(out), None)
        release()
