"""From a scenario to the leader's path: builds the planner package's problem and config.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> cfg = planner_config(load_scenario("paper"), iterations=1000)
>>> cfg.algorithm, cfg.iterations, cfg.range
('rrtstar', 1000, 1.0)
>>> plan_scenario(load_scenario("paper"), iterations=1500, restarts=2).restarts[1].seed
423447359
"""

from __future__ import annotations

from typing import Any

from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.exact_path import EXACT_PLANNER, plan_exact
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, PlanResult
from leadfollow.planner.restarts import plan_restarts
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
    """The scenario's ``[planner]`` section as one OMPL run's :class:`PlannerConfig`; ``None``
    overrides are ignored so CLI options can be passed straight through.

    ``planner.restarts`` is not part of it (see :func:`plan_scenario`).

    Raises
    ------
    PlannerInputError
        When the algorithm is ``exact``, which has no OMPL configuration.
    """
    p = scenario.planner
    values: dict[str, Any] = {
        "algorithm": p.algorithm,
        "range": p.range,
        "iterations": p.iterations,
        "time_limit": p.time_limit,
        "seed": p.seed,
        "goal_tolerance": p.goal_tolerance,
        "simplify": p.simplify,
        "neighbors": p.neighbors,
        "rewire_factor": p.rewire_factor,
    }
    values.update({k: v for k, v in overrides.items() if v is not None})
    if values["algorithm"] == EXACT_PLANNER:
        raise PlannerInputError(
            "planner.algorithm", EXACT_PLANNER, "an OMPL planner ('exact' is not run by OMPL)"
        )
    return PlannerConfig(**values)


def plan_scenario(
    scenario: Scenario, *, problem: PlanningProblem | None = None, **overrides: Any
) -> PlanResult:
    """Plan the leader's path for ``scenario``.

    ``planner.algorithm = "exact"`` gives the tangent-graph optimum
    (:func:`leadfollow.planner.exact_path.plan_exact`, waypoints at ``planner.range``); any
    other algorithm runs ``planner.restarts`` seeded OMPL runs, hybridized
    (:func:`leadfollow.planner.restarts.plan_restarts`; one restart is exactly
    :func:`leadfollow.planner.ompl_backend.plan`). ``overrides`` are
    :class:`PlannerConfig` fields, plus ``restarts``; ``None`` values are ignored. ``problem``:
    the scenario's planning problem when the caller has it already (the admission's, with its
    exact shortest path; :func:`planning_problem` otherwise).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> res = plan_scenario(load_scenario("paper"), algorithm="exact")
    >>> res.planner, res.gap < 1e-4
    ('exact', True)
    """
    given = {k: v for k, v in overrides.items() if v is not None}
    restarts = given.pop("restarts", scenario.planner.restarts)
    algorithm = given.get("algorithm", scenario.planner.algorithm)
    if problem is None:
        problem = planning_problem(scenario)
    if algorithm == EXACT_PLANNER:
        if problem.workspace.dim != 2:
            raise ScenarioError(
                "planner.algorithm",
                EXACT_PLANNER,
                "an OMPL planner in 3-D ('exact' is the 2-D tangent-graph optimum among disks)",
            )
        return plan_exact(
            problem,
            step=given.get("range", scenario.planner.range),
            seed=given.get("seed", scenario.planner.seed),
        )
    return plan_restarts(problem, planner_config(scenario, **given), restarts)
