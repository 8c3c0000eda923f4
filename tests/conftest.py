"""Test-wide set-up. Rendering needs nothing set: without a display, the renderer picks an
offscreen GL backend itself (``combrl.envs.rendering.offscreen_renderer``)."""

import os

import pytest

if "PYTEST_XDIST_WORKER" in os.environ:
    # One pytest-xdist worker per core (make test: -n auto), so each worker and the commands it
    # starts compute on one thread: torch's default (a thread per core) in every worker would put
    # twice as many threads as cores, and a small network's forward pass then waits on threads
    # spinning for a core (measured: an evaluation of one episode 29 s instead of 9 s). Runs
    # that choose their threads (training's ``threads``, MuJoCo's rollout) still choose them.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(autouse=True)
def _no_shipped_references(request, monkeypatch, tmp_path_factory):
    """Stores made by tests start empty, so that what a test records is all they hold; the
    tests of the shipped references themselves (marked ``shipped_references``) see the table."""
    if request.node.get_closest_marker("shipped_references") is None:
        import combrl.evaluation.references

        monkeypatch.setattr(
            combrl.evaluation.references, "REFERENCES_FILE", tmp_path_factory.getbasetemp() / "none.json.gz"
        )
