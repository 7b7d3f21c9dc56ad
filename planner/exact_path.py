"""The ``exact`` planner: the tangent-graph optimum among disks (2-D) as the leader's path.

:func:`leadfollow.planner.optimal.shortest_path` gives the exact shortest path among circles,
made of tangent segments and arcs; its polyline samples the arcs *on* the circles, so its
chords cut slightly into them. :func:`plan_exact` turns the optimum into a path the leader can
drive and that is collision-free under the exact test:

* the optimum is computed around the radii grown by a tiny margin ``eta`` (``1e-6`` of the box
  diagonal, at most a quarter of the start's and goal's clearance), so it keeps ``eta`` off
  every real obstacle;
* each arc (consecutive polyline points on the same grown circle) is replaced by its
  *circumscribed* polyline: pieces of angle ``delta`` whose segments are tangent to the grown
  circle, so they stay outside it. ``delta`` makes every piece at most ``step`` long and the
  length at most ``ARC_RTOL`` above the arc (``tan(x)/x - 1 <= ARC_RTOL``, ``x = delta/2``);
* straight segments are split at most ``step`` apart (``planner.range``).

The result is checked with :meth:`~leadfollow.planner.geometry.Workspace.path_free`; it is
within ``ARC_RTOL`` (plus the ``eta`` growth) of the optimum. Three dimensions have no finite
tangent graph (see :mod:`leadfollow.planner.optimal`), so ``exact`` is refused there.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> from leadfollow.planner.ompl_backend import PlanningProblem
>>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1])
>>> res = plan_exact(PlanningProblem(ws, (1, 5), (9, 5)), step=1.0)
>>> res.planner, ws.path_free(res.waypoints), 0 <= res.gap < 1e-4
('exact', True, True)
>>> round(res.optimal_length, 6)
8.251327
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import PlanningProblem, PlanResult, polyline_length, resample
from leadfollow.planner.optimal import optimality_gap, shortest_path
from numpy.typing import NDArray

__all__ = ["ARC_RTOL", "EXACT_PLANNER", "MAX_WAYPOINTS", "check_waypoint_count", "plan_exact"]

#: The planner name of ``planner.algorithm``.
EXACT_PLANNER = "exact"
#: Largest relative excess of a circumscribed arc polyline over its arc.
ARC_RTOL = 1e-4
#: Most waypoints the exact path may be sampled into (``length / planner.range``): 16 MB of
#: waypoints in 2-D; a smaller range would fill memory (a range of 1e-6 along a 1 000-long path
#: is 10^9 waypoints).
MAX_WAYPOINTS = 1_000_000


def check_waypoint_count(length: float, step: float) -> None:
    """Refuse a ``step`` that samples a path of ``length`` into more than :data:`MAX_WAYPOINTS`.

    Examples
    --------
    >>> check_waypoint_count(72.0, 1.0)
    >>> try:
    ...     check_waypoint_count(1000.0, 1e-6)
    ... except ValueError as exc:
    ...     print(exc.field, exc.value)
    planner.range 1e-06
    """
    if math.isfinite(length) and length / step > MAX_WAYPOINTS:
        raise PlannerInputError(
            "planner.range",
            step,
            f"a step of at least {length / MAX_WAYPOINTS:.3g} (the exact path of length "
            f"{length:.4g} sampled into at most {MAX_WAYPOINTS} waypoints)",
        )


#: Growth of the radii, relative to the box diagonal.
_ETA_RTOL = 1e-6


def _on_circle(p: NDArray[np.float64], centers, radii) -> NDArray[np.bool_]:
    return np.abs(np.linalg.norm(p[None, :] - centers, axis=1) - radii) <= 1e-7 * radii


def _circumscribed(c, r: float, p, q, max_angle: float) -> NDArray[np.float64]:
    """Points strictly between ``p`` and ``q`` (on the circle ``c, r``) of the polyline whose
    segments are tangent to the circle along the shorter arc from ``p`` to ``q``."""
    a0 = math.atan2(p[1] - c[1], p[0] - c[0])
    a1 = math.atan2(q[1] - c[1], q[0] - c[0])
    sweep = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
    n = max(1, math.ceil(abs(sweep) / max_angle))
    delta = sweep / n
    ang = a0 + (np.arange(n) + 0.5) * delta
    rad = r / math.cos(delta / 2)
    return c[None, :] + rad * np.column_stack([np.cos(ang), np.sin(ang)])


def _sampled(opt_pts, centers, radii, step: float, max_acc: float) -> NDArray[np.float64]:
    out = [opt_pts[0][None, :]]
    for p, q in itertools.pairwise(opt_pts):
        both = np.flatnonzero(_on_circle(p, centers, radii) & _on_circle(q, centers, radii))
        if len(both):
            i = int(both[0])
            r = float(radii[i])
            max_angle = min(max_acc, 2 * math.atan(step / (2 * r)))
            out.append(_circumscribed(centers[i], r, p, q, max_angle))
            out.append(q[None, :])
        else:
            out.append(resample(np.vstack([p, q]), step)[1:])
    return np.vstack(out)


def _check_exact(ws: Workspace, step: float) -> None:
    if ws.dim != 2:
        raise PlannerInputError(
            "planner.algorithm",
            EXACT_PLANNER,
            "an OMPL planner in 3-D ('exact' is the 2-D tangent-graph optimum among disks)",
        )
    if not (math.isfinite(step) and step > 0):
        raise PlannerInputError("planner.range", step, "a positive number")


def _free_sampling(
    ws: Workspace, start: NDArray[np.float64], goal: NDArray[np.float64], step: float
) -> NDArray[np.float64]:
    """The optimum around radii grown by ``eta`` (a hair), sampled at ``step`` with arcs
    circumscribed (outside their circles), finer until the polyline is free."""
    diag = float(np.linalg.norm(np.subtract(ws.upper, ws.lower)))
    eta = min(_ETA_RTOL * diag, 0.25 * float(ws.clearance([start, goal]).min()))
    grown = Workspace(ws.lower, ws.upper, centers=ws.centers, radii=ws.radii + eta)
    try:
        g_opt = shortest_path(grown, start, goal)
    except PlanningError:
        raise PlanningError(
            "exact: the optimum passes a gap narrower than "
            f"{2 * eta:.2g}; use an OMPL planner for this map"
        ) from None
    max_acc = 2 * math.sqrt(3 * ARC_RTOL)  # tan(x)/x - 1 ~ x^2/3 <= ARC_RTOL
    for _ in range(6):
        way = _sampled(g_opt.waypoints, grown.centers, grown.radii, step, max_acc)
        if ws.path_free(way):
            return way
        max_acc /= 2  # a pushed-out vertex met a wall or a neighbour: sample finer
    raise PlanningError("exact: no free sampling of the optimum was found")


def plan_exact(problem: PlanningProblem, *, step: float, seed: int = 0) -> PlanResult:
    """The exact optimum of a 2-D disk workspace as a free polyline (module docstring).

    Parameters
    ----------
    problem : PlanningProblem
        A 2-D problem (the workspace the leader plans in, e.g. with grown radii).
    step : float
        Largest distance between consecutive waypoints (``planner.range``).
    seed : int
        Reported only (the planner is deterministic).

    Returns
    -------
    PlanResult
        ``planner = "exact"``, ``iterations = 0``, no tree; ``optimal_length`` is the exact
        optimum and ``gap`` (below ``ARC_RTOL`` + the ``eta`` growth) the sampling's excess.

    Raises
    ------
    PlannerInputError
        A 3-D workspace, or a step that is not positive.
    PlanningError
        The goal is not reachable.
    """
    ws = problem.workspace
    _check_exact(ws, step)
    t0 = time.perf_counter()
    start = np.asarray(problem.start, dtype=float)
    goal = np.asarray(problem.goal, dtype=float)
    opt = problem.shortest or shortest_path(ws, start, goal)
    check_waypoint_count(opt.length, step)
    if ws.n_obstacles == 0 or opt.length <= 0 or ws.segment_free(start, goal):
        way = resample(np.vstack([start, goal]), step)
    else:
        way = _free_sampling(ws, start, goal, step)
    seconds = time.perf_counter() - t0
    length = polyline_length(way)
    return PlanResult(
        planner=EXACT_PLANNER,
        seed=seed,
        iterations=0,
        seconds=seconds,
        waypoints=way,
        length=length,
        raw_length=length,
        simplified=False,
        n_vertices=None,
        tree=np.zeros((0, 2, 2)),
        clearance=float(ws.path_clearance(way).min()) if ws.n_obstacles else math.inf,
        optimal_length=opt.length,
        gap=optimality_gap(length, opt.length) if opt.length > 0 else None,
        optimal_exact=True,
        optimal_path=opt.waypoints,
    )
