"""The documented caps on a run's inputs: one place, read by the scenario validation
(:mod:`leadfollow.sim.scenario`), the size estimates (:mod:`leadfollow.sim.budget`) and the CLI.

Examples
--------
>>> MAX_FOLLOWERS, MAX_STEPS
(10000000, 100000000)
"""

from __future__ import annotations

__all__ = ["MAX_FOLLOWERS", "MAX_ITERATIONS", "MAX_STEPS", "MAX_SWEEP_RUNS", "MAX_TIME_LIMIT"]

#: Integration steps per run (``sim.duration / sim.dt``).
MAX_STEPS = 100_000_000
#: Followers per scenario.
MAX_FOLLOWERS = 10_000_000
#: Runs per sweep (product of the ``--set`` value counts times ``--seeds``).
MAX_SWEEP_RUNS = 1_000_000
#: Planner iterations per plan (``planner.iterations``, ``--iterations``).
MAX_ITERATIONS = 10_000_000
#: Planner wall-clock limit per plan, seconds (one day).
MAX_TIME_LIMIT = 86_400.0
