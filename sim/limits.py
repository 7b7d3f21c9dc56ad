"""The documented caps on a run's inputs: one place, read by the scenario validation
(:mod:`leadfollow.sim.scenario`), the size estimates (:mod:`leadfollow.sim.budget`) and the CLI.

Examples
--------
>>> MAX_FOLLOWERS, MAX_STEPS
(10000000, 100000000)
>>> MAX_CONTROLLER_ORDER, MAX_OBSTACLES
(10, 1000)
"""

from __future__ import annotations

__all__ = [
    "MAX_COEFFICIENT",
    "MAX_CONTROLLER_ORDER",
    "MAX_FOLLOWERS",
    "MAX_GAIN",
    "MAX_ITERATIONS",
    "MAX_LENGTH",
    "MAX_OBSTACLES",
    "MAX_RELAY_PERIOD",
    "MAX_REWIRE_FACTOR",
    "MAX_STEPS",
    "MAX_SWEEP_RUNS",
    "MAX_TIME_LIMIT",
]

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
#: Order of C(s): at most this many poles (``control.controller.den`` has at most 11
#: coefficients). The exact SNI test and the gain margin work on polynomials of degree up to
#: ``4 n``; an order-100 controller kept ``scenario check`` busy for minutes.
MAX_CONTROLLER_ORDER = 10
#: Largest magnitude of a coefficient of C(s), and 1 / it the smallest nonzero one: the gain
#: margin of ``1 / (1e308 (s^2 + s + 1))`` is infinite in floating point.
MAX_COEFFICIENT = 1e100
#: Obstacles per scenario (``workspace.obstacles``): the exact tangent graph of ``scenario
#: check`` and the planner's validity checks grow with the square of the count.
MAX_OBSTACLES = 1000
#: Largest magnitude of a coordinate, radius or distance (bounds, positions, offsets, rho,
#: d_b, d_c, spacing, tolerances, ...): squares and sums of them stay far inside the float range.
MAX_LENGTH = 1e9
#: Largest gain (``control.k``, ``control.mu_b``, ``control.mu_c``, ``leader.gain``).
MAX_GAIN = 1e12
#: Largest ``planner.rewire_factor`` (OMPL's k-nearest count and rewiring radius scale with it).
MAX_REWIRE_FACTOR = 100.0
#: Largest ``control.relay_period`` (steps between two relay rounds).
MAX_RELAY_PERIOD = 1_000_000
