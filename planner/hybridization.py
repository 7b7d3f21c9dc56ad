"""Path hybridization: the shortest path through the union of several solution paths.

OMPL's ``PathHybridization`` (not in the 2.x Python bindings, whose ``ompl.geometric`` has only
``PathSimplifier``) splices the best pieces of several paths of the same problem into one.
Splicing lets the result change homotopy class part-way, which simplification of any single
path cannot do. This module does the same with NumPy and SciPy:

1. The union graph: every vertex of every path is a node (the shared start and goal are one
   node each); the segments of each path are edges.
2. Connections: every pair of vertices of *different* paths closer than ``radius`` is joined
   by an edge when the straight segment between them is free, tested exactly
   (:meth:`~leadfollow.planner.geometry.Workspace.segments_free`: the distance from each
   obstacle centre to the closest point of the segment exceeds the radius, no sampling).
3. The result is the shortest start-goal path of that graph, by Dijkstra's algorithm
   (``scipy.sparse.csgraph``).

Every input path is a path of the graph, so the result is never longer than the best input
(when rounding makes the search's sum differ from the polyline length in the last bits, the
best input itself is returned). Every edge is free, so the result is free.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> ws = Workspace((0, 0), (12, 4), centers=[(3, 2), (9, 2)], radii=[1, 1])
>>> a = [[0, 2], [3, 3.5], [6, 2], [9, 3.95], [12, 2]]  # tight, then wide
>>> b = [[0, 2], [3, 0.05], [6, 2], [9, 0.5], [12, 2]]  # wide, then tight
>>> h = hybridize(ws, [a, b], radius=2.0)
>>> h.waypoints.tolist()
[[0.0, 2.0], [3.0, 3.5], [6.0, 2.0], [9.0, 0.5], [12.0, 2.0]]
>>> [round(v, 3) for v in h.input_lengths], round(h.length, 3), bool(ws.path_free(h.waypoints))
([13.864, 13.864], 13.416, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.geometry import Workspace
from numpy.typing import ArrayLike, NDArray

__all__ = ["HybridPath", "hybridize"]


@dataclass(frozen=True, eq=False)
class HybridPath:
    """Outcome of :func:`hybridize`.

    Attributes
    ----------
    waypoints : ndarray, shape (k, d)
        From the common start to the common goal; free (every edge was checked exactly).
    length : float
        Euclidean length of ``waypoints``; at most ``min(input_lengths)``.
    input_lengths : tuple of float
        Length of each input path.
    best_input : int
        Index of the shortest input.
    connections : int
        Free edges added between vertices of different paths.
    """

    waypoints: NDArray[np.float64]
    length: float
    input_lengths: tuple[float, ...]
    best_input: int
    connections: int


def _length(p: NDArray[np.float64]) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def hybridize(workspace: Workspace, paths: Sequence[ArrayLike], *, radius: float) -> HybridPath:
    """The shortest path through the union graph of ``paths`` (see the module docstring).

    Parameters
    ----------
    workspace : Workspace
        The space the paths were planned in.
    paths : sequence of array_like, each shape (k_i, d)
        Free paths, all from the same start to the same goal.
    radius : float
        Vertices of different paths closer than this are candidate connections.

    Returns
    -------
    HybridPath

    Raises
    ------
    PlannerInputError
        No path, paths with different ends, a path that is not free, or a radius <= 0.
    """
    if not (isinstance(radius, int | float) and np.isfinite(radius) and radius > 0):
        raise PlannerInputError("hybridize.radius", radius, "a positive number")
    pts = _checked_paths(workspace, paths)
    lengths = tuple(_length(p) for p in pts)
    best = int(np.argmin(lengths))
    nodes, u, v, connections = _union_graph(workspace, pts, radius)
    way = _shortest_walk(nodes, u, v)
    length = _length(way)
    if length > lengths[best]:  # only by rounding: keep the best input itself
        way, length = pts[best].copy(), lengths[best]
    return HybridPath(
        waypoints=way,
        length=length,
        input_lengths=lengths,
        best_input=best,
        connections=connections,
    )


def _checked_paths(workspace: Workspace, paths: Sequence[ArrayLike]) -> list[NDArray[np.float64]]:
    """The paths as ``(k_i, d)`` arrays: at least one, each of >= 2 points, free, with the
    first one's start and goal."""
    pts = [np.asarray(p, dtype=float).reshape(-1, workspace.dim) for p in paths]
    if not pts or any(len(p) < 2 for p in pts):
        raise PlannerInputError("hybridize.paths", len(pts), "one or more paths of >= 2 points")
    start, goal = pts[0][0], pts[0][-1]
    for i, p in enumerate(pts):
        if not (np.array_equal(p[0], start) and np.array_equal(p[-1], goal)):
            raise PlannerInputError(
                f"hybridize.paths[{i}]", "other ends", "a common start and goal"
            )
        if not workspace.path_free(p):
            raise PlannerInputError(f"hybridize.paths[{i}]", "a colliding path", "a free path")
    return pts


def _union_graph(
    workspace: Workspace, pts: list[NDArray[np.float64]], radius: float
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp], int]:
    """Nodes (0 the start, 1 the goal, then the interior vertices of each path) and the edges
    ``u - v`` of the union graph: every path's own edges and the free connections between
    vertices of different paths within ``radius``, one edge per node pair; with the number of
    connections."""
    from scipy.spatial import cKDTree

    interior = [p[1:-1] for p in pts]
    sizes = np.array([len(q) for q in interior])
    offset = 2 + np.concatenate([[0], np.cumsum(sizes)[:-1]])
    nodes = np.vstack([pts[0][0][None, :], pts[0][-1][None, :], *interior])
    owner = np.concatenate([[-1, -1], np.repeat(np.arange(len(pts)), sizes)])
    u_list, v_list = [], []
    for off, k in zip(offset.tolist(), sizes.tolist(), strict=True):
        chain = np.concatenate([[0], off + np.arange(k), [1]])
        u_list.append(chain[:-1])
        v_list.append(chain[1:])
    u, v = np.concatenate(u_list), np.concatenate(v_list)

    pairs = cKDTree(nodes).query_pairs(radius, output_type="ndarray")
    cross = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]] if len(pairs) else pairs
    if len(cross):
        cross = cross[workspace.segments_free(nodes[cross[:, 0]], nodes[cross[:, 1]])]
    u = np.concatenate([u, cross[:, 0]]) if len(cross) else u
    v = np.concatenate([v, cross[:, 1]]) if len(cross) else v
    # One edge per node pair (a connection may repeat a path's own first or last edge, and a
    # sparse matrix would add the two weights).
    key = np.unique(np.sort(np.column_stack([u, v]), axis=1), axis=0)
    return nodes, key[:, 0], key[:, 1], len(cross)


def _shortest_walk(
    nodes: NDArray[np.float64], u: NDArray[np.intp], v: NDArray[np.intp]
) -> NDArray[np.float64]:
    """The shortest walk from node 0 to node 1 (Dijkstra), repeated states dropped."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    w = np.linalg.norm(nodes[u] - nodes[v], axis=1)
    n = len(nodes)
    # Tiny positive weights keep zero-length edges (repeated states) in the sparse graph.
    graph = coo_matrix((np.maximum(w, 1e-300), (u, v)), shape=(n, n)).tocsr()
    _dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    order = [1]
    while order[-1] != 0:
        order.append(int(pred[order[-1]]))
    way = nodes[order[::-1]]
    keep = np.ones(len(way), dtype=bool)
    keep[1:] = np.any(np.diff(way, axis=0) != 0, axis=1)  # shared states of two paths
    keep[-1] = True
    return way[keep]
