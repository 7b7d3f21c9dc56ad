"""Scenarios shared by several test modules."""

from __future__ import annotations

import numpy as np
from leadfollow.sim.scenario import Scenario, load_scenario, scenario_from_dict


def contracting(k: float, duration: float) -> Scenario:
    """12 followers on a circle of radius 5.9 around the leader: all pinned, 4 neighbours each
    (lambda_max 7); they contract into a cluster whose graph is complete (lambda_max 13), so
    the graph gets denser during the run."""
    d = load_scenario("paper").to_dict()
    n = 12
    ang = 2 * np.pi * np.arange(n) / n
    c = np.array([25.0, 8.0])
    d["leader"]["start"] = c.tolist()
    d["followers"] = {
        "count": n,
        "seed": 0,
        "positions": (c + 5.9 * np.c_[np.cos(ang), np.sin(ang)]).tolist(),
    }
    d["control"]["k"] = k
    d["sim"]["duration"] = duration
    d["planner"]["iterations"] = 1500
    return scenario_from_dict(d)
