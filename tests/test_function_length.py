"""Function length in the three packages (issue 17): no ``def`` over 100 lines, at most 15 over 60.

Every function and method of ``planner/``, ``consensus/`` and ``sim/`` counts, compiled kernels
included (numba inlines small ``@njit`` helpers, so a long kernel is a choice, not a need), and
its docstring with it. The same count, with the list of the long ones, is printed by::

    python -c "import tests.test_function_length as t; t.main()"
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "consensus", "sim")
#: No function is longer than this.
HARD_LIMIT = 100
#: At most :data:`MAX_LONG` functions are longer than this.
LONG = 60
MAX_LONG = 15


def function_lengths(root: Path = ROOT) -> list[tuple[int, str]]:
    """``(lines, "path:name")`` of every function below the packages, longest first."""
    rows = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    assert node.end_lineno is not None
                    rows.append(
                        (node.end_lineno - node.lineno + 1, f"{path.relative_to(root)}:{node.name}")
                    )
    return sorted(rows, reverse=True)


def test_no_function_over_the_hard_limit():
    over = [f"{name} ({n} lines)" for n, name in function_lengths() if n > HARD_LIMIT]
    assert not over, f"functions over {HARD_LIMIT} lines: {over}"


def test_few_long_functions():
    long = [f"{name} ({n})" for n, name in function_lengths() if n > LONG]
    assert len(long) <= MAX_LONG, f"{len(long)} functions over {LONG} lines: {long}"


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("def f():\n    return 1\n", [(2, "f")]),
        ("class A:\n    def m(self):\n        pass\n\n        pass\n", [(4, "m")]),
        ("async def g():\n" + "    x = 1\n" * 99, [(100, "g")]),
    ],
)
def test_counter_counts_lines_of_each_def(tmp_path, source, expected):
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "m.py").write_text(source)
    got = [(n, name.split(":")[1]) for n, name in function_lengths(tmp_path)]
    assert got == expected


def main() -> None:
    """Print the count and every function over :data:`LONG` lines."""
    rows = function_lengths()
    long = [r for r in rows if r[0] > LONG]
    over = sum(1 for r in rows if r[0] > HARD_LIMIT)
    print(f"{len(long)} over {LONG}; {over} over {HARD_LIMIT}")
    for n, name in long:
        print(n, name)
