"""From a scenario to the leader's path: builds the planner package's problem and config.

Examples
--------
>>> from sim.scenario import load_scenario
>>> cfg = planner_config(load_scenario("paper"), iterations=1000)
>>> cfg.algorithm, cfg.iterations, cfg.range
('rrtstar', 1000, 1.0)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from planner.ompl_backend import PlannerConfig, PlanningProblem, PlanResult, plan
from sim.scenario import Scenario

__all__ = ["plan_scenario", "planner_config", "planning_problem"]


def planning_problem(scenario: Scenario) -> PlanningProblem:
    """The scenario's workspace, leader start and goal."""
    return PlanningProblem(scenario.workspace, scenario.leader.start, scenario.leader.goal)


def planner_config(scenario: Scenario, **overrides: Any) -> PlannerConfig:
    """The scenario's ``[planner]`` section as a :class:`PlannerConfig`; ``None`` overrides are
    ignored so CLI options can be passed straight through."""
    p = scenario.planner
    cfg = PlannerConfig(
        algorithm=p.algorithm,
        range=p.range,
        iterations=p.iterations,
        time_limit=p.time_limit,
        seed=p.seed,
        goal_tolerance=p.goal_tolerance,
        simplify=p.simplify,
        neighbors=p.neighbors,
        rewire_factor=p.rewire_factor,
    )
    given = {k: v for k, v in overrides.items() if v is not None}
    return replace(cfg, **given) if given else cfg


def plan_scenario(scenario: Scenario, **overrides: Any) -> PlanResult:
    """Plan the leader's path for ``scenario`` (see :func:`planner.ompl_backend.plan`)."""
    return plan(planning_problem(scenario), planner_config(scenario, **overrides))
