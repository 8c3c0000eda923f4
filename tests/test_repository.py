"""The repository stays light: no tracked file over 5 MB (training artefacts that are not
evidence, such as optimiser state of finished runs, are not committed; study points keep weights)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 5 * 1024 * 1024


def test_no_tracked_file_is_over_5_mb():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    big = []
    for name in filter(None, listed.decode().split("\0")):
        path = ROOT / name
        if path.is_file() and path.stat().st_size > LIMIT:
            big.append(f"{name} ({path.stat().st_size / 2**20:.1f} MB)")
    assert not big, f"tracked files over 5 MB: {big}; keep weights-only points, not full resume states"
