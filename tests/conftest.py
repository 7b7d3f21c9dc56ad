"""Test configuration: headless Matplotlib, hypothesis profile, shared fixtures."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "leadfollow",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.load_profile("leadfollow")


@pytest.fixture(scope="session")
def paper():
    """The built-in paper scenario."""
    from leadfollow.sim.scenario import load_scenario

    return load_scenario("paper")
