"""Lint, format and types are part of the suite: ruff and mypy must be clean on the whole tree."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> str:
    exe = Path(sys.executable).with_name("ruff")
    if exe.exists():
        return str(exe)
    found = shutil.which("ruff")
    if found is None:
        pytest.fail("ruff is not installed (it is in the dev extra)")
    return found


@pytest.mark.parametrize("args", [["check", "."], ["format", "--check", "."]])
def test_ruff_clean(args):
    proc = subprocess.run([_ruff(), *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_typecheck_tree_mirrors_the_installed_layout():
    """.typecheck/leadfollow is the installed layout as symlinks, one per package-dir entry."""
    package_dir = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"
    ]
    tree = ROOT / ".typecheck"
    for package, folder in package_dir.items():
        link = tree / package.replace(".", "/")
        if package == "leadfollow":
            link = link / "__init__.py"
            folder = f"{folder}/__init__.py"
        assert link.is_symlink(), link
        assert link.resolve() == (ROOT / folder).resolve(), link


def test_mypy_clean():
    """mypy over leadfollow/, planner/, consensus/ and sim/ ([tool.mypy] in pyproject.toml)."""
    proc = subprocess.run(
        [sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    checked = int(re.search(r"in (\d+) source files?", proc.stdout).group(1))
    sources = sum(
        len(list((ROOT / d).rglob("*.py"))) for d in ("leadfollow", "planner", "consensus", "sim")
    )
    # every module (mypy also counts data folders such as sim/scenarios as namespace packages)
    assert checked >= sources, proc.stdout
