"""The work of a sweep, as tasks a process pool or a Dask worker runs: plan one leader path, run
one simulation and return its metric row (:data:`METRIC_COLUMNS`), import the stack.

Tasks take the base scenario as a plain dict plus dotted-key overrides (cheap to pickle) and
never raise for a failed run: the row's ``error`` column is ``"ExceptionType: message"``.
Planning is serialised inside a process by a lock, since OMPL's seed generator is process-wide
(a Dask worker may run several tasks in threads).

Examples
--------
>>> METRIC_COLUMNS[:3]
('seed', 'arrived', 'arrival_time')
>>> error_text(ValueError("bad\\nmore"))
'ValueError: bad'
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from leadfollow.sim.scenario import Scenario, scenario_from_dict, with_overrides

__all__ = ["METRIC_COLUMNS", "METRIC_TYPES", "error_text", "plan_task", "run_task", "warm"]

#: Columns after the swept keys, in this order.
METRIC_COLUMNS = (
    "seed",
    "arrived",
    "arrival_time",
    "min_agent_distance",
    "min_obstacle_clearance",
    "collisions",
    "k_over_k_star",
    "wall_seconds",
    "error",
)

#: Parquet column types of the metric columns.
METRIC_TYPES = {
    "seed": "int",
    "arrived": "bool",
    "arrival_time": "float",
    "min_agent_distance": "float",
    "min_obstacle_clearance": "float",
    "collisions": "int",
    "k_over_k_star": "float",
    "wall_seconds": "float",
    "error": "str",
}


_PLAN_LOCK = threading.Lock()


def _scenario_for(base: dict[str, Any], overrides: Mapping[str, Any]) -> Scenario:
    return with_overrides(scenario_from_dict(base, source="sweep"), overrides)


def plan_task(base: dict[str, Any], overrides: dict[str, Any]) -> Any:
    """Plan one leader path; returns the PlanResult, or None when planning failed (the runs
    then plan themselves and record the error)."""
    from leadfollow.planner.errors import PlanningError
    from leadfollow.sim.planning import plan_scenario

    sc = _scenario_for(base, overrides)
    with _PLAN_LOCK:
        try:
            return plan_scenario(sc)
        except PlanningError:
            return None


def error_text(exc: BaseException) -> str:
    """``"ExceptionType: first line of the message"``: a row's ``error`` cell."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def run_task(base: dict[str, Any], overrides: dict[str, Any], plan: Any) -> dict[str, Any]:
    """One simulation -> the metric columns (never raises for a failed run)."""
    from leadfollow.sim.simulate import check_gain, simulate

    t0 = time.perf_counter()
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS if c != "seed"}
    sc = None
    try:
        sc = _scenario_for(base, overrides)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            if plan is None:
                with _PLAN_LOCK:
                    from leadfollow.sim.planning import plan_scenario

                    plan = plan_scenario(sc)
            res = simulate(sc, plan=plan, allow_unstable_gain=True, record_every=10**9)
        s = res.summary.to_dict()
        for col in ("arrived", "arrival_time", "min_agent_distance", "min_obstacle_clearance"):
            row[col] = s[col]
        row["collisions"] = int(s["collisions"])
        bound = s["k_star_all_graphs"]
        row["k_over_k_star"] = s["k"] / bound if bound else None
        row["wall_seconds"] = s["wall_seconds"]
    except Exception as exc:
        row["arrived"] = False
        row["error"] = error_text(exc)
        row["wall_seconds"] = time.perf_counter() - t0
        if sc is not None:
            with contextlib.suppress(Exception), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gain = check_gain(sc)
                bound = gain.k_star_all_graphs  # as for the rows that ran (above)
                if math.isfinite(bound) and bound > 0:
                    row["k_over_k_star"] = gain.k / bound
    return row


def warm() -> int:
    """Import the simulation stack in a worker (the pool's start-up, timed separately)."""
    import leadfollow.consensus.switching
    import leadfollow.sim.simulate  # noqa: F401
    import ompl.geometric  # noqa: F401

    return os.getpid()
