"""Every module's docstring examples run, imported as installed (``leadfollow.*``).

pytest's ``--doctest-modules`` would import ``planner/geometry.py`` as ``planner.geometry``
(its folder name), a second copy of the module beside ``leadfollow.planner.geometry``; this test
imports each module by its installed name and runs its examples with :mod:`doctest`.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import leadfollow


def _modules() -> list[str]:
    names = ["leadfollow"]
    for info in pkgutil.walk_packages(leadfollow.__path__, "leadfollow."):
        names.append(info.name)
    for sub in ("planner", "consensus", "sim"):
        pkg = importlib.import_module(f"leadfollow.{sub}")
        names += [i.name for i in pkgutil.walk_packages(pkg.__path__, f"leadfollow.{sub}.")]
    return sorted(set(names))


MODULES = _modules()


def test_every_package_is_walked():
    assert {
        "leadfollow.planner.geometry",
        "leadfollow.sim.cli",
        "leadfollow.consensus.gain",
    } <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in finder.find(module, name):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} doctest example(s) failed in {name}"
