"""Test configuration: headless Matplotlib, hypothesis profile, shared fixtures, and (under
``pytest -n``) one numba compilation of each kernel for the whole run (tests/_numba_lock.py,
tests/_warmup.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

import _numba_lock
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "leadfollow",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.load_profile("leadfollow")

HERE = Path(__file__).resolve().parent
#: Seconds the controller waits at the end for a warm-up still running (then kills it).
WARMUP_BOUND = 120.0
_WARMUP = pytest.StashKey[list[subprocess.Popen]]()

if "PYTEST_XDIST_WORKER" in os.environ:  # an xdist worker: wait for a kernel another compiles
    _numba_lock.install()


def pytest_configure(config: pytest.Config) -> None:
    """The xdist controller starts the warm-up (one process per dimension) while the workers
    start and collect. ``LEADFOLLOW_TEST_WARMUP=0`` turns it off."""
    workers = getattr(config.option, "numprocesses", None)
    if "PYTEST_XDIST_WORKER" in os.environ or not workers:
        return
    if os.environ.get("LEADFOLLOW_TEST_WARMUP", "1") == "0":
        return
    config.stash[_WARMUP] = [
        subprocess.Popen(
            [sys.executable, str(HERE / "_warmup.py"), dim],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "MPLBACKEND": "Agg"},
        )
        for dim in ("2", "3")
    ]


def pytest_unconfigure(config: pytest.Config) -> None:
    for proc in config.stash.get(_WARMUP, []):
        try:
            proc.wait(WARMUP_BOUND)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="session")
def paper():
    """The built-in paper scenario."""
    from leadfollow.sim.scenario import load_scenario

    return load_scenario("paper")


@pytest.fixture(scope="session")
def paper_plan(paper):
    """The paper scenario's leader path with its own planner settings (RRT*, 5 000 iterations,
    seed 4): what ``simulate(paper)`` plans, planned once per test process."""
    from leadfollow.sim.planning import plan_scenario

    return plan_scenario(paper)
