"""One benchmark run in the worker process, in either mode; returns plain Python data only.

time budget (:func:`benchmark_run`)
    One ``ompl.tools.Benchmark`` experiment on a ``SimpleSetup`` built on our
    ``SpaceInformation`` (our validity checker and exact motion validator, see
    :func:`leadfollow.planner.ompl_backend.build_space_information`) with the planner from the
    registry (:func:`leadfollow.planner.ompl_backend.configure_planner`) and the events of
    :mod:`leadfollow.planner.benchmark.hooks`. OMPL runs the planner, times it, collects its run
    properties (time, memory, status, solution length/clearance/smoothness, graph size, planner
    data such as iterations) and, every ``progress_interval`` seconds, its progress properties
    (``best cost`` over time for the asymptotically optimal planners). OMPL checks the time
    limit every 0.1 s in a separate thread, so runs last up to 0.1 s longer than the limit; the
    ``time`` property is the actual solve time.
iteration budget (:func:`iteration_run`)
    :func:`leadfollow.planner.ompl_backend.plan` at the budget (OMPL's Benchmark knows only
    time limits); the run properties are written in the log's format.

The record (a dict)
    ``properties`` (``"name TYPE" -> text``), ``length`` (our path, or None), ``iterations``,
    ``seconds`` (the planner's solve time), ``tree_size``; time mode adds ``ompl_name``,
    ``common`` (the configuration's common properties), ``progress_names``, ``progress`` and
    ``wall_parts`` (``benchmark``: the ``Benchmark.benchmark`` call; ``events``: our events in
    it); with ``context=True`` also ``context`` (host, CPU, set-up text, OMPL version, status
    names) for the log's header.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem
>>> from leadfollow.planner.benchmark.job import BenchmarkJob
>>> problem = PlanningProblem(Workspace((0, 0), (10, 10), [(5, 5)], [2]), (1, 1), (9, 9))
>>> job = BenchmarkJob(0, "rrtstar", 0, 3, PlannerConfig(iterations=500, seed=3), 0.0, 500)
>>> rec = iteration_run(problem, job)
>>> rec["iterations"], rec["properties"]["solved BOOLEAN"], rec["length"] > 11.3
(500, '1', True)
"""

from __future__ import annotations

import time
from typing import Any

from leadfollow.planner.benchmark.hooks import RunEvents
from leadfollow.planner.benchmark.job import BenchmarkJob, WorkerOptions
from leadfollow.planner.benchmark.log import (
    EXACT_SOLUTION,
    TIMEOUT,
    ompl_version,
    status_names,
)
from leadfollow.planner.errors import PlanningError
from leadfollow.planner.ompl_backend import (
    PlanningProblem,
    build_space_information,
    configure_planner,
    plan,
    reseed,
)

__all__ = ["benchmark_run", "iteration_run"]


def benchmark_run(
    problem: PlanningProblem, job: BenchmarkJob, options: WorkerOptions, *, context: bool = False
) -> dict[str, Any]:
    """One time-budget run through ``ompl.tools.Benchmark`` (see the module docstring).

    Raises
    ------
    PlanningError
        An event failed (the message names it).
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import tools as ot

    ws = problem.workspace
    cfg = job.config
    space, si, keep = build_space_information(ws)
    ss = og.SimpleSetup(si)
    start, goal = space.allocState(), space.allocState()
    for i in range(ws.dim):
        start[i] = problem.start[i]
        goal[i] = problem.goal[i]
    ss.setStartAndGoalStates(start, goal, cfg.goal_tolerance)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    pdef = ss.getProblemDefinition()
    reseed(cfg.seed)  # the planner's own RNG is seeded at construction, as in plan()
    planner = configure_planner(si, cfg)
    ss.setPlanner(planner)  # else SimpleSetup.setup() allocates a default planner
    bench = ot.Benchmark(ss, options.experiment)
    bench.addPlanner(planner)
    events = RunEvents(ws, problem.goal, cfg, si, pdef)
    bench.setPreRunEvent(events.pre_run)
    bench.setPostRunEvent(events.post_run)
    req = ot.Request(
        job.time_limit, options.max_memory, 1, options.progress_interval, False, False, False
    )
    try:
        t_bench = time.perf_counter()
        bench.benchmark(req)
        t_bench = time.perf_counter() - t_bench
        out = _recorded(bench, events, t_bench, context)
        if events.error:
            raise PlanningError(events.error)
        return out
    finally:
        events.release()
        planner.clear()
        bench.clearPlanners()
        del keep


def _recorded(bench: Any, events: RunEvents, t_bench: float, context: bool) -> dict[str, Any]:
    """The run's record from the Benchmark's experiment data (and the machine's context)."""
    exp = bench.getRecordedExperimentData()
    pexp = exp.planners[0]
    props = pexp.runs[0].to_dict()
    names = tuple(sorted(pexp.progressPropertyNames))
    samples = (
        [tuple(s.get(n, "") for n in names) for s in pexp.runsProgressData[0]]
        if len(pexp.runsProgressData)
        else []
    )
    out: dict[str, Any] = {
        "ompl_name": pexp.name,
        "common": pexp.common.to_dict(),
        "properties": props,
        "progress_names": names if samples or len(pexp.runsProgressData) else (),
        "progress": samples,
        "length": events.length,
        "iterations": events.iterations,
        "seconds": float(props.get("time REAL", "nan")),
        "tree_size": int(props.get("graph states INTEGER", "0") or 0),
        "wall_parts": {"benchmark": t_bench, "events": events.seconds},
    }
    if context:
        out["context"] = {
            "host": exp.host,
            "cpu": exp.cpuInfo,
            "setup": exp.setupInfo,
            "ompl_version": ompl_version(),
            "status_names": status_names(),
        }
    return out


def iteration_run(
    problem: PlanningProblem, job: BenchmarkJob, *, context: bool = False
) -> dict[str, Any]:
    """One run of :func:`leadfollow.planner.ompl_backend.plan` at the job's iteration budget.

    A run without a path records ``plan``'s wall time (it raises before reporting its solve
    time) and the whole budget as its iterations.
    """
    t0 = time.perf_counter()
    try:
        res = plan(problem, job.config)
    except PlanningError:
        seconds = time.perf_counter() - t0
        out: dict[str, Any] = {
            "properties": {
                "time REAL": repr(seconds),
                "solved BOOLEAN": "0",
                "status ENUM": str(TIMEOUT),
            },
            "length": None,
            "iterations": job.budget,
            "seconds": seconds,
            "tree_size": None,
        }
    else:
        props = {
            "time REAL": repr(float(res.seconds)),
            "solved BOOLEAN": "1",
            "status ENUM": str(EXACT_SOLUTION),
            "path clearance REAL": repr(float(res.clearance)),
            "path segments INTEGER": str(len(res.waypoints) - 1),
        }
        if res.n_vertices is not None:
            props["graph states INTEGER"] = str(int(res.n_vertices))
        out = {
            "properties": props,
            "length": float(res.length),
            "iterations": int(res.iterations),
            "seconds": float(res.seconds),
            "tree_size": res.n_vertices,
        }
    if context:
        out["context"] = {"ompl_version": ompl_version(), "status_names": status_names()}
    return out
