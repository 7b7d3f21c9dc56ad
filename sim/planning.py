"""From a scenario to the leader's path: builds the planner package's problem and config.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> cfg = planner_config(load_scenario("paper"), iterations=1000)
>>> cfg.algorithm, cfg.iterations, cfg.range
('rrtstar', 1000, 1.0)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, PlanResult, plan
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.scenario import Scenario

__all__ = ["plan_scenario", "planner_config", "planning_problem", "planning_workspace"]


def planning_workspace(scenario: Scenario) -> Workspace:
    """The workspace the planner sees: every radius grown by ``planner.clearance``."""
    ws = scenario.workspace
    margin = scenario.planner.clearance
    if margin == 0 or ws.n_obstacles == 0:
        return ws
    return Workspace(ws.lower, ws.upper, centers=ws.centers, radii=ws.radii + margin)


def planning_problem(scenario: Scenario) -> PlanningProblem:
    """The leader's start and goal in :func:`planning_workspace`.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        When the start or goal lies within ``planner.clearance`` of an obstacle.
    """
    try:
        return PlanningProblem(
            planning_workspace(scenario), scenario.leader.start, scenario.leader.goal
        )
    except PlannerInputError as exc:
        raise ScenarioError(
            exc.field,
            exc.value,
            f"a point farther than planner.clearance = {scenario.planner.clearance:g} from "
            "every obstacle",
        ) from None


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
    """Plan the leader's path for ``scenario`` (see
    :func:`leadfollow.planner.ompl_backend.plan`)."""
    return plan(planning_problem(scenario), planner_config(scenario, **overrides))
