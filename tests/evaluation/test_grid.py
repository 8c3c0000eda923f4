"""`combrl grid` on local Ray: a tiny grid to the end, a worker killed mid-run, a driver stopped
and resumed, and bad input refused before any trial starts.

The trials are tiny (4 envs, 400 steps per update, 100-step episodes, the small network, 2
evaluation maps × 1 episode) so that a grid of four runs in about a minute on 2 cores."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import torch

from combrl import cli
from combrl.cli import parse_overrides
from combrl.evaluation import BestKnownStore
from combrl.evaluation.grid import EXPERIMENT, GridError, GridSpec, run_grid, trial_method

ray = pytest.importorskip("ray")

TINY = ["num_envs=4", "steps_per_update=400", "minibatch_size=200", "epochs=1", "time_limit=100", "network=small"]
ROOT = Path(__file__).parents[2]


def _tiny(presets=("ppo-0.99",), seeds=(0,), frames=800, cpus=1) -> GridSpec:
    return GridSpec(
        presets=presets, tasks=("PointTSP",), seeds=seeds, frames=frames, overrides=parse_overrides(TINY),
        cpus_per_run=cpus, eval_episodes=1, eval_maps=2,
    )  # fmt: skip


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "combrl", "grid", *args]


def _results(out: Path, trial: str) -> list[dict]:
    """The trial's reported results so far (a line still being written is left out)."""
    path = out / EXPERIMENT / trial / "result.json"
    results = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            results.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return results


def _stored_seeds(store: Path) -> set[int]:
    if not store.exists():
        return set()
    with BestKnownStore(store) as s:
        return {row.train_seed for row in s.episodes(task="PointTSP")}


@pytest.mark.parametrize(
    "args, message",
    [
        (["--presets", "ppo-0.99,nope"], "unknown preset 'nope'"),
        (["--tasks", "mars"], "unknown task 'mars'"),
        (["--seeds", ""], "no seeds"),
        (["--cpus-per-run", "4096"], "more than this machine has"),
        (["--address", "127.0.0.1:9"], "no Ray head answers at 127.0.0.1:9"),
        (["--set", "hidden=3.5"], "bad override in hidden=3.5: Error parsing --hidden"),
        (["--set", "device=cuda"], "--set device is the grid's to choose"),
        (["--address", "ray://10.0.0.1:10001"], "Ray Client is not supported"),
        # A --storage Tune cannot write: refused before grid.json would claim the folder.
        (["--storage", "nonsense://bucket/grid"], "Tune cannot use it"),
        (["--storage", "/etc/hostname/grid"], "/etc/hostname is a file"),
    ],
)
def test_bad_input_is_one_line_before_any_trial_starts(tmp_path, capsys, args, message):
    out = tmp_path / "grid"
    code = cli.main(["grid", "--out", str(out), "--frames", "400", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1, err
    assert not out.exists() and not ray.is_initialized()  # nothing written, Ray never started


@pytest.mark.slow  # Ray's start and a worker's imports: about 45 s, a sixth of the fast suite
def test_the_grid_command_runs_one_trial_end_to_end(tmp_path):
    """The CLI starts Ray, trains one tiny trial, evaluates it and records its episodes. Every
    test that starts Ray is in make test-slow (CI runs it); the fast suite checks the grid's
    parts without Ray: bad input before any trial, a trial resumed from its Tune checkpoint.

    Ray's temp folder names a cluster that died without ``ray stop`` (what a killed ``ray start``
    leaves): the grid starts a Ray of its own instead of waiting on the dead address."""
    out, store = tmp_path / "grid", tmp_path / "store.sqlite"
    ray_tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    try:
        Path(ray_tmp, "ray").mkdir()
        Path(ray_tmp, "ray", "ray_current_cluster").write_text(f"127.0.0.1:{_free_port()}")
        args = ["--presets", "ppo-0.99", "--tasks", "pointtsp", "--seeds", "0", "--frames", "400",
                "--eval-episodes", "1", "--eval-maps", "1", "--out", str(out), "--store", str(store),
                "--set", *TINY]  # fmt: skip
        env = {**os.environ, "RAY_TMPDIR": ray_tmp}
        done = subprocess.run(_cli(*args), cwd=ROOT, capture_output=True, text=True, timeout=180, env=env)
    finally:
        shutil.rmtree(ray_tmp, ignore_errors=True)
    assert done.returncode == 0, done.stdout + done.stderr
    with BestKnownStore(store) as s:
        assert {(row.train_seed, row.instance_seed) for row in s.episodes(task="PointTSP")} == {(0, 1_000_000)}


@pytest.mark.slow
def test_a_stopped_driver_resumes_without_rerunning_finished_trials(tmp_path):
    out, store = tmp_path / "grid", tmp_path / "store.sqlite"
    # One trial at a time (2 CPUs each on a 2-core machine): seed 0 finishes before seed 1 starts.
    args = ["--presets", "ppo-0.99", "--tasks", "pointtsp", "--seeds", "0,1", "--frames", "1600",
            "--cpus-per-run", str(os.cpu_count()), "--eval-episodes", "1", "--eval-maps", "2",
            "--out", str(out), "--store", str(store), "--set", *TINY]  # fmt: skip
    driver = subprocess.Popen(_cli(*args), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = f"PointTSP_{trial_method('ppo-0.99', parse_overrides(TINY))}_seed0"
    deadline = time.monotonic() + 150
    try:
        # The driver records a trial once Tune has marked it finished.
        while 0 not in _stored_seeds(store):
            assert driver.poll() is None and time.monotonic() < deadline, "the first trial did not finish"
            time.sleep(0.5)
        driver.send_signal(signal.SIGINT)  # Ctrl-C: Tune saves the experiment's state and stops
        output, _ = driver.communicate(timeout=60)
        assert driver.returncode == 130 and "interrupted" in output, output  # stopped, not failed
    finally:
        driver.kill()
    finished = _results(out, first)
    resumed = subprocess.run(
        _cli("--resume", str(out), "--store", str(store)), cwd=ROOT, capture_output=True, text=True, timeout=240
    )
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert _results(out, first) == finished  # the finished trial was not run again
    with BestKnownStore(store) as s:
        seeds = {(row.train_seed, row.instance_seed) for row in s.episodes(task="PointTSP")}
    assert seeds == {(t, m) for t in (0, 1) for m in (1_000_000, 1_000_001)}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_a_tiny_grid_runs_to_the_end_and_the_report_lists_its_seeds(local_ray, tmp_path):
    store = tmp_path / "store.sqlite"
    spec = _tiny(presets=("ppo-0.99", "zone-goals"), seeds=(0, 1))  # a flat and a hierarchical agent
    result = run_grid(spec, tmp_path / "grid", store=store)
    assert [(t.preset, t.seed, t.status, t.frames) for t in result.trials] == [
        (p, s, "TERMINATED", 800) for p in ("ppo-0.99", "zone-goals") for s in (0, 1)
    ]
    methods = {p: trial_method(p, spec.overrides) for p in spec.presets}
    with BestKnownStore(store) as s:
        for method in methods.values():
            rows = s.episodes(method=method, task="PointTSP")
            assert sorted({r.train_seed for r in rows}) == [0, 1] and len(rows) == 2 * 2 * 1
    for trial in result.trials:
        run = Path(trial.path) / "run"
        assert (run / "checkpoint.pt").exists() and (run / "config.json").exists()  # the trainer's own folder
    report = tmp_path / "report"
    runs = str(tmp_path / "grid")
    assert cli.main(["report", "--store", str(store), "--out", str(report), "--runs", runs]) == 0
    rows = json.loads((report / "results.json").read_text())
    assert {r["method"]: r["seeds"] for r in rows if r["method"] in methods.values()} == {
        m: 2 for m in methods.values()
    }
    assert (report / "figures" / "pointtsp_learning_curves.png").exists()
    with pytest.raises(GridError, match="already holds a grid"):
        run_grid(spec, tmp_path / "grid", store=store)  # nothing is overwritten


@pytest.mark.slow
def test_a_killed_worker_resumes_and_ends_bit_for_bit_where_an_uninterrupted_run_ends(local_ray, tmp_path):
    from combrl import rl

    spec = _tiny(frames=4000)  # 10 updates
    out = tmp_path / "grid"
    trial = f"PointTSP_{trial_method('ppo-0.99', spec.overrides)}_seed0"
    killed: list[int] = []

    def kill_after_two_updates() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            results = _results(out, trial)
            if len(results) >= 2 and not results[-1].get("evaluated"):
                killed.append(results[-1]["pid"])
                os.kill(results[-1]["pid"], signal.SIGKILL)
                return
            time.sleep(0.05)

    watcher = threading.Thread(target=kill_after_two_updates, daemon=True)
    watcher.start()
    result = run_grid(spec, out, store=tmp_path / "store.sqlite")
    watcher.join()
    assert killed and result.trials[0].status == "TERMINATED", result.trials
    pids = {r["pid"] for r in _results(out, trial)}
    assert killed[0] in pids and len(pids) == 2  # a second worker took the trial over

    reference = rl.train("PointTSP", spec.config("ppo-0.99", "PointTSP"), frames=4000, seed=0,
                         out=tmp_path / "uninterrupted", preset_name="ppo-0.99")  # fmt: skip
    ours = torch.load(Path(result.trials[0].path) / "run" / "checkpoint.pt", weights_only=False)["model"]
    theirs = torch.load(reference.checkpoint, weights_only=False)["model"]
    assert ours.keys() == theirs.keys()
    assert all(torch.equal(ours[k], theirs[k]) for k in ours)


def test_a_trial_moved_to_another_node_resumes_from_its_tune_checkpoint_alone(tmp_path):
    # What a trial restarted where its run folder is gone has: the files it last reported.
    import shutil

    from combrl import rl
    from combrl.evaluation.grid import restore_run_folder

    config = _tiny().config("ppo-0.99", "PointTSP")
    first = rl.train("PointTSP", config, frames=800, seed=0, out=tmp_path / "first", preset_name="ppo-0.99")
    reported = tmp_path / "reported"
    reported.mkdir()
    for name in ("checkpoint.pt", "config.json", "progress.csv"):
        shutil.copy2(first.out / name, reported / name)
    restore_run_folder(reported, tmp_path / "elsewhere" / "run")
    moved = rl.resume(tmp_path / "elsewhere" / "run", frames=1600)
    whole = rl.train("PointTSP", config, frames=1600, seed=0, out=tmp_path / "whole", preset_name="ppo-0.99")
    ours = torch.load(moved.checkpoint, weights_only=False)["model"]
    theirs = torch.load(whole.checkpoint, weights_only=False)["model"]
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)
    assert [row["frames"] for row in _csv(moved.out / "progress.csv")] == ["400", "800", "1200", "1600"]


def _csv(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _raylet_pid(node_manager_port: int) -> int | None:
    """The pid of the raylet that serves ``node_manager_port`` (one node of the cluster)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if args and args[0].endswith(b"raylet") and f"--node_manager_port={node_manager_port}".encode() in args:
            return int(entry.name)
    return None


def _stop_cluster(port: int) -> None:
    """Kill this test's cluster only (every process whose command line names its GCS port):
    ``ray stop`` would kill every Ray on the machine, this process's own session included."""
    marks = (f":{port}".encode(), f"={port}".encode())
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            args = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if any(m + b"\0" in args or m + b" " in args or args.endswith(m) for m in marks):
            try:
                os.kill(int(entry.name), signal.SIGKILL)
            except OSError:
                pass


@pytest.mark.slow
def test_a_two_node_cluster_finishes_a_trial_whose_node_died(tmp_path):
    """The README's cluster commands: a head and a second node on this machine (one CPU each),
    a grid of two trials (one lands on each node), the second node's raylet killed while both
    run; the trial that was on it is tried again where there is room, and every trial's
    evaluation is recorded once."""
    ray_bin = Path(sys.executable).with_name("ray")
    port, node_port = _free_port(), _free_port()
    # Loopback only, and Ray's token authentication on every process (the head makes the token).
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--disable-usage-stats"]
    # The token and Ray's temp folder are the test's own: `ray start` would otherwise leave
    # ~/.ray/auth_token and /tmp/ray/ray_current_cluster behind for every later Ray on the machine.
    ray_tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32), "RAY_TMPDIR": ray_tmp}
    subprocess.run([str(ray_bin), "start", "--head", "--port", str(port), "--include-dashboard=false", *common],
                   check=True, capture_output=True, env=env, timeout=120)  # fmt: skip
    try:
        subprocess.run([str(ray_bin), "start", "--address", f"127.0.0.1:{port}", "--node-manager-port", str(node_port),
                        *common], check=True, capture_output=True, env=env, timeout=120)  # fmt: skip
        out, store, storage = tmp_path / "grid", tmp_path / "store.sqlite", tmp_path / "storage"
        args = ["--presets", "ppo-0.99", "--tasks", "pointtsp", "--seeds", "0,1", "--frames", "40000",
                "--cpus-per-run", "1", "--eval-episodes", "1", "--eval-maps", "1", "--address", f"127.0.0.1:{port}",
                "--storage", str(storage), "--out", str(out), "--store", str(store), "--set", *TINY]  # fmt: skip
        driver = subprocess.Popen(
            _cli(*args), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
        )
        trials = [f"PointTSP_{trial_method('ppo-0.99', parse_overrides(TINY))}_seed{s}" for s in (0, 1)]
        deadline = time.monotonic() + 300
        try:
            # Both trials running (one on each node): kill the second node's raylet.
            while not all(_results(storage, t) for t in trials):
                assert driver.poll() is None and time.monotonic() < deadline, "the trials did not start"
                time.sleep(0.5)
            pid = _raylet_pid(node_port)
            assert pid is not None, "the second node's raylet was not found"
            os.kill(pid, signal.SIGKILL)
            output, _ = driver.communicate(timeout=600)
        finally:
            driver.kill()
        assert driver.returncode == 0, output
        # The trial that was on the dead node was restored from its checkpoint and finished.
        restored = [t for t in trials if any(r["iterations_since_restore"] < r["training_iteration"]
                                             for r in _results(storage, t))]  # fmt: skip
        assert len(restored) == 1, output
        with BestKnownStore(store) as s:
            rows = [(row.train_seed, row.instance_seed) for row in s.episodes(task="PointTSP")]
        assert sorted(rows) == [(0, 1_000_000), (1, 1_000_000)], output  # each trial recorded once
    finally:
        _stop_cluster(port)
        shutil.rmtree(ray_tmp, ignore_errors=True)
