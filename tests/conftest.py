"""Test-wide set-up. ``envs`` no longer picks MuJoCo's GL backend at import (no import-time side
effects), so the tests, which render offscreen without a display, pick EGL themselves."""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"


import pytest  # noqa: E402 (after the GL choice, which must precede any MuJoCo import)


@pytest.fixture(autouse=True)
def _no_shipped_references(request, monkeypatch, tmp_path_factory):
    """Stores made by tests start empty, so that what a test records is all they hold; the
    tests of the shipped references themselves (marked ``shipped_references``) see the table."""
    if request.node.get_closest_marker("shipped_references") is None:
        import evaluation.references

        monkeypatch.setattr(evaluation.references, "REFERENCES_FILE", tmp_path_factory.getbasetemp() / "none.json.gz")
