"""Every code block of README.md and docs/ runs, so none can rot; the docs build strictly; the
README's results table is the one the committed results files give.

A ``python`` block is executed as it stands, in a fresh interpreter in an empty folder, with no
``MUJOCO_GL`` and no display. A ``console`` block is a list of commands, each checked by what
it is: a ``combrl`` command is parsed by the CLI's own parser (every flag and value checked; the
commands are the docs' examples, some of them days of training), ``make T`` must be a target
(``make -n``), ``pip install`` may name only this project and its declared extras, a benchmark
script must accept the flags given (its ``--help``). Anything else is an error here, so that no
block is left unchecked. ``text`` and ``bibtex`` blocks are not code.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from combrl import cli

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
NOT_CODE = {"text", "bibtex"}
FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", re.M | re.S)


def _blocks() -> list[tuple[str, str, str]]:
    found = []
    for page in PAGES:
        text = page.read_text()
        for match in FENCE.finditer(text):
            line = text[: match.start()].count("\n") + 1
            found.append((f"{page.relative_to(ROOT)}:{line}", match.group(1), match.group(2)))
    return found


BLOCKS = _blocks()


def test_every_block_says_what_it_is():
    unknown = [(where, lang) for where, lang, _ in BLOCKS if lang not in NOT_CODE | {"python", "console"}]
    assert not unknown, f"blocks without a language this suite runs (python, console) or {NOT_CODE}: {unknown}"
    assert sum(lang == "python" for _, lang, _ in BLOCKS) >= 4


@pytest.mark.parametrize("where,code", [(w, c) for w, lang, c in BLOCKS if lang == "python"])
def test_python_block_runs(where, code, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{where}:\n{result.stderr[-3000:]}"


def _commands(code: str) -> list[list[str]]:
    """The block's commands, continuation lines joined and comments dropped."""
    joined = re.sub(r"\\\n\s*", " ", code)
    commands = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            commands.append(words)
    return commands


def _extras() -> set[str]:
    return set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])


def _check_command(words: list[str]) -> None:
    name, args = words[0], words[1:]
    if name == "combrl":
        if args in (["--help"], ["--version"]) or args[-1:] == ["--help"]:
            return
        cli._parse(args)  # raises on a flag or value the command does not take
    elif name == "make":
        assert args, "make needs a target here"
        subprocess.run(["make", "-n", *args], cwd=ROOT, check=True, capture_output=True)
    elif name == "pip" and args[:1] == ["install"]:
        for requirement in args[1:]:
            match = re.fullmatch(r"(?:\.|combrl)(?:\[([\w,-]+)\])?", requirement)
            assert match, f"pip install of something other than combrl: {requirement}"
            assert set(filter(None, (match.group(1) or "").split(","))) <= _extras(), requirement
    elif name in ("python", ".venv/bin/python") and args and args[0].startswith("benchmarks/"):
        script = ROOT / args[0]
        assert script.exists(), args[0]
        shown = subprocess.run([sys.executable, str(script), "--help"], cwd=ROOT, capture_output=True, text=True)
        assert shown.returncode == 0, shown.stderr[-2000:]
        for flag in (a.split("=")[0] for a in args[1:] if a.startswith("--")):
            assert flag in shown.stdout, f"{args[0]} takes no {flag}"
    elif name == "export":
        assert all("=" in a for a in args)
    elif name == "ray":
        if importlib.util.find_spec("ray") is None:
            pytest.skip("ray is not installed")
        ray = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
        shown = subprocess.run([ray, args[0], "--help"], capture_output=True, text=True)
        assert shown.returncode == 0, shown.stderr[-2000:]
        for flag in (a.split("=")[0] for a in args[1:] if a.startswith("--")):
            assert flag in shown.stdout, f"ray {args[0]} takes no {flag}"
    else:
        raise AssertionError(f"a command this suite cannot check: {shlex.join(words)}")


@pytest.mark.parametrize("where,code", [(w, c) for w, lang, c in BLOCKS if lang == "console"])
def test_console_block_commands_are_real(where, code):
    commands = _commands(code)
    assert commands, where
    for words in commands:
        try:
            _check_command(words)
        except Exception as error:  # the parser, make, or a check above
            raise AssertionError(f"{where}: {shlex.join(words)}: {error}") from None


def test_the_docs_build_strictly(tmp_path):
    mkdocs = Path(sys.executable).with_name("mkdocs")
    result = subprocess.run([str(mkdocs), "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=ROOT,
                            capture_output=True, text=True)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert (tmp_path / "site" / "index.html").exists()


@pytest.mark.shipped_references  # the table's best-known column is the shipped table's
def test_the_readme_results_table_is_the_committed_results(benchmark_script):
    module = benchmark_script("readme_results")
    for page in module.BLOCKS:
        text = (ROOT / page).read_text()
        assert module.updated(page, text) == text, f"{page}: run python benchmarks/readme_results.py --write"
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
