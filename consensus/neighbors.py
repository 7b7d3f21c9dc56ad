"""Sparse radius graphs for many agents: neighbour pairs, leader links, adjacency, statistics.

Everything is O(N log N) through :class:`scipy.spatial.cKDTree` and :mod:`scipy.sparse`, or
O(N) through the compiled cell list of ``leadfollow.consensus.kernels`` for large ``N`` (see
:func:`radius_pairs`); nothing builds an ``(N, N)`` dense array, so ten thousand agents are
cheap. The dense, small-graph counterpart (Laplacians, eigenvalues) lives in
``leadfollow.consensus.graph``.

Conventions: points are ``(n, d)`` float arrays (``d`` is 2 or 3, taken from the data); a pair
``(i, j)`` always has ``i < j`` and means the undirected edge ``a_ij = a_ji = 1``; distances are
compared with ``<=`` (an agent exactly at the radius is a neighbour). All functions are pure.

Examples
--------
>>> import numpy as np
>>> pts = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
>>> i, j = radius_pairs(pts, 1.5)
>>> i.tolist(), j.tolist()
([0], [1])
>>> leader_links(pts, np.array([5.0, 1.0]), 1.0).tolist()
[False, False, True]
>>> s = graph_stats(pts, np.array([0.0, 1.0]), 1.5, 1.2)
>>> (s.n_edges, s.n_leader_links, s.n_reachable)
(1, 1, 2)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from leadfollow.consensus.backend import kernels_for
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.numerics import build_tree
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

__all__ = [
    "CandidatePairs",
    "GraphStats",
    "Pairs",
    "adjacency",
    "candidate_pairs",
    "degrees",
    "edge_count",
    "graph_stats",
    "leader_links",
    "leader_reachable",
    "n_reachable",
    "radius_pairs",
    "refresh_candidates",
]


class Pairs(NamedTuple):
    """Undirected edges as two aligned index arrays with ``i < j`` (unpacks as ``i, j``)."""

    i: NDArray[np.intp]
    j: NDArray[np.intp]


def _points(points: ArrayLike, name: str = "points") -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ConsensusInputError(name, getattr(p, "shape", p), "an (n, 2) or (n, 3) array")
    if not np.all(np.isfinite(p)):
        raise ConsensusInputError(name, "non-finite values", "finite coordinates")
    return np.ascontiguousarray(p)


def _radius(r: float, name: str) -> float:
    if not (isinstance(r, (int, float, np.floating, np.integer)) and np.isfinite(r) and r > 0):
        raise ConsensusInputError(name, r, "a positive finite number")
    return float(r)


def radius_pairs(
    points: ArrayLike,
    r: float,
    *,
    tree: cKDTree | None = None,
    method: Literal["auto", "tree", "cells"] = "auto",
) -> Pairs:
    """All pairs of points at distance ``<= r``, as ``(i, j)`` index arrays with ``i < j``.

    Parameters
    ----------
    points : array_like, shape (n, d)
    r : float
        Communication radius (``rho``), positive.
    tree : cKDTree, optional
        A tree already built on ``points`` (skips the build; implies ``method="tree"``).
    method : {"auto", "tree", "cells"}
        ``tree``: ``leadfollow.consensus.numerics.build_tree`` and ``query_pairs``. ``cells``:
        the compiled cell list of ``leadfollow.consensus.kernels.cell_pairs`` (O(n) for bounded
        density, about 3.5x faster than the tree at 10^4 points; needs numba). ``auto``:
        ``cells`` from ``leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`` points on when numba
        is available, else ``tree``.

    Returns
    -------
    Pairs
        ``i, j`` of dtype ``intp``, length = number of edges, in the tree's or the cell list's
        (deterministic but unspecified) order. Both methods give the same set, up to the
        rounding of distances equal to ``r``.

    Examples
    --------
    >>> i, j = radius_pairs([[0, 0], [0, 2], [0, 3]], 2.0)
    >>> sorted(zip(i.tolist(), j.tolist()))
    [(0, 1), (1, 2)]
    """
    p = _points(points)
    r = _radius(r, "r")
    if method not in ("auto", "tree", "cells"):
        raise ConsensusInputError("method", method, "'auto', 'tree' or 'cells'")
    if len(p) < 2:
        empty = np.empty(0, dtype=np.intp)
        return Pairs(empty, empty.copy())
    if tree is None and method != "tree":
        kern = kernels_for(len(p), "numba" if method == "cells" else "auto")
        if kern is not None:
            return Pairs(*kern.cell_pairs_t(np.ascontiguousarray(p.T), r))
    t = build_tree(p) if tree is None else tree
    ij = t.query_pairs(r, output_type="ndarray")
    return Pairs(np.ascontiguousarray(ij[:, 0]), np.ascontiguousarray(ij[:, 1]))


def leader_links(points: ArrayLike, leader: ArrayLike, rho: float) -> NDArray[np.bool_]:
    """``a_i0``: which followers are within ``rho`` of the leader (O(N), no tree needed).

    Examples
    --------
    >>> leader_links([[0, 0], [3, 4]], [0, 0], 5.0).tolist()
    [True, True]
    """
    p = _points(points)
    x0 = np.asarray(leader, dtype=np.float64)
    if x0.shape != (p.shape[1],):
        raise ConsensusInputError("leader", x0.shape, f"shape ({p.shape[1]},)")
    rho = _radius(rho, "rho")
    d = p - x0
    return np.einsum("ij,ij->i", d, d) <= rho * rho


def adjacency(pairs: tuple[ArrayLike, ArrayLike], n: int) -> sparse.csr_array:
    """Symmetric 0/1 adjacency (CSR, zero diagonal, int8 weights) of ``n`` nodes from pairs.

    Examples
    --------
    >>> a = adjacency(([0], [2]), 3)
    >>> a.toarray().tolist()
    [[0, 0, 1], [0, 0, 0], [1, 0, 0]]
    """
    i = np.asarray(pairs[0], dtype=np.intp)
    j = np.asarray(pairs[1], dtype=np.intp)
    if i.shape != j.shape or i.ndim != 1:
        raise ConsensusInputError("pairs", (i.shape, j.shape), "two aligned 1-D index arrays")
    if len(i) and (i.min() < 0 or j.min() < 0 or max(i.max(), j.max()) >= n):
        raise ConsensusInputError("pairs", "out-of-range index", f"indices in [0, {n})")
    if np.any(i == j):
        raise ConsensusInputError("pairs", "a self-loop", "i != j")
    rows = np.concatenate([i, j])
    cols = np.concatenate([j, i])
    a = sparse.coo_array((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n)).tocsr()
    a.sum_duplicates()
    a.data[:] = 1  # duplicate pairs would otherwise sum to 2
    return a


def edge_count(adj: sparse.sparray | sparse.spmatrix) -> int:
    """Number of undirected edges of a symmetric zero-diagonal adjacency.

    Examples
    --------
    >>> edge_count(adjacency(([0, 1], [1, 2]), 3))
    2
    """
    return int(adj.count_nonzero()) // 2


def degrees(adj: sparse.sparray | sparse.spmatrix) -> NDArray[np.intp]:
    """Follower-follower degree of every node.

    Examples
    --------
    >>> degrees(adjacency(([0, 1], [1, 2]), 3)).tolist()
    [1, 2, 1]
    """
    a = sparse.csr_array(adj)
    return np.diff(a.indptr).astype(np.intp)


def leader_reachable(
    adj: sparse.sparray | sparse.spmatrix, leader_mask: ArrayLike
) -> NDArray[np.bool_]:
    """Followers with a path to the leader: their connected component holds a pinned follower.

    Parameters
    ----------
    adj : sparse (n, n)
        Follower-follower adjacency.
    leader_mask : array_like of bool, shape (n,)
        ``a_i0 > 0``.

    Examples
    --------
    >>> a = adjacency(([0], [1]), 3)
    >>> leader_reachable(a, [False, True, False]).tolist()
    [True, True, False]
    """
    mask = np.asarray(leader_mask, dtype=bool)
    n = adj.shape[0]
    if mask.shape != (n,):
        raise ConsensusInputError("leader_mask", mask.shape, f"shape ({n},)")
    if n == 0:
        return mask.copy()
    _, labels = csgraph.connected_components(adj, directed=False)
    pinned = np.zeros(labels.max() + 1, dtype=bool)
    pinned[labels[mask]] = True
    return pinned[labels]


def n_reachable(adj: sparse.sparray | sparse.spmatrix, leader_mask: ArrayLike) -> int:
    """Number of followers with a path to the leader (see :func:`leader_reachable`).

    Examples
    --------
    >>> n_reachable(adjacency(([0], [1]), 3), [True, False, False])
    2
    """
    return int(np.count_nonzero(leader_reachable(adj, leader_mask)))


@dataclass(frozen=True)
class GraphStats:
    """Statistics of the radius graph at one instant."""

    n_followers: int
    n_edges: int
    n_leader_links: int
    n_reachable: int
    n_components: int
    max_degree: int
    mean_degree: float

    @property
    def all_reachable(self) -> bool:
        """Every follower has a path to the leader (the grounded Laplacian is nonsingular)."""
        return self.n_reachable == self.n_followers


def graph_stats(
    points: ArrayLike, leader: ArrayLike, rho: float, rho_leader: float | None = None
) -> GraphStats:
    """Edges, leader links, reachability, components and degrees of the radius graph.

    Parameters
    ----------
    points : array_like, shape (n, d)
        Follower positions.
    leader : array_like, shape (d,)
    rho : float
        Follower-follower radius.
    rho_leader : float, optional
        Follower-leader radius; defaults to ``rho``.

    Examples
    --------
    >>> s = graph_stats([[0, 0], [1, 0], [9, 9]], [0, 0], 2.0)
    >>> (s.n_edges, s.n_reachable, s.n_components, s.max_degree, s.all_reachable)
    (1, 2, 2, 1, False)
    """
    p = _points(points)
    pairs = radius_pairs(p, rho)
    adj = adjacency(pairs, len(p))
    mask = leader_links(p, leader, rho if rho_leader is None else rho_leader)
    deg = degrees(adj)
    n_comp = csgraph.connected_components(adj, directed=False)[0] if len(p) else 0
    return GraphStats(
        n_followers=len(p),
        n_edges=len(pairs.i),
        n_leader_links=int(np.count_nonzero(mask)),
        n_reachable=n_reachable(adj, mask),
        n_components=int(n_comp),
        max_degree=int(deg.max()) if len(deg) else 0,
        mean_degree=float(deg.mean()) if len(deg) else 0.0,
    )


@dataclass(frozen=True, eq=False)
class CandidatePairs:
    """A Verlet list: every pair within ``reach`` of the ``reference`` positions.

    If no point has moved more than ``m`` from its reference, every pair now within ``r`` was
    within ``r + 2 m`` then; so for ``r + 2 m <= reach`` the pairs within ``r`` are exactly the
    candidates filtered by their current distance. :meth:`pairs_within` does that filter and
    returns ``None`` when the list is too old to be exact, so callers fall back to a fresh tree
    query and the result never differs from :func:`radius_pairs` (as a set).

    Attributes
    ----------
    i, j : ndarray of intp
        Candidate edges, ``i < j``.
    reference : ndarray, shape (n, d)
        Positions at which the list was built (a private copy, stored axis-major so that its
        columns are contiguous).
    reach : float
        Radius of the list (``r + skin``).
    """

    i: NDArray[np.intp]
    j: NDArray[np.intp]
    reference: NDArray[np.float64]
    reach: float

    def max_displacement(self, points: NDArray[np.float64]) -> float:
        """Largest distance of a point from its reference position (``inf`` if shapes differ)."""
        if points.shape != self.reference.shape:
            return float("inf")
        kern = kernels_for(len(points))
        if kern is not None:  # same arithmetic, one pass (NaN if a coordinate is NaN)
            return kern.max_displacement_t(points.T, self.reference.T)
        d2 = np.zeros(len(points))
        for a in range(points.shape[1]):  # per axis: reductions over a length-d axis are slow
            da = points[:, a] - self.reference[:, a]
            da *= da
            d2 += da
        return float(np.sqrt(d2.max(initial=0.0)))

    def exact_for(self, points: NDArray[np.float64], r: float) -> bool:
        """Whether every pair of ``points`` within ``r`` is among the candidates."""
        return r + 2.0 * self.max_displacement(points) <= self.reach

    def pairs_within(self, points: NDArray[np.float64], r: float) -> Pairs | None:
        """The exact pairs within ``r`` of ``points``, or ``None`` if the list is too old."""
        if not self.exact_for(points, r):
            return None
        d = points.shape[1]
        d2 = np.zeros(len(self.i))
        for a in range(d):
            col = np.ascontiguousarray(points[:, a])
            da = col.take(self.i)
            da -= col.take(self.j)
            da *= da
            d2 += da
        keep = np.flatnonzero(d2 <= r * r)
        return Pairs(self.i.take(keep), self.j.take(keep))


def candidate_pairs(
    points: ArrayLike, r: float, skin: float, *, method: Literal["auto", "tree", "cells"] = "auto"
) -> CandidatePairs:
    """Build a :class:`CandidatePairs` list of reach ``r + skin`` at ``points``.

    ``method`` is the pair search of :func:`radius_pairs`.

    Examples
    --------
    >>> pts = np.array([[0.0, 0.0], [1.9, 0.0], [5.0, 0.0]])
    >>> cand = candidate_pairs(pts, 1.5, 0.5)
    >>> len(cand.i), cand.pairs_within(pts, 1.5).i.tolist()
    (1, [])
    >>> moved = pts + [[0.2, 0.0], [-0.2, 0.0], [0.0, 0.0]]
    >>> cand.pairs_within(moved, 1.5).i.tolist()  # 0.2 <= skin / 2: still exact
    [0]
    >>> cand.pairs_within(pts + 0.3, 1.5) is None  # moved 0.42 > skin / 2
    True
    """
    p = _points(points)
    skin = _radius(skin, "skin")
    reach = _radius(r, "r") + skin
    i, j = radius_pairs(p, reach, method=method)
    return CandidatePairs(i, j, np.ascontiguousarray(p.T).T, reach)


def refresh_candidates(
    cand: CandidatePairs | None,
    points: ArrayLike,
    r: float,
    skin: float,
    *,
    method: Literal["auto", "tree", "cells"] = "auto",
) -> CandidatePairs:
    """Return ``cand`` if points moved at most ``skin / 4`` since it was built, else rebuild.

    Called once per integration step, this leaves a quarter of the skin for the motion within
    the step (RK4 stages), so every stage normally finds the list exact.

    Examples
    --------
    >>> pts = np.zeros((2, 2))
    >>> c = refresh_candidates(None, pts, 1.0, 1.0)
    >>> refresh_candidates(c, pts + 0.1, 1.0, 1.0) is c
    True
    >>> refresh_candidates(c, pts + 1.0, 1.0, 1.0) is c
    False
    """
    p = np.asarray(points, dtype=np.float64)  # validated by candidate_pairs when rebuilding
    if cand is not None and cand.reach >= r + skin and cand.max_displacement(p) <= skin / 4:
        return cand  # (a NaN displacement is not <= skin / 4: rebuilt, and rejected there)
    return candidate_pairs(p, r, skin, method=method)
