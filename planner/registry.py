"""The OMPL geometric planners leadfollow knows, by name.

The registry maps a short name (``rrtstar``) to the OMPL class, how an iteration budget is
enforced for it, and whether it is asymptotically optimal. It imports OMPL only when a planner
is built, so listing names is cheap.

How an iteration budget ``n`` is enforced (``budget`` field):

``iterations``
    the planner counts its own iterations (RRT*, Informed RRT*, SORRT*, BIT*): it runs exactly
    ``n`` of them.
``milestones``
    PRM*: stops when the roadmap has ``n`` milestones.
``samples``
    FMT*: draws exactly ``n`` samples (``setNumSamples``), then searches.
``checks``
    RRT and RRT-Connect check their termination condition once per iteration; ``n`` checks are
    ``n`` iterations.

Examples
--------
>>> "rrtstar" in planner_names()
True
>>> planner_info("bitstar").asymptotically_optimal
True
>>> planner_info("astar")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
leadfollow.planner.errors.PlannerInputError: planner: got 'astar'; expected one of bitstar, fmt, ...
"""

from __future__ import annotations

from dataclasses import dataclass

from leadfollow.planner.errors import PlannerInputError

__all__ = ["PLANNERS", "PlannerInfo", "planner_info", "planner_names"]


@dataclass(frozen=True)
class PlannerInfo:
    """One registry entry.

    Attributes
    ----------
    name : str
        Short name used on the command line and in scenarios.
    ompl_class : str
        Class name in ``ompl.geometric``.
    budget : str
        How an iteration budget is enforced: ``iterations``, ``milestones``, ``samples`` or
        ``checks`` (see the module docstring).
    asymptotically_optimal : bool
        Whether the planner converges to the optimum (and keeps improving until its budget ends).
    uses_range : bool
        Whether ``planner.range`` (the paper's epsilon) applies.
    description : str
    planner_data : bool
        Whether ``getPlannerData`` is safe to call. BIT*'s keeps its samples in a
        function-``static`` set (``ImplicitGraph::getGraphAsPlannerData``); they hold the
        SpaceInformation and so our Python checkers alive until exit, where nanobind reports
        them as leaked. So BIT*'s tree is not read (``n_vertices`` is None).
    """

    name: str
    ompl_class: str
    budget: str
    asymptotically_optimal: bool
    uses_range: bool
    description: str
    planner_data: bool = True


PLANNERS: dict[str, PlannerInfo] = {
    p.name: p
    for p in (
        PlannerInfo("rrt", "RRT", "checks", False, True, "RRT (LaValle): first solution"),
        PlannerInfo(
            "rrtconnect",
            "RRTConnect",
            "checks",
            False,
            True,
            "bidirectional RRT: fast first solution",
        ),
        PlannerInfo(
            "rrtstar",
            "RRTstar",
            "iterations",
            True,
            True,
            "RRT* (Karaman & Frazzoli), the paper's planner",
        ),
        PlannerInfo(
            "informed_rrtstar",
            "InformedRRTstar",
            "iterations",
            True,
            True,
            "RRT* sampling the informed ellipse once a solution exists",
        ),
        PlannerInfo("sorrtstar", "SORRTstar", "iterations", True, True, "sorted informed RRT*"),
        PlannerInfo(
            "bitstar",
            "BITstar",
            "iterations",
            True,
            False,
            "batch informed trees",
            planner_data=False,
        ),
        PlannerInfo("prmstar", "PRMstar", "milestones", True, False, "asymptotically optimal PRM"),
        PlannerInfo("fmt", "FMT", "samples", True, False, "fast marching tree"),
    )
}


def planner_names() -> tuple[str, ...]:
    """All registered planner names, sorted."""
    return tuple(sorted(PLANNERS))


def planner_info(name: str) -> PlannerInfo:
    """The registry entry for ``name``.

    Raises
    ------
    PlannerInputError
        For an unknown name; the message lists the known ones.
    """
    if name not in PLANNERS:
        raise PlannerInputError("planner", name, "one of " + ", ".join(planner_names()))
    return PLANNERS[name]
