"""Test-wide set-up. Rendering needs nothing set: without a display, the renderer picks an
offscreen GL backend itself (``combrl.envs.rendering.offscreen_renderer``)."""

import pytest


@pytest.fixture(autouse=True)
def _no_shipped_references(request, monkeypatch, tmp_path_factory):
    """Stores made by tests start empty, so that what a test records is all they hold; the
    tests of the shipped references themselves (marked ``shipped_references``) see the table."""
    if request.node.get_closest_marker("shipped_references") is None:
        import combrl.evaluation.references

        monkeypatch.setattr(
            combrl.evaluation.references, "REFERENCES_FILE", tmp_path_factory.getbasetemp() / "none.json.gz"
        )
