"""The pre- and post-run events a time-budget run sets on OMPL's ``Benchmark``.

Pre-run: replayable seeds
    OMPL draws every random stream from one global seed generator (see
    :mod:`leadfollow.planner.ompl_backend`). ``Benchmark`` draws from it between the planner's
    set-up and its solve (``SimpleSetup::print`` samples states) and calls ``planner.clear()``
    before every run, so reseeding alone does not reproduce a
    :func:`~leadfollow.planner.ompl_backend.plan`. The pre-run event restores the generator to
    where ``plan`` has it when ``solve`` starts: it reseeds and then, for planners whose set-up
    survives ``clear()`` (the RRT* family, FMT*), constructs and sets up a throw-away planner of
    the same class (consuming the seeds that ``plan``'s construction and set-up consume); for
    BIT*, whose ``clear()`` rebuilds its helpers and whose ``solve()`` re-runs ``setup()``, it
    calls ``clear()`` again after reseeding. With ``N`` the run's iteration count, ``plan`` with
    the same seed and ``N`` iterations then gives the same path, to the last bit.
Post-run: our path
    The iterations the planner made, and the length of *our* path: OMPL's solution joined to
    the exact goal by a checked segment
    (:func:`~leadfollow.planner.ompl_backend.join_to_goal`), as ``plan`` returns it.
    ``Benchmark`` hands the event a *copy* of the run properties (assigning to it is lost), so
    the results are kept on the :class:`RunEvents` object instead.

Neither event raises into OMPL's C++ loop: an exception is stored in :attr:`RunEvents.error`.

Examples
--------
>>> sorted(REBUILT_BY_CLEAR)
['BITstar']
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import (
    PlannerConfig,
    configure_planner,
    join_to_goal,
    path_states,
    planner_graph,
    polyline_length,
    resample,
    reseed,
)
from leadfollow.planner.registry import planner_info

__all__ = ["REBUILT_BY_CLEAR", "RunEvents"]

#: OMPL classes whose ``clear()`` rebuilds their helpers and whose ``solve()`` re-runs
#: ``setup()``; the pre-run event reseeds and clears them (the others: reseed and consume the
#: construction and set-up seeds with a throw-away planner).
REBUILT_BY_CLEAR = frozenset({"BITstar"})


class RunEvents:
    """The pre- and post-run events of one ``Benchmark`` run, and what they found.

    Parameters
    ----------
    workspace : Workspace
    goal : array_like, shape (d,)
        The exact goal our path is joined to.
    config : PlannerConfig
        The run's planner configuration (its seed, its algorithm).
    si : ompl.base.SpaceInformation
        The space the planner plans in.
    pdef : ompl.base.ProblemDefinition
        The benchmark's problem (given to the throw-away planner's set-up).

    Attributes
    ----------
    length : float or None
        Length of our path; None without an exact solution joined to the goal.
    iterations : int or None
        Iterations (samples for FMT*) the run made; None for planners that count none.
    error : str or None
        The first exception an event caught.
    seconds : float
        Time spent in the events.

    Usage: ``bench.setPreRunEvent(ev.pre_run)``, ``bench.setPostRunEvent(ev.post_run)``, and
    :meth:`release` after the benchmark.
    """

    def __init__(
        self, workspace: Workspace, goal: Any, config: PlannerConfig, si: Any, pdef: Any
    ) -> None:
        self.workspace = workspace
        self.goal = np.asarray(goal, dtype=float)
        self.config = config
        self.info = planner_info(config.algorithm)
        self.si = si
        self.pdef = pdef
        self.length: float | None = None
        self.iterations: int | None = None
        self.error: str | None = None
        self.seconds = 0.0
        self._held: list[Any] = []

    def pre_run(self, planner: Any) -> None:
        """Restore OMPL's seed generator to where ``plan`` has it when ``solve`` starts."""
        t0 = time.perf_counter()
        try:
            reseed(self.config.seed)
            if self.info.ompl_class in REBUILT_BY_CLEAR:
                planner.clear()
            else:
                dummy = configure_planner(self.si, self.config)
                dummy.setProblemDefinition(self.pdef)
                dummy.setup()
                self._held.append(dummy)
        except Exception as exc:  # never raise into OMPL's C++ loop
            self.error = self.error or f"pre-run event: {type(exc).__name__}: {exc}"
        self.seconds += time.perf_counter() - t0

    def post_run(self, planner: Any, run: Any) -> None:
        """Record the iterations and our path's length (``run``: OMPL's copy, unused)."""
        t0 = time.perf_counter()
        try:
            if hasattr(planner, "numIterations"):
                self.iterations = int(planner.numIterations())
            elif self.info.budget == "samples":
                self.iterations = self.config.iterations
            p = planner.getProblemDefinition()
            if p.hasExactSolution():
                ws = self.workspace
                pts = path_states(p.getSolutionPath(), ws.dim)
                # the approach to the goal optimised over the planner's graph, as plan() does
                graph = (
                    planner_graph(planner.getSpaceInformation(), planner, ws.dim)
                    if self.info.planner_data
                    else None
                )
                joined = join_to_goal(ws, pts, self.goal, graph)
                if joined is not None and ws.path_free(joined):
                    # plan() returns the path with waypoints at most `range` apart: the same
                    # polyline, summed over the same pieces, so a replay gives the same length
                    self.length = polyline_length(resample(joined, self.config.range))
        except Exception as exc:  # never raise into OMPL's C++ loop
            self.error = self.error or f"post-run event: {type(exc).__name__}: {exc}"
        self.seconds += time.perf_counter() - t0

    def release(self) -> None:
        """Clear the throw-away planners (they hold the space information)."""
        for dummy in self._held:
            dummy.clear()
        self._held.clear()
