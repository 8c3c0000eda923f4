"""The import picture of DESIGN.md: layers import downward only, and no module imports in a circle.

Layers, lowest first: ``envs``, the solvers (``planners``), the robot's side (``planners.robot``),
``rl``, ``evaluation``, the CLI (``combrl`` itself). The scan reads every module's source (the
imports inside functions too: a lazy import that runs upward is still an upward import) and
resolves relative imports, so it needs no import to run.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"combrl.envs": "envs", "combrl.planners": "planners", "combrl.rl": "rl", "combrl.evaluation": "evaluation"}
LAYERS = ("combrl.envs", "combrl.planners", "combrl.planners.robot", "combrl.rl", "combrl.evaluation", "combrl")


def _modules() -> dict[str, Path]:
    """combrl module name -> its source file, as the build maps the folders."""
    found = {}
    for package, folder in {**FOLDERS, "combrl": "combrl"}.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([package, *parts])] = path
    return found


def _layer(module: str) -> int:
    """The index in LAYERS of the deepest layer that holds ``module`` (``combrl`` itself holds the
    CLI: what no other layer holds)."""
    held = [i for i, layer in enumerate(LAYERS[:-1]) if module == layer or module.startswith(layer + ".")]
    return max(held, default=len(LAYERS) - 1)


def _imports(module: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, int, bool]]:
    """(imported combrl module, line, whether it runs at import time) for each import in ``path``.

    ``from package import name`` counts as importing ``package.name`` where that is a module. An
    import under ``if TYPE_CHECKING:`` never runs and is left out."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []

    def visit(node: ast.AST, top: bool) -> None:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return
        if isinstance(node, ast.Import):
            found.extend((alias.name, node.lineno, top) for alias in node.names if alias.name.startswith("combrl"))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            if base.startswith("combrl"):
                for alias in node.names:
                    name = f"{base}.{alias.name}"
                    found.append((name if name in modules else base, node.lineno, top))
        inner = top and not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(tree, True)
    return found


def test_every_import_runs_down_the_layers():
    modules = _modules()
    upward = [
        f"{path.relative_to(ROOT)}:{line} ({LAYERS[_layer(module)]}) imports {target} ({LAYERS[_layer(target)]})"
        for module, path in modules.items()
        for target, line, _ in _imports(module, path, modules)
        if _layer(target) > _layer(module)
    ]
    assert not upward, "upward imports:\n" + "\n".join(upward)
    assert len(modules) > 50  # the scan found the modules, not an empty tree


def test_no_module_imports_itself_in_a_circle():
    modules = _modules()
    graph = {}
    for module, path in modules.items():
        # Only imports that run at import time can close a circle; a package's __init__ importing its
        # own submodules is none, unless one of them imports the package back.
        graph[module] = {target for target, _, top in _imports(module, path, modules) if top and target != module}
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []
    circles = []

    def walk(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                circles.append(" -> ".join(stack[stack.index(nxt) :] + [nxt]))
            elif nxt not in state:
                walk(nxt)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            walk(module)
    assert not circles, "import circles:\n" + "\n".join(circles)


def test_importing_the_solvers_loads_no_simulator_and_no_gymnasium():
    code = (
        "import sys, combrl.planners\n"
        "heavy = ('mujoco', 'gymnasium', 'torch', 'scipy', 'tqdm', 'combrl.envs', 'combrl.planners.robot')\n"
        "print(' '.join(m for m in heavy if m in sys.modules))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split() == [], f"import combrl.planners loaded {result.stdout.strip()}"
