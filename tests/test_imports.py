"""Import structure: no cycles, no cross-module private imports, the package layering holds.

Every module of the installed ``leadfollow`` tree (``leadfollow/``, ``planner/``, ``consensus/``,
``sim/``, mapped by pyproject's ``package-dir``) is parsed with :mod:`ast`; every import counts,
wherever it is written: at module level, inside functions, under ``if TYPE_CHECKING:``, relative
(``from . import x``) or as a literal ``importlib.import_module("...")``. The rules:

* **cycle**: no two modules import each other, directly or through others (an import inside a
  function still makes a cycle: it only hides it from the first import);
* **private**: no module imports a ``_name`` from another module (``from m import _x``), or
  reads one off an imported module (``m._x``);
* **layer**: ``planner`` and ``consensus`` import neither ``sim``, each other nor the public API
  (``leadfollow``); no module imports the source folders' names (``planner``, ``consensus``,
  ``sim``: installed, they are ``leadfollow.planner``, ...).

The benchmark scripts under ``benchmarks/`` are scanned too (they use the package as a user
would, so the private and folder rules apply to them).

``KNOWN_VIOLATIONS`` lists the violations present on this branch while they are being fixed. The
test fails on any violation not listed *and* on any listed one that no longer occurs, so the set
can only shrink.
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Violations being fixed (the set can only shrink): none left.
KNOWN_VIOLATIONS: frozenset[str] = frozenset()

#: Sub-package -> the sub-packages it must not import.
FORBIDDEN = {
    "leadfollow.planner": ("leadfollow.consensus", "leadfollow.sim"),
    "leadfollow.consensus": ("leadfollow.planner", "leadfollow.sim"),
}
#: Top-level names that must never be imported: the source folders (installed under leadfollow).
FOLDER_NAMES = ("planner", "consensus", "sim")


@dataclass(frozen=True)
class Import:
    """One import in a module: the module it loads and the name it takes from it, if any."""

    module: str
    name: str | None
    line: int


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def source_modules(root: Path = ROOT) -> dict[str, Path]:
    """Installed module name -> source file, from pyproject's ``packages`` and ``package-dir``."""
    setup = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    package_dir: Mapping[str, str] = setup.get("package-dir", {})
    out: dict[str, Path] = {}
    for package in setup["packages"]:
        # the longest mapped prefix decides the folder (setuptools' rule)
        parts = package.split(".")
        for i in range(len(parts), -1, -1):
            prefix = ".".join(parts[:i])
            if prefix in package_dir or i == 0:
                base = package_dir.get(prefix, "") if i else package_dir.get("", "")
                folder = root / base / Path(*parts[i:])
                break
        for py in sorted(folder.glob("*.py")):
            name = package if py.stem == "__init__" else f"{package}.{py.stem}"
            out[name] = py
    return out


def _resolve_relative(module: str, is_package: bool, level: int, target: str | None) -> str:
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join([*base, target] if target else base)


def imports_of(module: str, source: str, *, is_package: bool, known: Iterable[str]) -> list[Import]:
    """Every import in ``source`` (module ``module``), including those inside functions."""
    known = set(known)
    tree = ast.parse(source)
    out: list[Import] = []
    aliases: dict[str, str] = {}  # local name -> imported module
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.append(Import(a.name, None, node.lineno))
                if a.asname:
                    aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            base = (
                _resolve_relative(module, is_package, node.level, node.module)
                if node.level
                else node.module or ""
            )
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in known:  # `from pkg import module`
                    out.append(Import(sub, None, node.lineno))
                    aliases[a.asname or a.name] = sub
                else:
                    out.append(Import(base, a.name, node.lineno))
        elif isinstance(node, ast.Call):
            func = node.func
            called = (
                func.attr
                if isinstance(func, ast.Attribute)
                else func.id
                if isinstance(func, ast.Name)
                else ""
            )
            if (
                called == "import_module"
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)
            ):
                out.append(Import(node.args[0].value, None, node.lineno))
    # `import leadfollow.x.y as m; m._private` reads a private name off another module
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and _is_private(node.attr)
        ):
            out.append(Import(aliases[node.value.id], node.attr, node.lineno))
    return out


def _cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, edges = work[-1]
            for nxt in edges:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on_stack.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
    return sorted(found)


def violations(modules: Mapping[str, Path]) -> set[str]:
    """Every rule violation in ``modules`` (installed name -> source file), as readable lines."""
    known = set(modules)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    out: set[str] = set()
    for module, path in modules.items():
        is_package = path.name == "__init__.py"
        for imp in imports_of(module, path.read_text(), is_package=is_package, known=known):
            top = imp.module.split(".")[0]
            if top in FOLDER_NAMES:
                out.add(f"layer: {module} imports the source folder {imp.module}")
            if imp.module in known and imp.module != module:
                graph[module].add(imp.module)
            if imp.name and _is_private(imp.name) and imp.module != module:
                out.add(f"private: {module} imports {imp.name} from {imp.module}")
            for pkg, banned in FORBIDDEN.items():
                if module == pkg or module.startswith(pkg + "."):
                    for b in (*banned, "leadfollow"):
                        if imp.module == b or (
                            b != "leadfollow" and imp.module.startswith(b + ".")
                        ):
                            out.add(f"layer: {module} imports {imp.module}")
    for comp in _cycles(graph):
        out.add("cycle: " + ", ".join(comp))
    return out


# --------------------------------------------------------------------------- the real tree


MODULES = source_modules()
#: The benchmark scripts use the package like any user: the private and folder rules apply.
SCRIPTS = {f"benchmarks.{p.stem}": p for p in sorted((ROOT / "benchmarks").glob("*.py"))}


def test_every_installed_module_is_scanned():
    """The scan covers the same modules as the installed package (nothing is skipped)."""
    import importlib
    import pkgutil

    import leadfollow

    names = {"leadfollow"}
    for sub in ("planner", "consensus", "sim"):
        pkg = importlib.import_module(f"leadfollow.{sub}")
        names.add(pkg.__name__)
        names |= {i.name for i in pkgutil.walk_packages(pkg.__path__, f"leadfollow.{sub}.")}
    names |= {i.name for i in pkgutil.walk_packages(leadfollow.__path__, "leadfollow.")}
    assert set(MODULES) == names


def test_import_structure():
    found = violations({**MODULES, **SCRIPTS})
    print("\n".join(["import-structure violations:", *sorted(found)]))
    new = sorted(found - KNOWN_VIOLATIONS)
    gone = sorted(KNOWN_VIOLATIONS - found)
    assert not new, "new import-structure violations:\n" + "\n".join(new)
    assert not gone, "fixed: remove from KNOWN_VIOLATIONS in tests/test_imports.py:\n" + "\n".join(
        gone
    )


# --------------------------------------------------------------------------- the scanner itself


def _tree(tmp_path: Path, files: Mapping[str, str]) -> dict[str, Path]:
    out = {}
    for name, text in files.items():
        path = tmp_path / (name.replace(".", "/") + ".py")
        if name in {f.rsplit(".", 1)[0] for f in files if "." in f}:
            path = tmp_path / name.replace(".", "/") / "__init__.py"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        out[name] = path
    return out


SCANNER_CASES = [
    # (files, expected violations)
    (
        {"leadfollow.consensus.a": "def f():\n    from leadfollow.consensus.b import g\n"},
        set(),
    ),
    (
        {
            "leadfollow.consensus.a": "def f():\n    from leadfollow.consensus.b import g\n",
            "leadfollow.consensus.b": "from leadfollow.consensus.a import f\n",
        },
        {"cycle: leadfollow.consensus.a, leadfollow.consensus.b"},
    ),
    (
        {
            "leadfollow.consensus": "",
            "leadfollow.consensus.a": "from . import b\n",
            "leadfollow.consensus.b": "import importlib\nimportlib.import_module('leadfollow"
            ".consensus.c')\n",
            "leadfollow.consensus.c": "from .a import x\n",
        },
        {"cycle: leadfollow.consensus.a, leadfollow.consensus.b, leadfollow.consensus.c"},
    ),
    (
        {
            "leadfollow.sim.a": "from leadfollow.sim.b import _h, ok\n",
            "leadfollow.sim.b": "import leadfollow.sim.c as c\nc._x\nc.y\n",
            "leadfollow.sim.c": "def _own():\n    pass\n_own.__name__\n",
        },
        {
            "private: leadfollow.sim.a imports _h from leadfollow.sim.b",
            "private: leadfollow.sim.b imports _x from leadfollow.sim.c",
        },
    ),
    (
        {
            "leadfollow.planner.a": "def f():\n    import leadfollow.sim.x\n",
            "leadfollow.consensus.a": "from leadfollow.planner.a import f\nimport sim.y\n",
            "leadfollow.sim.x": "from leadfollow.planner.a import f\nfrom leadfollow import plan\n",
        },
        {
            "layer: leadfollow.planner.a imports leadfollow.sim.x",
            "layer: leadfollow.consensus.a imports leadfollow.planner.a",
            "layer: leadfollow.consensus.a imports the source folder sim.y",
            "cycle: leadfollow.planner.a, leadfollow.sim.x",
        },
    ),
]


@pytest.mark.parametrize(("files", "expected"), SCANNER_CASES)
def test_scanner_finds_violations(tmp_path, files, expected):
    assert violations(_tree(tmp_path, files)) == expected


def test_relative_import_resolution():
    assert _resolve_relative("leadfollow.sim.figures.bench", False, 2, "bench") == (
        "leadfollow.sim.bench"
    )
    assert (
        _resolve_relative("leadfollow.sim.figures", True, 1, "run") == "leadfollow.sim.figures.run"
    )
    assert _resolve_relative("leadfollow.sim.x", False, 1, None) == "leadfollow.sim"
