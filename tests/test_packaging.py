"""The distribution claims one import name, ``combrl``, and installs beside anything.

The repository keeps the layers as top-level folders (``envs/``, ``planners/``, ``rl/``,
``evaluation/``) and the build maps them into ``combrl.*``. Two ways that could go wrong are checked
here: code that still imports a folder by its bare name (it works from a checkout, where the folder
is on ``sys.path``, and breaks in a wheel), and a wheel that claims other top-level names (PyPI has
packages called ``envs`` and ``planners``, and installing them once overwrote combrl's files).
"""

from __future__ import annotations

import base64
import hashlib
import os
import pkgutil
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("envs", "planners", "rl", "evaluation")


def test_every_module_is_imported_by_its_combrl_name_only():
    # From the repository root, where a bare `import envs` would quietly find the folder.
    code = (
        "import importlib, pkgutil, sys, combrl\n"
        "names = [m.name for m in pkgutil.walk_packages(combrl.__path__, 'combrl.')]\n"
        "for layer in ('envs', 'planners', 'rl', 'evaluation'):\n"
        "    sub = importlib.import_module('combrl.' + layer)\n"
        "    names += [m.name for m in pkgutil.walk_packages(sub.__path__, sub.__name__ + '.')]\n"
        "for name in names:\n"
        "    if not name.endswith('__main__'):\n"
        "        importlib.import_module(name)\n"
        f"bare = sorted(m for m in sys.modules if m.split('.')[0] in {LAYERS + ('combrl_cli',)!r})\n"
        "assert not bare, f'imported by a bare name (works only from a checkout): {bare}'\n"
        "print(len(names))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # rendering needs nothing set
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    assert int(result.stdout) > 40  # every module was found, not an empty walk


def _wheel_by_hand(out: Path, name: str) -> Path:
    """A minimal wheel of a package ``name`` whose ``__init__`` says it is the impostor (PyPI's
    ``envs`` and ``planners`` stand in for any package that claims those names)."""
    files = {f"{name}/__init__.py": b"IMPOSTOR = True\n"}
    info = f"{name}-1.0.dist-info"
    files[f"{info}/METADATA"] = f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n".encode()
    files[f"{info}/WHEEL"] = b"Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    record = ""
    for path, data in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record += f"{path},sha256={digest},{len(data)}\n"
    files[f"{info}/RECORD"] = (record + f"{info}/RECORD,,\n").encode()
    wheel = out / f"{name}-1.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as archive:
        for path, data in files.items():
            archive.writestr(path, data)
    return wheel


@pytest.mark.slow
def test_the_wheel_claims_combrl_only_and_works_beside_packages_named_envs_and_planners(tmp_path):
    source = tmp_path / "source"  # a copy, so that the build writes nothing into the checkout
    for name in ("combrl", *LAYERS):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, source / name)
    wheels = tmp_path / "wheels"
    build = [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(wheels), str(source)]
    subprocess.run(build, check=True, capture_output=True)
    (wheel,) = wheels.glob("combrl-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        top = {name.split("/")[0] for name in archive.namelist()}
    assert top == {"combrl", wheel.name.split("-py3")[0] + ".dist-info"}, top

    # A fresh venv; its dependencies (pip among them) are this interpreter's, through a .pth line,
    # rather than a second download of torch and MuJoCo.
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.check_output([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                                        text=True).strip())  # fmt: skip
    (site / "dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")

    def pip(*args: str) -> None:
        subprocess.run([python, "-m", "pip", "--disable-pip-version-check", "--quiet", *args], check=True,
                       capture_output=True)  # fmt: skip

    impostors = [_wheel_by_hand(wheels, name) for name in ("envs", "planners")]
    pip("install", "--no-deps", "--no-index", str(wheel))
    pip("install", "--no-deps", "--no-index", *map(str, impostors))
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # rendering needs nothing set
    work = tmp_path / "work"  # not the checkout: only the installed files can be found
    work.mkdir()
    store = work / "best.sqlite"
    solve = [python, "-m", "combrl", "solve", "--task", "pointtsp", "--instances", "1-3", "--store", str(store)]
    result = subprocess.run(solve, cwd=work, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    assert store.exists() and "PointTSP" in result.stdout, result.stdout
    check = "import envs, planners, combrl.envs as e; assert envs.IMPOSTOR and planners.IMPOSTOR; print(e.__file__)"
    where = subprocess.run([python, "-c", check], cwd=work, env=env, capture_output=True, text=True)
    assert where.returncode == 0 and str(site) in where.stdout, where.stderr[-2000:]

    pip("uninstall", "--yes", "envs", "planners")  # once deleted combrl's envs/__init__.py
    after = subprocess.run([python, "-c", "import combrl.envs, combrl.planners; print('ok')"], cwd=work, env=env,
                           capture_output=True, text=True)  # fmt: skip
    assert after.stdout.strip() == "ok", after.stderr[-2000:]
    assert [m.name for m in pkgutil.iter_modules([str(site)]) if m.name in LAYERS] == []


def test_a_missing_extra_is_named_with_the_command_that_installs_it(tmp_path):
    # As if installed without [grid] and [python-tsp]: both imports fail, as in a plain install.
    problem = tmp_path / "three.tsp"
    problem.write_text(
        "NAME : three\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n"
        "1 0 0\n2 3 0\n3 0 4\nEOF\n"
    )
    code = (
        "import sys\n"
        "sys.modules['ray'] = sys.modules['python_tsp'] = None  # not installed\n"
        "from combrl import cli\n"
        f"grid = cli.main(['grid', '--presets', 'ppo-0.99', '--tasks', 'pointtsp', '--seeds', '0', "
        f"'--out', {str(tmp_path / 'grid')!r}])\n"
        f"plan = cli.main(['plan', {str(problem)!r}, '--method', 'python-tsp'])\n"
        "print(grid, plan)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.split() == ["2", "2"], result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert lines[0].startswith("combrl grid: error: combrl grid runs on Ray Tune") and "'combrl[grid]'" in lines[0]
    assert lines[1].startswith("combrl plan: error:") and "pip install 'combrl[python-tsp]'" in lines[1], lines
    assert len(lines) == 2 and not (tmp_path / "grid").exists()
