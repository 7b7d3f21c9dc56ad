"""Reference: the tangent-graph optimum as it was before the pruned implementation in
:mod:`leadfollow.planner.optimal` (all bitangents of all pairs, tested against all obstacles,
O(m^3) memory). Kept only here, to check that the pruned search gives the same optimum.
Call :func:`reference_shortest_path` with free start and goal in a 2-D workspace."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.geometry import Workspace
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class OptimalPath:
    length: float
    waypoints: NDArray[np.float64]
    exact: bool


_TWO_PI = 2.0 * math.pi
#: Largest angular step between consecutive arc samples in the plotting polyline (rad).
_ARC_STEP = 0.25
#: Gap tolerance, relative to the box diagonal: passages narrower than this (between two
#: obstacles, or an obstacle and a wall) count as closed, so touching obstacles block robustly.
_GAP_RTOL = 1e-9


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


def _segments_clear(
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    centers: NDArray[np.float64],
    radii: NDArray[np.float64],
    own: NDArray[np.intp],
    tol: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Segments ``p[s] -> q[s]`` clearing all obstacles but ``own[s, :]`` by more than ``tol[s]``.

    ``own`` has shape ``(S, k)``; entries ``-1`` exclude nothing.
    """
    d = q - p
    rel = centers[None, :, :] - p[:, None, :]
    ll = np.sum(d * d, axis=1)[:, None]
    t = np.divide(
        np.sum(rel * d[:, None, :], axis=2), ll, out=np.zeros((len(p), len(radii))), where=ll > 0
    )
    t = np.clip(t, 0.0, 1.0)
    dist = np.linalg.norm(rel - t[..., None] * d[:, None, :], axis=2)
    free = dist > radii[None, :] + tol[:, None]
    rows = np.arange(len(p))
    for col in own.T:
        ok = col >= 0
        free[rows[ok], col[ok]] = True
    return free.all(axis=1)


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
    centers: NDArray[np.float64], radii: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """All outer and inner bitangents of all circle pairs.

    For a pair ``(i, j)`` at distance ``D`` along unit ``v`` and a sign ``s`` (+1 outer,
    -1 inner), the tangent line has unit normal ``n`` with ``n . v = (r_i - s r_j) / D``; it
    touches circle ``i`` at ``c_i + r_i n`` and circle ``j`` at ``c_j + s r_j n``. Returns
    circle indices ``i, j`` and the angles of the touching points on circles ``i`` and ``j``.
    """
    m = len(radii)
    ii, jj = np.triu_indices(m, k=1)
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


def _covered_intervals(
    centers: NDArray[np.float64], radii: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """Angular intervals of each circle passing within ``tol`` of (or inside) another obstacle.

    Circle ``i`` is within ``tol`` of disc ``k`` for angles in the open interval ``(a, a + w)``
    (law of cosines with ``r_k + tol``); ``w`` is ``2π`` when the whole circle is. Returns
    ``(circle i, start a, width w)`` arrays.
    """
    m = len(radii)
    ii, kk = np.nonzero(~np.eye(m, dtype=bool))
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
    return ii[keep], np.mod(start[keep], _TWO_PI), width[keep]


def _drop_contained(
    centers: NDArray[np.float64], radii: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Remove discs lying (within ``tol``) inside another one; of duplicates keep the first.

    A contained disc does not change the free space, but its boundary would hide the tangent
    points of the disc containing it.
    """
    gap = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=2)
    inside = gap + radii[:, None] <= radii[None, :] + tol  # inside[i, k]: disc i within disc k
    np.fill_diagonal(inside, False)
    lower = np.tril(np.ones_like(inside), k=-1)  # k < i
    drop = (inside & (~inside.T | lower)).any(axis=1)
    return centers[~drop], radii[~drop]


def _arcs_valid(
    center: NDArray[np.float64],
    radius: float,
    theta0: NDArray[np.float64],
    sweep: NDArray[np.float64],
    cov_start: NDArray[np.float64],
    cov_width: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    tol: float,
) -> NDArray[np.bool_]:
    """Whether the counter-clockwise arcs ``[theta0, theta0 + sweep]`` are admissible.

    Exact: the arc stays more than ``tol`` inside the box and outside every other obstacle.
    """
    # Inside the box: the arc's extent is set by its end points and the axis-extreme angles
    # (0, π/2, π, 3π/2) it sweeps over.
    ends = np.stack([theta0, theta0 + sweep], axis=1)
    xs = center[0] + radius * np.cos(ends)
    ys = center[1] + radius * np.sin(ends)
    card = np.mod(np.arange(4)[None, :] * (math.pi / 2) - theta0[:, None], _TWO_PI)
    swept = card <= sweep[:, None]
    x_max = np.where(swept[:, 0], center[0] + radius, xs.max(axis=1))
    y_max = np.where(swept[:, 1], center[1] + radius, ys.max(axis=1))
    x_min = np.where(swept[:, 2], center[0] - radius, xs.min(axis=1))
    y_min = np.where(swept[:, 3], center[1] - radius, ys.min(axis=1))
    ok = (x_min > lo[0] + tol) & (y_min > lo[1] + tol)
    ok &= (x_max < hi[0] - tol) & (y_max < hi[1] - tol)
    if len(cov_start):
        # The closed arc [0, sweep] (relative to theta0) meets the open interval (u, u + w),
        # u in [0, 2π), iff the interval starts inside the arc or wraps past angle 0.
        u = np.mod(cov_start[None, :] - theta0[:, None], _TWO_PI)
        hit = (u < sweep[:, None]) | (u + cov_width[None, :] > _TWO_PI)
        ok &= ~hit.any(axis=1)
    return ok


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


def reference_shortest_path(workspace: Workspace, start: ArrayLike, goal: ArrayLike) -> OptimalPath:
    """Shortest collision-free path from ``start`` to ``goal``.

    Parameters
    ----------
    workspace : Workspace
        Box and obstacles; obstacles may overlap and may stick out of the box.
    start, goal : array_like, shape (dim,)
        Free points (in the closed box, strictly outside every obstacle).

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

    lo, hi = np.asarray(workspace.lower), np.asarray(workspace.upper)
    tol = _GAP_RTOL * float(np.linalg.norm(hi - lo))
    centers, radii = _drop_contained(workspace.centers, workspace.radii, tol)

    # Segment candidates: end A is (start | goal | circle), end B is a circle.
    # Arrays: A point, B point, A circle (-1 for start/goal), B circle, A/B angles, A node kind.
    th_s, pt_s, ci_s = _point_tangents(s, centers, radii)
    th_g, pt_g, ci_g = _point_tangents(g, centers, radii)
    bi, bj, bth_i, bth_j = _bitangents(centers, radii, tol)
    pt_bi = centers[bi] + radii[bi, None] * np.column_stack([np.cos(bth_i), np.sin(bth_i)])
    pt_bj = centers[bj] + radii[bj, None] * np.column_stack([np.cos(bth_j), np.sin(bth_j)])
    n_s, n_g = len(ci_s), len(ci_g)
    a_pt = np.vstack([np.tile(s, (n_s, 1)), np.tile(g, (n_g, 1)), pt_bi])
    b_pt = np.vstack([pt_s, pt_g, pt_bj])
    a_ci = np.concatenate([np.full(n_s + n_g, -1, dtype=np.intp), bi])
    b_ci = np.concatenate([ci_s, ci_g, bj])
    a_th = np.concatenate([np.zeros(n_s + n_g), bth_i])
    b_th = np.concatenate([th_s, th_g, bth_j])
    a_node = np.concatenate(
        [np.zeros(n_s, dtype=np.intp), np.ones(n_g, dtype=np.intp), np.full(len(bi), -1)]
    )

    # Start and goal may lie on a wall; tangent points must lie inside it.
    ok = _inside_box(b_pt, lo, hi, tol) & ((a_ci < 0) | _inside_box(a_pt, lo, hi, tol))
    own = np.column_stack([a_ci, b_ci])[ok]
    # The clearance margin is capped at half the start's (goal's) own clearance, so a free start
    # just next to an obstacle keeps its tangents.
    seg_tol = np.full(len(a_pt), tol)
    seg_tol[:n_s] = min(tol, 0.5 * float(workspace.clearance(s)[0]))
    seg_tol[n_s : n_s + n_g] = min(tol, 0.5 * float(workspace.clearance(g)[0]))
    ok[ok] = _segments_clear(a_pt[ok], b_pt[ok], centers, radii, own, seg_tol[ok])
    a_pt, b_pt, a_ci, b_ci = a_pt[ok], b_pt[ok], a_ci[ok], b_ci[ok]
    a_th, b_th, a_node = a_th[ok], b_th[ok], a_node[ok]

    # Nodes: 0 start, 1 goal, then one node per segment end on a circle.
    n_seg = len(a_pt)
    on_a = a_node < 0
    a_id = a_node.copy()
    a_id[on_a] = 2 + np.arange(int(on_a.sum()))
    b_id = 2 + int(on_a.sum()) + np.arange(n_seg)
    n_nodes = 2 + int(on_a.sum()) + n_seg
    node_pt = np.zeros((n_nodes, 2))
    node_pt[0], node_pt[1] = s, g
    node_pt[a_id[on_a]] = a_pt[on_a]
    node_pt[b_id] = b_pt
    circ_nodes = np.concatenate([a_id[on_a], b_id])
    circ_of = np.concatenate([a_ci[on_a], b_ci])
    circ_th = np.mod(np.concatenate([a_th[on_a], b_th]), _TWO_PI)

    # Edges: (u, v, weight, circle or -1, theta0 at u, ccw sweep from u to v).
    adj: list[list[tuple[int, float, int]]] = [[] for _ in range(n_nodes)]
    edges: list[tuple[int, float, float]] = []  # (circle, theta at first end, sweep)

    def add(u: int, v: int, w: float, circle: int, theta0: float, sweep: float) -> None:
        e = len(edges)
        edges.append((circle, theta0, sweep))
        adj[u].append((v, w, e))
        adj[v].append((u, w, ~e))  # ~e: traverse backwards

    seg_len = np.linalg.norm(b_pt - a_pt, axis=1)
    for u, v, w in zip(a_id.tolist(), b_id.tolist(), seg_len.tolist(), strict=True):
        add(u, v, w, -1, 0.0, 0.0)

    cov_i, cov_a, cov_w = _covered_intervals(centers, radii, tol)
    order = np.lexsort((circ_th, circ_of))
    circ_of, circ_nodes, circ_th = circ_of[order], circ_nodes[order], circ_th[order]
    bounds = np.flatnonzero(np.diff(circ_of)) + 1
    for grp in np.split(np.arange(len(circ_of)), bounds):
        if len(grp) < 2:
            continue
        i = int(circ_of[grp[0]])
        th = circ_th[grp]
        nxt = np.roll(np.arange(len(grp)), -1)
        sweep = np.mod(th[nxt] - th, _TWO_PI)
        sweep[-1] = th[0] + _TWO_PI - th[-1]  # wrap-around gap (also right for ties)
        sel = cov_i == i
        valid = _arcs_valid(
            centers[i], float(radii[i]), th, sweep, cov_a[sel], cov_w[sel], lo, hi, tol
        )
        nodes = circ_nodes[grp]
        for k in np.flatnonzero(valid).tolist():
            add(
                int(nodes[k]),
                int(nodes[nxt[k]]),
                float(radii[i] * sweep[k]),
                i,
                float(th[k]),
                float(sweep[k]),
            )

    # Dijkstra from the start to the goal.
    dist = [math.inf] * n_nodes
    prev: list[tuple[int, int] | None] = [None] * n_nodes
    dist[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        if u == 1:
            break
        for v, w, e in adj[u]:
            nd = d + w
            if nd < dist[v]:
                dist[v] = nd
                prev[v] = (u, e)
                heapq.heappush(heap, (nd, v))
    if not math.isfinite(dist[1]):
        raise PlanningError(
            f"no collision-free path from {tuple(s.tolist())} to {tuple(g.tolist())}"
        )

    # Polyline: walk back from the goal, expanding arcs.
    pieces: list[NDArray[np.float64]] = [node_pt[1][None, :]]
    v = 1
    while v != 0:
        step = prev[v]
        assert step is not None
        u, e = step
        circle, theta0, sweep = edges[e if e >= 0 else ~e]
        if circle >= 0 and sweep > 0:
            if e < 0:  # stored u' -> v' ccw; traversed v' -> u'
                theta0, sweep = theta0 + sweep, -sweep
            pts = _arc_points(centers[circle], float(radii[circle]), theta0, sweep)
            pieces.append(pts)  # forward order; the piece list is reversed below
        pieces.append(node_pt[u][None, :])
        v = u
    way = np.clip(np.vstack(pieces[::-1]), lo, hi)
    keep = np.ones(len(way), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(way, axis=0)) > 0, axis=1)
    keep[-1] = True
    way = way[keep]
    return OptimalPath(float(dist[1]), way, True)
