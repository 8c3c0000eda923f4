"""Shared by the benchmark scripts: writing their JSON reports."""

from __future__ import annotations

import json
from pathlib import Path


def write_json(report: dict, out: str | Path) -> Path:
    """Write ``report`` to ``out`` atomically (a reader never sees half a file) and say where."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out)
    print(f"wrote {out}")
    return out
