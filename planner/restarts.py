"""Restarts: R independently seeded runs of one OMPL planner, hybridized, then simplified.

A single RRT* run stays in whatever homotopy class it happened to find, and simplification
cannot change the class. ``R`` runs with independent seeds find several classes; their paths
are combined by :func:`leadfollow.planner.hybridization.hybridize` (OMPL's
``PathHybridization``, rebuilt: the union graph with exactly checked connections, and its
shortest path), which can splice pieces of different classes. With ``simplify`` the hybrid is
then simplified by OMPL's ``PathSimplifier``
(:func:`~leadfollow.planner.ompl_backend.simplify_path`) and re-validated exactly.

Seeds
    Restart 0 runs with ``config.seed`` itself, so it is the plain single run; restart
    ``r >= 1`` with :func:`restart_seeds`, a hash of ``(seed, r)``
    (``numpy.random.SeedSequence``). The same seed gives the same sub-seeds and so the same path,
    and the sub-seeds of ``R`` restarts are the first ``R`` of any larger ``R``.

Budget
    The iteration budget is per restart (``R x iterations`` in all); a time limit is shared,
    each restart getting ``time_limit / R``.

Per restart, with ``simplify`` each run's own path is simplified before the hybridization (a
taut path of each class, so the connections join the classes where they touch); without it the
raw paths are hybridized and the hybrid is returned as it is.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, plan
>>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[2])
>>> problem = PlanningProblem(ws, (1, 1), (9, 9))
>>> res = plan_restarts(problem, PlannerConfig(iterations=400, seed=3), restarts=3)
>>> [r.seed for r in res.restarts] == list(restart_seeds(3, 3))
True
>>> res.length <= min(r.length for r in res.restarts) and ws.path_free(res.waypoints)
True
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.hybridization import HybridPath, hybridize
from leadfollow.planner.ompl_backend import (
    PlannerConfig,
    PlanningProblem,
    PlanResult,
    optimum,
    plan,
    polyline_length,
    resample,
    simplify_path,
)
from numpy.typing import NDArray

__all__ = ["MAX_RESTARTS", "connect_radius", "plan_restarts", "restart_seeds"]

#: Most restarts one plan may ask for (each is a full planner run).
MAX_RESTARTS = 256

#: Sub-seeds stay below 2**31 - 1, inside every range OMPL's seeding takes.
_SEED_SPAN = 2**31 - 2


def restart_seeds(seed: int, restarts: int) -> tuple[int, ...]:
    """The seed of each restart: ``seed`` first, then a hash of ``(seed, r)``.

    Examples
    --------
    >>> restart_seeds(4, 3)[0], len(set(restart_seeds(4, 8)))
    (4, 8)
    >>> restart_seeds(4, 5)[:3] == restart_seeds(4, 3)
    True
    """
    _check_restarts(restarts)
    subs = [
        int(np.random.SeedSequence([int(seed), r]).generate_state(1)[0]) % _SEED_SPAN + 1
        for r in range(1, restarts)
    ]
    return (int(seed), *subs)


def _check_restarts(restarts: object) -> None:
    if (
        isinstance(restarts, bool)
        or not isinstance(restarts, int | np.integer)
        or not 1 <= restarts <= MAX_RESTARTS
    ):
        raise PlannerInputError("planner.restarts", restarts, f"an integer in 1..{MAX_RESTARTS}")


def connect_radius(config: PlannerConfig) -> float:
    """Candidate connection radius of the hybridization: three steering steps."""
    return 3.0 * config.range


def plan_restarts(problem: PlanningProblem, config: PlannerConfig, restarts: int) -> PlanResult:
    """Plan ``restarts`` times with sub-seeds, hybridize the paths, simplify the hybrid.

    Parameters
    ----------
    problem : PlanningProblem
    config : PlannerConfig
        One run's settings; ``config.seed`` seeds the sub-seeds, ``config.iterations`` is per
        restart and ``config.time_limit`` is shared.
    restarts : int
        ``R >= 1``; ``1`` is exactly :func:`~leadfollow.planner.ompl_backend.plan`.

    Returns
    -------
    PlanResult
        The hybrid: ``restarts`` holds each solved restart's own result, ``failed_seeds`` the
        seeds of those that found no path, ``hybrid_length`` the hybrid's length before
        simplification; ``iterations`` and ``seconds`` are totals over the solved restarts.

    Raises
    ------
    PlannerInputError
        ``restarts`` is not an integer >= 1.
    PlanningError
        No restart found a path (the first restart's message).
    """
    _check_restarts(restarts)
    if restarts == 1:
        return plan(problem, config)
    runs, failed = _run_restarts(problem, config, restarts)
    ws = problem.workspace
    hybrid = hybridize(ws, [r.waypoints for r in runs], radius=connect_radius(config))
    waypoints, simplified = _simplified(problem, config, hybrid, runs)
    length = polyline_length(waypoints)
    opt = optimum(problem, length)
    trees = [r.tree for r in runs if len(r.tree)]
    sizes = [r.n_vertices for r in runs]
    return PlanResult(
        planner=config.algorithm,
        seed=config.seed,
        iterations=sum(r.iterations for r in runs),
        seconds=sum(r.seconds for r in runs),
        waypoints=waypoints,
        length=length,
        raw_length=hybrid.length,
        simplified=simplified,
        n_vertices=None if None in sizes else sum(s for s in sizes if s is not None),
        tree=np.concatenate(trees) if trees else runs[0].tree,
        clearance=float(ws.path_clearance(waypoints).min()) if ws.n_obstacles else np.inf,
        optimal_length=opt.length,
        gap=opt.gap,
        optimal_exact=opt.exact,
        optimum_note=opt.note,
        optimal_path=opt.path,
        restarts=tuple(runs),
        hybrid_length=hybrid.length,
        failed_seeds=tuple(failed),
    )


def _simplified(
    problem: PlanningProblem,
    config: PlannerConfig,
    hybrid: HybridPath,
    runs: list[PlanResult],
) -> tuple[NDArray[np.float64], bool]:
    """The hybrid, simplified when ``config.simplify`` and shorter, resampled at
    ``config.range``; and whether any simplification was kept (here or in a restart)."""
    ws = problem.workspace
    waypoints, simplified = hybrid.waypoints, False
    if config.simplify:
        cand = simplify_path(ws, waypoints, seed=config.seed, full=False)
        if polyline_length(cand) < hybrid.length:
            waypoints, simplified = cand, True
        simplified = simplified or any(r.simplified for r in runs)
    waypoints = resample(waypoints, config.range)
    if not ws.path_free(waypoints):  # every step was checked exactly: unreachable
        raise PlanningError("the hybridized path hits an obstacle")
    return waypoints, simplified


def _run_restarts(
    problem: PlanningProblem, config: PlannerConfig, restarts: int
) -> tuple[list[PlanResult], list[int]]:
    """One plan per sub-seed (the time limit shared): the solved ones and the failed seeds.

    Raises the first restart's :class:`PlanningError` when none found a path.
    """
    share = config.time_limit / restarts if config.time_limit else 0.0
    runs: list[PlanResult] = []
    first_error: PlanningError | None = None
    failed: list[int] = []
    for s in restart_seeds(config.seed, restarts):
        try:
            runs.append(plan(problem, replace(config, seed=s, time_limit=share)))
        except PlanningError as exc:
            first_error = first_error or exc
            failed.append(s)
    if not runs:
        assert first_error is not None
        raise first_error
    return runs, failed
