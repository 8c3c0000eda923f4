"""Test-wide set-up. Rendering needs nothing set: without a display, the renderer picks an
offscreen GL backend itself (``combrl.envs.rendering.offscreen_renderer``)."""

import importlib.util
import os
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"

if "PYTEST_XDIST_WORKER" in os.environ:
    # One pytest-xdist worker per core (make test: -n auto), so each worker and the commands it
    # starts compute on one thread: torch's default (a thread per core) in every worker would put
    # twice as many threads as cores, and a small network's forward pass then waits on threads
    # spinning for a core (measured: an evaluation of one episode 29 s instead of 9 s).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # Training sets torch's threads itself (``PPOConfig.threads``, 2 by default), which would undo
    # that in every test that trains in the worker: there they are capped at the worker's one core
    # (measured, with another process busy on both cores: the evaluation-curve test of
    # tests/rl/test_training.py 22.6 s with two threads, 8.6 s with one). The config still says
    # what it asked for, so each test compares runs made under the same cap. Commands the tests
    # start in a subprocess (the CLI, the docs' examples) keep their own threads. MuJoCo's rollout
    # threads are not torch's and are untouched.
    import torch

    _set_torch_threads = torch.set_num_threads

    def _one_thread_per_worker(requested: int) -> None:
        _set_torch_threads(1)

    _set_torch_threads(1)
    torch.set_num_threads = _one_thread_per_worker


@pytest.fixture(autouse=True)
def _no_shipped_references(request, monkeypatch, tmp_path_factory):
    """Stores made by tests start empty, so that what a test records is all they hold; the
    tests of the shipped references themselves (marked ``shipped_references``) see the table."""
    if request.node.get_closest_marker("shipped_references") is None:
        import combrl.evaluation.references

        monkeypatch.setattr(
            combrl.evaluation.references, "REFERENCES_FILE", tmp_path_factory.getbasetemp() / "none.json.gz"
        )


@pytest.fixture(scope="session")
def benchmark_script():
    """A loader of a script of ``benchmarks/`` as a module (``benchmark_script("learning_study")``),
    importing as it does when it runs as a script: with ``benchmarks/`` on ``sys.path`` for its
    ``_common`` and sibling scripts, and only while it imports. A fresh module on each call."""

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.path.insert(0, str(BENCHMARKS))
        try:
            spec.loader.exec_module(module)
        finally:
            sys.path.remove(str(BENCHMARKS))
        return module

    return load
