"""consensus/ and sim/dynamics.py: no import cycle, no cross-module private import (an AST scan,
imports inside functions included), and an equation table that names real functions."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import leadfollow.consensus
import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = [*sorted((ROOT / "consensus").glob("*.py")), ROOT / "sim" / "dynamics.py"]

# Pairs exempt from the checks below: none.
KNOWN: set[tuple[str, str]] = set()


def module_name(path: Path) -> str:
    pkg = path.parent.name
    return f"leadfollow.{pkg}" if path.stem == "__init__" else f"leadfollow.{pkg}.{path.stem}"


def imports(path: Path) -> list[tuple[str, str | None]]:
    """``(module, name)`` for every import in the file, at any depth (``name`` None for
    ``import module``)."""
    out: list[tuple[str, str | None]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                # ``from leadfollow.consensus import kernels`` imports a module
                submodule = (ROOT / "consensus" / f"{a.name}.py").exists()
                if node.module == "leadfollow.consensus" and submodule:
                    out.append((f"{node.module}.{a.name}", None))
                else:
                    out.append((node.module, a.name))
    return out


def test_no_private_import_across_modules():
    bad = []
    for path in FILES:
        me = module_name(path)
        for mod, name in imports(path):
            private = (name or "").startswith("_") or any(
                part.startswith("_") and part != "__future__" for part in mod.split(".")
            )
            if private and mod.startswith("leadfollow") and mod != me:
                if (me, mod) not in KNOWN:
                    bad.append(f"{me}: from {mod} import {name}")
    assert not bad, bad


def test_no_import_cycle_in_consensus():
    graph: dict[str, set[str]] = {}
    for path in sorted((ROOT / "consensus").glob("*.py")):
        me = module_name(path)
        deps = {m for m, _ in imports(path) if m.startswith("leadfollow.consensus.")}
        graph[me] = {d for d in deps if d != me and (me, d) not in KNOWN}
        graph[me] -= {a for a, b in KNOWN if b == me}  # the other half of a known cycle
    assert "leadfollow.consensus.sim" not in str(graph)
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                pytest.fail("import cycle: " + " -> ".join([*stack, node, nxt]))
            if nxt not in state:
                visit(nxt, [*stack, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    # the compiled layer: the closed loop's kernels read only the decorators, the constants and
    # the compiled building blocks of its passes (the per-follower rows, the CBF filter, the
    # look-ahead map), which themselves read nothing above the decorators, the constants, the
    # errors and the lowest block, the per-follower rows (adjacency: it reads no other block)
    base = {"leadfollow.consensus.jit", "leadfollow.consensus.numerics"}
    blocks = {
        "leadfollow.consensus.adjacency",
        "leadfollow.consensus.cbf",
        "leadfollow.consensus.unicycle",
    }
    assert graph["leadfollow.consensus.kernels"] <= base | blocks
    rows = "leadfollow.consensus.adjacency"
    for block in blocks:
        allowed = base | {"leadfollow.consensus.errors"} | ({rows} - {block})
        assert graph[block] <= allowed, block


def test_equation_table_covers_eqs_4_to_12_and_theorem_1_with_real_functions():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("### Equations and the functions that compute them", 1)[1]
    section = section.split("\n### ", 1)[0]
    for text in (leadfollow.consensus.__doc__ or "", section):
        for eq in range(3, 13):
            assert f"eq. ({eq})" in text, eq
        assert "Theorem 1" in text and "gain.k_star" in text
        names = set(re.findall(r"\b([a-z]+)\.([a-z_]+[a-z])\b", text))
        names = {
            (m, f) for m, f in names if (ROOT / "consensus" / f"{m}.py").exists() and f != "py"
        }
        assert len(names) >= 15
        for mod, attr in names:
            module = importlib.import_module(f"leadfollow.consensus.{mod}")
            if not hasattr(module, attr):  # a field of a result class, e.g. GainReport.unpinned
                fields = [getattr(c, "__dataclass_fields__", {}) for c in vars(module).values()]
                assert any(attr in f for f in fields), (mod, attr)
            else:
                assert attr in module.__all__, (mod, attr)
