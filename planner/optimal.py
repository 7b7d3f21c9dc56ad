"""Exact shortest collision-free path among circular obstacles in a 2-D box.

This is the reference used to report the optimality gap of RRT* leader paths. In two
dimensions the shortest path from ``start`` to ``goal`` in a box with disc obstacles is made of
straight segments tangent to the discs, joined by arcs of the disc boundaries, so it is found
exactly by a shortest-path search on the *tangent (visibility) graph*:

* nodes are the start, the goal and tangent points on the circles;
* segment edges are the two tangents from the start and from the goal to every circle, the up
  to four bitangents (two outer, two inner) of every pair of circles, and the direct
  start-goal segment (tested with :meth:`Workspace.segment_free`). A tangent segment meets its
  own circle(s) only at its end points, so it is tested exactly (closed-form point-segment
  distance, no sampling) against the *other* obstacles only. Its tangent points must lie in
  the box (the box is convex, so the whole segment does);
* arc edges join angularly consecutive tangent points on each circle, weighted ``r * dθ``.
  An arc is kept only if it stays in the box (tested exactly from its end points and the
  axis-extreme angles it sweeps) and does not pass inside another obstacle (tested exactly
  against the angular interval of the circle covered by every overlapping obstacle). Both ways
  round a circle are in the graph, so the search itself picks the shorter admissible one.

The search is Dijkstra's algorithm on this graph (:func:`scipy.sparse.csgraph.dijkstra`). The
box needs no nodes of its own: box corners are convex corners of the free space and the points
where a circle crosses a wall are concave ones, and a shortest path bends at neither.

Scaling (many circles). Nothing is quadratic in memory, and the graph is pruned without
changing its optimum:

* nested discs and overlapping pairs (for the arc intervals) are found with a KD-tree;
* segments are tested against the obstacles near them only: an
  :class:`~leadfollow.planner.geometry.ObstacleGrid` padded by one cell, marched one cell per
  step (:func:`~leadfollow.planner.geometry.segments_clear`; above 64 discs the bitangents are
  generated and tested in one compiled loop, :mod:`leadfollow.planner.kernels`), in chunks;
* above 64 discs the search runs more than once. Pass 1 uses the pairs of circles closer than
  about their 12th-neighbour distance (doubled until the goal is reached): a subgraph, so its
  length ``B`` is that of a free path and bounds the optimum from above. The last pass keeps
  only what a path no longer than ``B`` can use: circles with ``a_i + b_i <= B`` and pairs with
  ``a_i + gap_ij + b_j <= B`` (either way round), with ``a``, ``b`` the distances of a disc
  from the start and the goal and ``gap_ij`` the distance between two discs, and bitangents
  ``u -> v`` with ``|s u| + |u v| + |v g| <= B``. An edge left out cannot lie on a shortest
  path, and leaving out its tangent points only merges arcs (an arc is admissible iff its
  pieces are), so the optimum is unchanged. When every pair it would keep was already in
  pass 1, pass 1's result is returned. While it would keep more than :data:`EXACT_MAX_PAIRS`
  pairs, or more than 4 times as many as within 3 times the last radius, a pass over the
  pruned pairs within that radius lowers ``B`` first (a subgraph too), and the radius grows.

Where the optimum is still too costly it is skipped, never approximated: above
:data:`EXACT_MAX_OBSTACLES` discs, or when more than :data:`EXACT_MAX_PAIRS` candidate pairs
remain after the pruning (sparse or very large layouts, where the tangent graph itself is
quadratic), :func:`shortest_path` raises :class:`OptimumSkipped` naming the cap, and
:func:`leadfollow.planner.ompl_backend.plan` reports the gap as None with that reason.

Tolerance: one gap tolerance ``tol = 1e-9 * box diagonal``. Passages narrower than ``tol``
count as closed: tangent segments and arcs must clear the other obstacles by more than
``tol``, inner bitangents need a gap wider than ``tol``, and tangent points and arcs must stay
more than ``tol`` inside the box. This makes touching obstacles (and an obstacle touching a
wall) block, as a zero-width gap should, instead of letting rounding open a pinch. It only
removes edges, so it can never shorten the result; and it loses nothing but passages narrower
than ``tol``, because a segment that just grazes a third circle is also in the graph split at
the grazing point (tangent to that circle from both sides). Discs lying inside another disc
(up to ``tol``; e.g. duplicates) are dropped first: they do not change the free space.

The reported :attr:`OptimalPath.length` is the infimum of the lengths of free paths (a path
realising it touches the obstacles it wraps around). :attr:`OptimalPath.waypoints` is a
polyline for plotting: the start, tangent points, points sampled *on* the circles along arcs at
most ``0.25`` rad apart, and the goal. Its chords cut slightly into the circles they follow, so
``workspace.path_free(waypoints)`` is expectedly ``False`` whenever the path wraps an obstacle.

Three dimensions: the shortest path among spheres is not a finite graph search (the geodesics
on a sphere between tangent cones form a continuum), so no exact path is faked. For a 3-D
workspace :func:`shortest_path` returns the straight-line distance, which is a lower bound on
the optimum, with ``exact=False`` -- or with ``exact=True`` when the straight segment itself is
free, in which case it *is* the optimum. An optimality gap computed against a lower bound is an
upper bound on the true gap. Whether a 3-D goal is reachable at all is not decided.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> ws = Workspace(lower=(0, 0), upper=(10, 10), centers=[(5, 5)], radii=[1])
>>> p = shortest_path(ws, (1, 5), (9, 5))
>>> p.exact
True
>>> round(p.length, 6)  # 2*sqrt(4**2 - 1) + (pi - 2*arccos(1/4))
8.251327
>>> bool(p.waypoints[0].tolist() == [1.0, 5.0] and p.waypoints[-1].tolist() == [9.0, 5.0])
True
>>> round(optimality_gap(9.0, p.length), 4)
0.0907
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.geometry import ObstacleGrid, Workspace, segments_clear
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

__all__ = [
    "EXACT_MAX_OBSTACLES",
    "EXACT_MAX_PAIRS",
    "OptimalPath",
    "OptimumSkipped",
    "optimality_gap",
    "shortest_path",
]

_TWO_PI = 2.0 * math.pi
#: Largest angular step between consecutive arc samples in the plotting polyline (rad).
_ARC_STEP = 0.25
#: Gap tolerance, relative to the box diagonal: passages narrower than this (between two
#: obstacles, or an obstacle and a wall) count as closed, so touching obstacles block robustly.
_GAP_RTOL = 1e-9
#: Above this many obstacles (after dropping contained discs) the optimum is not computed:
#: :func:`shortest_path` raises :class:`OptimumSkipped` (the planner then reports the gap as
#: None with this reason).
EXACT_MAX_OBSTACLES = 20_000
#: Above this many candidate circle pairs left after the length-bound pruning (each has up to
#: four bitangents to test) the optimum is not computed either (sparse layouts where most
#: pairs see each other: the tangent graph itself is quadratic).
EXACT_MAX_PAIRS = 2_000_000
#: Up to this many discs every pair is a candidate (one pass, no bound needed).
_ONE_PASS = 64
#: Neighbours per circle in the first (upper-bound) pass.
_FIRST_PASS_NEIGHBOURS = 12
#: Circle pairs per vectorised chunk (bounds the memory).
_PAIR_CHUNK = 100_000


class OptimumSkipped(PlanningError):
    """The exact optimum was not computed because the problem exceeds a documented size
    (:data:`EXACT_MAX_OBSTACLES`, :data:`EXACT_MAX_PAIRS`); the message says which."""


@dataclass(frozen=True)
class OptimalPath:
    """Shortest path from a start to a goal.

    Attributes
    ----------
    length : float
        Length of the shortest collision-free path (2-D: exact). For 3-D workspaces with a
        blocked straight line it is the straight-line lower bound; see ``exact``.
    waypoints : ndarray, shape (k, dim)
        Polyline for plotting: start, tangent points, arc points sampled on the circles at most
        0.25 rad apart, goal. Arc chords cut slightly into the circles, so this polyline is
        not itself collision-free when the path wraps an obstacle.
    exact : bool
        True when ``length`` is the exact optimum; False when it is only a lower bound (3-D
        with the straight line blocked).

    Examples
    --------
    >>> p = OptimalPath(length=1.0, waypoints=np.array([[0.0, 0.0], [1.0, 0.0]]), exact=True)
    >>> p.length, p.waypoints.shape
    (1.0, (2, 2))
    """

    length: float
    waypoints: NDArray[np.float64]
    exact: bool


def _check_endpoint(ws: Workspace, x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        p = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise PlannerInputError(name, x, f"{ws.dim} numbers") from None
    if p.shape != (ws.dim,):
        raise PlannerInputError(name, x, f"{ws.dim} coordinates")
    if not np.isfinite(p).all():
        raise PlannerInputError(name, x, "finite coordinates")
    if not ws.in_bounds(p)[0]:
        raise PlannerInputError(
            name, tuple(p.tolist()), f"a point in the box {ws.lower} .. {ws.upper}"
        )
    if not ws.point_free(p)[0]:
        raise PlannerInputError(name, tuple(p.tolist()), "a point outside every obstacle")
    return p


def _inside_box(
    pts: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64], tol: float
) -> NDArray[np.bool_]:
    """Points more than ``tol`` inside the box (tangent points on a wall are pinch points)."""
    return np.all((pts > lo + tol) & (pts < hi - tol), axis=-1)


def _point_tangents(
    x: NDArray[np.float64], centers: NDArray[np.float64], radii: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """The two tangent points from the free point ``x`` to every circle.

    Returns angles (on each circle) ``(2m,)``, points ``(2m, 2)`` and circle indices ``(2m,)``.
    """
    rel = x[None, :] - centers
    dist = np.linalg.norm(rel, axis=1)
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    beta = np.arccos(np.clip(radii / dist, -1.0, 1.0))
    theta = np.concatenate([phi + beta, phi - beta])
    idx = np.tile(np.arange(len(radii)), 2)
    pts = centers[idx] + radii[idx, None] * np.column_stack([np.cos(theta), np.sin(theta)])
    return theta, pts, idx


def _bitangents(
    centers: NDArray[np.float64],
    radii: NDArray[np.float64],
    tol: float,
    ii: NDArray[np.intp],
    jj: NDArray[np.intp],
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """The outer and inner bitangents of the circle pairs ``(ii[p], jj[p])``.

    For a pair ``(i, j)`` at distance ``D`` along unit ``v`` and a sign ``s`` (+1 outer,
    -1 inner), the tangent line has unit normal ``n`` with ``n . v = (r_i - s r_j) / D``; it
    touches circle ``i`` at ``c_i + r_i n`` and circle ``j`` at ``c_j + s r_j n``. Returns
    circle indices ``i, j`` and the angles of the touching points on circles ``i`` and ``j``.
    """
    dvec = centers[jj] - centers[ii]
    dist = np.linalg.norm(dvec, axis=1)
    out_i, out_j, out_ti, out_tj = [], [], [], []
    for sign in (1.0, -1.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_ = (radii[ii] - sign * radii[jj]) / dist
        # Outer: needs D > |r_i - r_j|. Inner: needs a gap D - r_i - r_j > tol (touching
        # discs block).
        ok = np.isfinite(cos_) & (np.abs(cos_) < 1.0)
        if sign < 0:
            ok &= dist - radii[ii] - radii[jj] > tol
        if not ok.any():
            continue
        c, vi, vj, vv = cos_[ok], ii[ok], jj[ok], dvec[ok] / dist[ok, None]
        h = np.sqrt(1.0 - c * c)
        base = np.arctan2(vv[:, 1], vv[:, 0])
        for tau in (1.0, -1.0):
            ang_n = base + tau * np.arctan2(h, c)  # direction of the normal n
            out_i.append(vi)
            out_j.append(vj)
            out_ti.append(ang_n)
            out_tj.append(ang_n if sign > 0 else ang_n + math.pi)
    if not out_i:
        empty_i = np.zeros(0, dtype=np.intp)
        return empty_i, empty_i, np.zeros(0), np.zeros(0)
    return (
        np.concatenate(out_i),
        np.concatenate(out_j),
        np.concatenate(out_ti),
        np.concatenate(out_tj),
    )


def _on_circle(
    centers: NDArray[np.float64], radii: NDArray[np.float64], idx: NDArray[np.intp], th: Any
) -> NDArray[np.float64]:
    return centers[idx] + radii[idx, None] * np.column_stack([np.cos(th), np.sin(th)])


def _covered_intervals(
    centers: NDArray[np.float64], radii: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """Angular intervals of each circle passing within ``tol`` of (or inside) another obstacle.

    Circle ``i`` is within ``tol`` of disc ``k`` for angles in the open interval ``(a, a + w)``
    (law of cosines with ``r_k + tol``); ``w`` is ``2π`` when the whole circle is. Only pairs
    closer than ``r_i + r_k + tol`` can overlap, found with a KD-tree. Returns
    ``(circle i, start a, width w)`` arrays, sorted by circle.
    """
    pairs = cKDTree(centers).query_pairs(2.0 * float(radii.max()) + tol, output_type="ndarray")
    pairs = pairs.reshape(-1, 2).astype(np.intp)
    ii = np.concatenate([pairs[:, 0], pairs[:, 1]])
    kk = np.concatenate([pairs[:, 1], pairs[:, 0]])
    dvec = centers[kk] - centers[ii]
    dist = np.linalg.norm(dvec, axis=1)
    ri, rk = radii[ii], radii[kk] + tol
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_a = (ri * ri + dist * dist - rk * rk) / (2.0 * ri * dist)
    full = np.where(dist > 0, cos_a <= -1.0, rk > ri)
    partial = (dist > 0) & (np.abs(cos_a) < 1.0)
    alpha = np.arccos(np.clip(cos_a, -1.0, 1.0))
    phi = np.arctan2(dvec[:, 1], dvec[:, 0])
    keep = full | partial
    start = np.where(full, 0.0, phi - alpha)
    width = np.where(full, _TWO_PI, 2.0 * alpha)
    order = np.argsort(ii[keep], kind="stable")
    return ii[keep][order], np.mod(start[keep], _TWO_PI)[order], width[keep][order]


def _drop_contained(
    centers: NDArray[np.float64], radii: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Remove discs lying (within ``tol``) inside another one; of duplicates keep the first.

    A contained disc does not change the free space, but its boundary would hide the tangent
    points of the disc containing it. Only pairs closer than the largest radius (+ ``tol``) can
    nest; a KD-tree finds them.
    """
    pairs = cKDTree(centers).query_pairs(float(radii.max()) + tol, output_type="ndarray")
    pairs = pairs.reshape(-1, 2).astype(np.intp)
    i, k = pairs[:, 0], pairs[:, 1]  # i < k
    gap = np.linalg.norm(centers[i] - centers[k], axis=1)
    i_in_k = gap + radii[i] <= radii[k] + tol
    k_in_i = gap + radii[k] <= radii[i] + tol
    drop = np.zeros(len(radii), dtype=bool)
    drop[i[i_in_k & ~k_in_i]] = True  # strictly inside
    drop[k[k_in_i]] = True  # inside, or a duplicate of an earlier disc
    return centers[~drop], radii[~drop]


def _arcs_valid(
    center: NDArray[np.float64],
    radius: NDArray[np.float64],
    theta0: NDArray[np.float64],
    sweep: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    tol: float,
) -> NDArray[np.bool_]:
    """Whether the counter-clockwise arcs ``[theta0, theta0 + sweep]`` stay in the box.

    Exact: the arc's extent is set by its end points and the axis-extreme angles (0, π/2, π,
    3π/2) it sweeps over; it must stay more than ``tol`` inside the box.
    """
    ends = np.stack([theta0, theta0 + sweep], axis=1)
    xs = center[:, :1] + radius[:, None] * np.cos(ends)
    ys = center[:, 1:] + radius[:, None] * np.sin(ends)
    card = np.mod(np.arange(4)[None, :] * (math.pi / 2) - theta0[:, None], _TWO_PI)
    swept = card <= sweep[:, None]
    x_max = np.where(swept[:, 0], center[:, 0] + radius, xs.max(axis=1))
    y_max = np.where(swept[:, 1], center[:, 1] + radius, ys.max(axis=1))
    x_min = np.where(swept[:, 2], center[:, 0] - radius, xs.min(axis=1))
    y_min = np.where(swept[:, 3], center[:, 1] - radius, ys.min(axis=1))
    ok = (x_min > lo[0] + tol) & (y_min > lo[1] + tol)
    return ok & (x_max < hi[0] - tol) & (y_max < hi[1] - tol)


def _arcs_uncovered(
    circle: NDArray[np.intp],
    theta0: NDArray[np.float64],
    sweep: NDArray[np.float64],
    cov: tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]],
    n_circles: int,
) -> NDArray[np.bool_]:
    """Whether each arc misses every covered interval of its circle (see
    :func:`_covered_intervals`)."""
    cov_i, cov_a, cov_w = cov
    start = np.zeros(n_circles + 1, dtype=np.intp)
    np.cumsum(np.bincount(cov_i, minlength=n_circles), out=start[1:])
    count = start[circle + 1] - start[circle]
    arc = np.repeat(np.arange(len(circle)), count)
    pos = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    iv = np.repeat(start[circle], count) + pos
    # The closed arc [0, sweep] (relative to theta0) meets the open interval (u, u + w),
    # u in [0, 2π), iff the interval starts inside the arc or wraps past angle 0.
    u = np.mod(cov_a[iv] - theta0[arc], _TWO_PI)
    hit = (u < sweep[arc]) | (u + cov_w[iv] > _TWO_PI)
    ok = np.ones(len(circle), dtype=bool)
    ok[arc[hit]] = False
    return ok


@dataclass
class _Setting:
    """What both passes share: the discs, box, tolerances, index and end points."""

    s: NDArray[np.float64]
    g: NDArray[np.float64]
    centers: NDArray[np.float64]
    radii: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    tol: float
    tol_s: float
    tol_g: float
    grid: ObstacleGrid
    cov: tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]
    compiled: bool  # bitangents by the numba kernel (many circles) or by NumPy


@dataclass
class _Solution:
    length: float
    waypoints: NDArray[np.float64]


def _free_segments(
    st: _Setting,
    a_pt: NDArray[np.float64],
    b_pt: NDArray[np.float64],
    a_ci: NDArray[np.intp],
    b_ci: NDArray[np.intp],
    seg_tol: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Tangent points inside the box and the segment clear of every other obstacle.

    Start and goal may lie on a wall; tangent points must lie inside it.
    """
    ok = _inside_box(b_pt, st.lo, st.hi, st.tol) & (
        (a_ci < 0) | _inside_box(a_pt, st.lo, st.hi, st.tol)
    )
    ok[ok] = segments_clear(
        a_pt[ok],
        b_pt[ok],
        st.centers,
        st.radii,
        tol=seg_tol[ok],
        exclude=np.column_stack([a_ci, b_ci])[ok],
        grid=st.grid,
    )
    return ok


def _free_bitangents_compiled(
    st: _Setting, pairs: NDArray[np.intp], bound: float
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_bitangents` + :func:`_free_segments` in one compiled loop (many circles)."""
    from leadfollow.planner.kernels import free_bitangents  # numba: imported only when needed

    cap = 4 * len(pairs)
    out_i, out_j = np.empty(cap, dtype=np.intp), np.empty(cap, dtype=np.intp)
    out_ti, out_tj = np.empty(cap), np.empty(cap)
    g = st.grid
    n = free_bitangents(
        np.ascontiguousarray(pairs[:, 0]),
        np.ascontiguousarray(pairs[:, 1]),
        st.centers,
        st.radii,
        st.tol,
        st.lo,
        st.hi,
        g.origin,
        g.cell,
        np.asarray(g.shape, dtype=np.intp),
        g.start,
        g.items,
        0,  # the grid is padded by a cell: one cell per step
        out_i,
        out_j,
        out_ti,
        out_tj,
        np.vstack([st.s, st.g]),
        bound,
    )
    return out_i[:n], out_j[:n], out_ti[:n], out_tj[:n]


@dataclass
class _Segments:
    """The free segments of the tangent graph: ``a`` (start, goal or a circle) to ``b`` (a
    circle). ``a_node`` is 0 (start) or 1 (goal) for a segment from an end point, -1 from a
    circle; ``*_ci`` the circle of each end (-1: none), ``*_th`` the tangent point's angle."""

    a_pt: NDArray[np.float64]
    b_pt: NDArray[np.float64]
    a_ci: NDArray[np.intp]
    b_ci: NDArray[np.intp]
    a_th: NDArray[np.float64]
    b_th: NDArray[np.float64]
    a_node: NDArray[np.intp]


@dataclass
class _Arcs:
    """The admissible arcs between angularly consecutive nodes of a circle, sorted by ``key``
    (one per node pair): end nodes, length, circle, start angle and signed sweep."""

    u: NDArray[np.intp]
    v: NDArray[np.intp]
    w: NDArray[np.float64]
    circle: NDArray[np.intp]
    theta: NDArray[np.float64]
    sweep: NDArray[np.float64]
    key: NDArray[np.intp]


def _segments(
    st: _Setting, idx: NDArray[np.intp], pair_chunks: Iterable[NDArray[np.intp]], bound: float
) -> _Segments:
    """Every free segment: the tangents from the start and the goal to the circles ``idx``,
    then the free bitangents of the candidate pairs."""
    centers, radii = st.centers, st.radii
    seg_a, seg_b, seg_ai, seg_bi, seg_ath, seg_bth, seg_kind = [], [], [], [], [], [], []
    for kind, x, tol_x in ((0, st.s, st.tol_s), (1, st.g, st.tol_g)):
        th, pts, ci = _point_tangents(x, centers[idx], radii[idx])
        ci = idx[ci]
        a_pt = np.broadcast_to(x, pts.shape)
        neg = np.full(len(ci), -1, dtype=np.intp)
        ok = _free_segments(st, a_pt, pts, neg, ci, np.full(len(ci), tol_x))
        seg_a.append(a_pt[ok])
        seg_b.append(pts[ok])
        seg_ai.append(neg[ok])
        seg_bi.append(ci[ok])
        seg_ath.append(np.zeros(int(ok.sum())))
        seg_bth.append(th[ok])
        seg_kind.append(np.full(int(ok.sum()), kind, dtype=np.intp))
    for pairs in pair_chunks:
        if st.compiled:
            bi, bj, th_i, th_j = _free_bitangents_compiled(st, pairs, bound)
            p_i, p_j = _on_circle(centers, radii, bi, th_i), _on_circle(centers, radii, bj, th_j)
        else:
            bi, bj, th_i, th_j = _bitangents(centers, radii, st.tol, pairs[:, 0], pairs[:, 1])
            p_i, p_j = _on_circle(centers, radii, bi, th_i), _on_circle(centers, radii, bj, th_j)
            ok = _free_segments(st, p_i, p_j, bi, bj, np.full(len(bi), st.tol))
            bi, bj, th_i, th_j, p_i, p_j = bi[ok], bj[ok], th_i[ok], th_j[ok], p_i[ok], p_j[ok]
        seg_a.append(p_i)
        seg_b.append(p_j)
        seg_ai.append(bi)
        seg_bi.append(bj)
        seg_ath.append(th_i)
        seg_bth.append(th_j)
        seg_kind.append(np.full(len(bi), -1, dtype=np.intp))
    return _Segments(
        np.concatenate(seg_a),
        np.concatenate(seg_b),
        np.concatenate(seg_ai),
        np.concatenate(seg_bi),
        np.concatenate(seg_ath),
        np.concatenate(seg_bth),
        np.concatenate(seg_kind),
    )


def _arcs(
    st: _Setting,
    circ_of: NDArray[np.intp],
    circ_nodes: NDArray[np.intp],
    circ_th: NDArray[np.float64],
    n_nodes: int,
) -> _Arcs:
    """Arcs between angularly consecutive nodes of each circle (the last one wraps round),
    kept when inside the box and uncovered by other discs; of the two arcs between the two
    nodes of a circle, the shorter."""
    order = np.lexsort((circ_th, circ_of))
    circ_of, circ_nodes, circ_th = circ_of[order], circ_nodes[order], circ_th[order]
    first = np.ones(len(circ_of), dtype=bool)
    first[1:] = circ_of[1:] != circ_of[:-1]
    grp_start = np.maximum.accumulate(np.where(first, np.arange(len(circ_of)), 0))
    last = np.ones(len(circ_of), dtype=bool)
    last[:-1] = first[1:]
    nxt = np.where(last, grp_start, np.arange(len(circ_of)) + 1)
    sweep = np.where(last, circ_th[nxt] + _TWO_PI - circ_th, circ_th[nxt] - circ_th)
    sweep = np.where(last, sweep, np.mod(sweep, _TWO_PI))
    multi = nxt != np.arange(len(circ_of))  # circles with a single node have no arc
    ci = circ_of
    centers, radii = st.centers, st.radii
    valid = multi & _arcs_valid(centers[ci], radii[ci], circ_th, sweep, st.lo, st.hi, st.tol)
    valid[valid] = _arcs_uncovered(ci[valid], circ_th[valid], sweep[valid], st.cov, len(radii))
    arc_u, arc_v = circ_nodes[valid], circ_nodes[nxt[valid]]
    arc_w = radii[ci[valid]] * sweep[valid]
    arc_c, arc_th, arc_sw = ci[valid], circ_th[valid], sweep[valid]
    # A circle with two nodes has both arcs between them: keep the shorter (one edge a pair).
    key = np.minimum(arc_u, arc_v) * n_nodes + np.maximum(arc_u, arc_v)
    o = np.lexsort((arc_w, key))
    uniq = np.ones(len(o), dtype=bool)
    uniq[1:] = key[o][1:] != key[o][:-1]
    o = o[uniq]
    return _Arcs(*(x[o] for x in (arc_u, arc_v, arc_w, arc_c, arc_th, arc_sw, key)))


def _walk_back(
    st: _Setting,
    pred: NDArray[np.intp],
    node_pt: NDArray[np.float64],
    node_circle: NDArray[np.intp],
    arcs: _Arcs,
    n_nodes: int,
) -> NDArray[np.float64]:
    """The polyline of the shortest path: from the goal back along ``pred``, arcs sampled."""
    pieces: list[NDArray[np.float64]] = [node_pt[1][None, :]]
    v = 1
    while v != 0:
        u = int(pred[v])
        if node_circle[u] >= 0 and node_circle[u] == node_circle[v]:  # an arc
            k = int(np.searchsorted(arcs.key, min(u, v) * n_nodes + max(u, v)))
            circle, theta0, sw = int(arcs.circle[k]), float(arcs.theta[k]), float(arcs.sweep[k])
            # Stored ccw from arcs.u to arcs.v; listed from u to v (the list of pieces is
            # reversed at the end, the points inside a piece are not).
            if arcs.u[k] != u:
                theta0, sw = theta0 + sw, -sw
            if sw != 0:
                pieces.append(_arc_points(st.centers[circle], float(st.radii[circle]), theta0, sw))
        pieces.append(node_pt[u][None, :])
        v = u
    way = np.clip(np.vstack(pieces[::-1]), st.lo, st.hi)
    keep = np.ones(len(way), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(way, axis=0)) > 0, axis=1)
    keep[-1] = True
    return way[keep]


def _solve(
    st: _Setting,
    circles: NDArray[np.bool_],
    pair_chunks: Iterable[NDArray[np.intp]],
    bound: float = math.inf,
) -> _Solution | None:
    """Dijkstra on the tangent graph over the given circles and candidate pairs; None when
    the goal is not reached in it. Bitangents that no path of length ``<= bound`` can use may
    be left out.

    Nodes: 0 start, 1 goal, then one node per segment end on a circle. Every tangent point is
    its own node; the arcs join angularly consecutive nodes of each circle (both ways round).
    """
    seg = _segments(st, np.flatnonzero(circles), pair_chunks, bound)
    n_seg = len(seg.a_pt)
    on_a = seg.a_node < 0
    n_a = int(on_a.sum())
    a_id = seg.a_node.copy()
    a_id[on_a] = 2 + np.arange(n_a)
    b_id = 2 + n_a + np.arange(n_seg)
    n_nodes = 2 + n_a + n_seg
    node_pt = np.zeros((n_nodes, 2))
    node_pt[0], node_pt[1] = st.s, st.g
    node_pt[a_id[on_a]] = seg.a_pt[on_a]
    node_pt[b_id] = seg.b_pt
    circ_nodes = np.concatenate([a_id[on_a], b_id])
    circ_of = np.concatenate([seg.a_ci[on_a], seg.b_ci])
    circ_th = np.mod(np.concatenate([seg.a_th[on_a], seg.b_th]), _TWO_PI)
    arcs = _arcs(st, circ_of, circ_nodes, circ_th, n_nodes)

    seg_len = np.linalg.norm(seg.b_pt - seg.a_pt, axis=1)
    rows = np.concatenate([a_id, arcs.u])
    cols = np.concatenate([b_id, arcs.v])
    graph = sparse.csr_matrix(
        (np.concatenate([seg_len, arcs.w]), (rows, cols)), shape=(n_nodes, n_nodes)
    )
    dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not math.isfinite(dist[1]):
        return None
    node_circle = np.full(n_nodes, -1, dtype=np.intp)
    node_circle[a_id[on_a]] = seg.a_ci[on_a]
    node_circle[b_id] = seg.b_ci
    return _Solution(float(dist[1]), _walk_back(st, pred, node_pt, node_circle, arcs, n_nodes))


def _chunks(pairs: NDArray[np.intp]) -> Iterator[NDArray[np.intp]]:
    for lo in range(0, len(pairs), _PAIR_CHUNK):
        yield pairs[lo : lo + _PAIR_CHUNK]


@dataclass(frozen=True)
class _Candidates:
    """The circles a path no longer than ``bound`` can use (indices ``idx``) and the pair
    kernels' inputs about them, indexed once per bound: ``discs`` is ``(centers, radii, a, b)``,
    with ``a``, ``b`` the distances of the discs from the start and the goal."""

    idx: NDArray[np.intp]
    discs: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    bound: float

    def counts(self, reach: float) -> NDArray[np.intp]:
        """Per candidate ``i``: how many pairs ``i < j`` within ``reach`` :meth:`pairs` yields."""
        from leadfollow.planner.kernels import bounded_pair_counts

        return bounded_pair_counts(*self.discs, self.bound, reach)

    def pairs(self, reach: float, counts: NDArray[np.intp]) -> Iterator[NDArray[np.intp]]:
        """Chunks of the pairs ``i < j`` of candidate circles within ``reach`` that a path no
        longer than ``bound`` can use (``counts`` from :meth:`counts` at the same ``reach``).

        A path through the bitangent ``u -> v`` (``u`` on circle ``i``, ``v`` on ``j``) is at
        least ``a_i + gap_ij + b_j`` long, with ``gap_ij`` the distance between the discs.
        """
        from leadfollow.planner.kernels import bounded_pairs

        ends = np.cumsum(counts)
        row0 = 0
        while row0 < len(self.idx):
            base = ends[row0 - 1] if row0 else 0
            row1 = max(row0 + 1, int(np.searchsorted(ends, base + _PAIR_CHUNK, side="right")))
            out = np.empty((int(ends[row1 - 1] - base), 2), dtype=np.intp)
            n = bounded_pairs(*self.discs, self.bound, reach, row0, row1, out)
            yield self.idx[out[:n]]
            row0 = row1


def _arc_points(
    center: NDArray[np.float64], radius: float, theta0: float, sweep: float
) -> NDArray[np.float64]:
    """Interior sample points of an arc, at most ``_ARC_STEP`` rad apart (ends excluded)."""
    n = max(1, math.ceil(abs(sweep) / _ARC_STEP))
    th = theta0 + sweep * np.arange(1, n) / n
    return center + radius * np.column_stack([np.cos(th), np.sin(th)])


def _straight(ws: Workspace, s: NDArray[np.float64], g: NDArray[np.float64]) -> OptimalPath:
    exact = ws.segment_free(s, g)
    return OptimalPath(float(np.linalg.norm(g - s)), np.vstack([s, g]), bool(exact))


def shortest_path(
    workspace: Workspace,
    start: ArrayLike,
    goal: ArrayLike,
    *,
    max_obstacles: int | None = None,
    max_pairs: int | None = None,
) -> OptimalPath:
    """Shortest collision-free path from ``start`` to ``goal``.

    Parameters
    ----------
    workspace : Workspace
        Box and obstacles; obstacles may overlap and may stick out of the box.
    start, goal : array_like, shape (dim,)
        Free points (in the closed box, strictly outside every obstacle).
    max_obstacles, max_pairs : int, optional
        Size caps (None: the module's ``EXACT_MAX_OBSTACLES``, ``EXACT_MAX_PAIRS``);
        above them the optimum is not computed.

    Returns
    -------
    OptimalPath
        2-D: the exact optimum (``exact=True``). 3-D: the straight line, ``exact`` telling
        whether it is free (the optimum) or only a lower bound (see the module notes).

    Raises
    ------
    PlannerInputError
        ``start`` / ``goal`` malformed, outside the box or inside an obstacle; the message names
        ``leader.start`` or ``leader.goal``.
    PlanningError
        No free path joins them (2-D only).
    OptimumSkipped
        (a PlanningError) The 2-D problem exceeds ``max_obstacles`` discs or, after the
        pruning, ``max_pairs`` candidate pairs; the message names the cap.

    Examples
    --------
    >>> from leadfollow.planner.geometry import Workspace
    >>> ws = Workspace(lower=(0, 0), upper=(4, 4))
    >>> shortest_path(ws, (0, 0), (3, 4)).length
    5.0
    >>> ws = Workspace(lower=(0, 0), upper=(10, 4), centers=[(5, 2)], radii=[3])
    >>> shortest_path(ws, (1, 2), (9, 2))
    Traceback (most recent call last):
    ...
    leadfollow.planner.errors.PlanningError: no collision-free path from (1.0, 2.0) to (9.0, 2.0)
    """
    if not isinstance(workspace, Workspace):
        raise PlannerInputError("workspace", type(workspace).__name__, "a planner Workspace")
    s = _check_endpoint(workspace, start, "leader.start")
    g = _check_endpoint(workspace, goal, "leader.goal")
    if workspace.dim != 2 or workspace.n_obstacles == 0 or workspace.segment_free(s, g):
        return _straight(workspace, s, g)
    return _exact_2d(workspace, s, g, max_obstacles, max_pairs)


def _exact_2d(
    workspace: Workspace,
    s: NDArray[np.float64],
    g: NDArray[np.float64],
    max_obstacles: int | None,
    max_pairs: int | None,
) -> OptimalPath:
    """The exact optimum among the discs: one pass over every pair for a few discs, else a
    bound from nearby pairs (pass 1) and the pairs that bound admits (pass 2)."""
    st = _setting(workspace, s, g, EXACT_MAX_OBSTACLES if max_obstacles is None else max_obstacles)
    max_pairs = EXACT_MAX_PAIRS if max_pairs is None else max_pairs
    m = len(st.radii)
    unreachable = PlanningError(
        f"no collision-free path from {tuple(s.tolist())} to {tuple(g.tolist())}"
    )
    if m <= _ONE_PASS:
        ii, jj = np.triu_indices(m, k=1)
        sol = _solve(st, np.ones(m, dtype=bool), [np.column_stack([ii, jj])])
    else:
        sol, radius = _first_pass(st, max_pairs)
    if sol is None:  # every pair was in the (last) pass: the goal is unreachable
        raise unreachable
    if m > _ONE_PASS:
        sol = _second_pass(st, sol, radius, max_pairs)
    return OptimalPath(sol.length, sol.waypoints, True)


def _setting(
    workspace: Workspace, s: NDArray[np.float64], g: NDArray[np.float64], max_obstacles: int
) -> _Setting:
    """The discs (contained ones dropped), tolerances and obstacle index of a 2-D problem.

    Raises :class:`OptimumSkipped` above ``max_obstacles`` discs.
    """
    lo, hi = np.asarray(workspace.lower), np.asarray(workspace.upper)
    diag = float(np.linalg.norm(hi - lo))
    tol = _GAP_RTOL * diag
    centers, radii = _drop_contained(workspace.centers, workspace.radii, tol)
    m = len(radii)
    if m > max_obstacles:
        raise OptimumSkipped(
            f"exact optimum skipped: {m} obstacles exceed planner.optimal.EXACT_MAX_OBSTACLES"
            f" = {max_obstacles}"
        )
    # A quarter of the default cell: padded by a cell, each step tests fewer obstacles
    # (measured about 1.5x faster than the default cell on the benchmark layouts).
    cell = 0.25 * ObstacleGrid.default_cell(radii, lo, hi)
    return _Setting(
        s=s,
        g=g,
        centers=centers,
        radii=radii,
        lo=lo,
        hi=hi,
        tol=tol,
        # The clearance margin is capped at half the start's (goal's) own clearance, so a free
        # start just next to an obstacle keeps its tangents.
        tol_s=min(tol, 0.5 * float(workspace.clearance(s)[0])),
        tol_g=min(tol, 0.5 * float(workspace.clearance(g)[0])),
        # Padded by one cell (and a hair for rounding): one cell per marching step.
        grid=ObstacleGrid.build(centers, radii, lo, hi, pad=cell * (1 + 1e-9) + tol, cell=cell),
        cov=_covered_intervals(centers, radii, tol),
        compiled=m > _ONE_PASS,
    )


def _too_many_pairs(n_pairs: int, max_pairs: int) -> OptimumSkipped:
    return OptimumSkipped(
        f"exact optimum skipped: {n_pairs} candidate circle pairs exceed "
        f"planner.optimal.EXACT_MAX_PAIRS = {max_pairs}"
    )


def _widest(st: _Setting) -> float:
    """A neighbourhood radius beyond which every pair of circles is a candidate."""
    return float(np.linalg.norm(st.hi - st.lo)) + 2.0 * float(st.radii.max())


def _first_pass(st: _Setting, max_pairs: int) -> tuple[_Solution | None, float]:
    """Pass 1: an upper bound from the pairs of nearby circles (a subgraph of the tangent
    graph: its optimum is a free path, so no shorter than the true one), widened until the
    goal is reached; with the last neighbourhood radius. None: not reached with every pair."""
    tree = cKDTree(st.centers)
    k = min(_FIRST_PASS_NEIGHBOURS + 1, len(st.radii))
    radius = float(np.median(tree.query(st.centers, k=k)[0][:, -1])) + 2.0 * float(st.radii.max())
    every = np.ones(len(st.radii), dtype=bool)
    while True:
        near = tree.query_pairs(radius, output_type="ndarray").reshape(-1, 2).astype(np.intp)
        if len(near) > max_pairs:
            raise _too_many_pairs(len(near), max_pairs)
        sol = _solve(st, every, _chunks(near))
        if sol is not None or radius > _widest(st):
            return sol, radius
        radius *= 2.0


def _second_pass(st: _Setting, sol: _Solution, radius: float, max_pairs: int) -> _Solution:
    """Pass 2: only circles and pairs a path no longer than the bound can use (see
    :meth:`_Candidates.pairs`). Pruned edges cannot be on a shortest path, and dropping their
    tangent points only merges arcs (an arc is admissible iff its pieces are), so the optimum
    of this graph is the optimum of the whole tangent graph. While that graph is large,
    intermediate passes over wider (x3) neighbourhoods tighten the bound."""
    a = np.maximum(np.linalg.norm(st.centers - st.s, axis=1) - st.radii, 0.0)
    b = np.maximum(np.linalg.norm(st.centers - st.g, axis=1) - st.radii, 0.0)
    widest = _widest(st)
    while True:
        bound = sol.length + 10.0 * st.tol
        circles = a + b <= bound
        i = np.flatnonzero(circles)
        cand = _Candidates(i, (st.centers[i], st.radii[i], a[i], b[i]), bound)
        counts = cand.counts(math.inf)
        n_pairs = int(counts.sum())
        if int(cand.counts(radius).sum()) == n_pairs:
            return sol  # all were in the last pass
        wider = radius * 3.0
        mid = cand.counts(wider) if wider < widest else counts
        n_mid = int(mid.sum())
        if wider >= widest or (n_pairs <= max_pairs and n_pairs <= 4 * n_mid):
            if n_pairs > max_pairs:
                raise _too_many_pairs(n_pairs, max_pairs)
            final = _solve(st, circles, cand.pairs(math.inf, counts), bound)
            return sol if final is None or sol.length <= final.length else final
        if n_mid > max_pairs:
            raise _too_many_pairs(n_pairs, max_pairs)
        radius = wider
        tighter = _solve(st, circles, cand.pairs(radius, mid), bound)
        if tighter is not None and tighter.length < sol.length:
            sol = tighter


def optimality_gap(length: float, optimal_length: float) -> float:
    """Relative excess of a path length over the optimum, ``(length - optimal) / optimal``.

    Parameters
    ----------
    length : float
        Length of the path to rate (``inf`` for a failed plan gives ``inf``).
    optimal_length : float
        Shortest length, e.g. ``shortest_path(...).length``; positive and finite. When it is a
        lower bound (``exact=False``) the result is an upper bound on the true gap.

    Returns
    -------
    float

    Examples
    --------
    >>> optimality_gap(11.0, 10.0)
    0.1
    >>> optimality_gap(5.0, 0.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.planner.errors.PlannerInputError: optimality_gap.optimal_length: got 0.0; ...
    """
    opt = float(optimal_length)
    val = float(length)
    if not (math.isfinite(opt) and opt > 0):
        raise PlannerInputError("optimality_gap.optimal_length", opt, "a positive finite number")
    if math.isnan(val) or val < 0:
        raise PlannerInputError("optimality_gap.length", val, "a non-negative number")
    return (val - opt) / opt
