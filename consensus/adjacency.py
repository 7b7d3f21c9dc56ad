"""Per-follower views of the neighbour candidates, for the compiled loop's threaded passes.

The Verlet list (``leadfollow.consensus.neighbors``) is a list of candidate pairs ``(i, j)``,
which the serial passes walk once, adding each pair's term to both of its followers. A pass
split over threads cannot do that (two threads would add to one follower), so above
``leadfollow.sim.stepper.ALL_PAIRS_N`` followers the compiled loop also keeps, per list
rebuild, an :class:`Adjacency`:

* every follower's candidates in CSR form (``ptr``, ``nbr``), **in the order of the pair
  list**: a follower's sum over its row adds the same terms in the same order as the pair
  pass (the pair's other end adds ``-t``, and ``a - b == -(b - a)`` exactly in IEEE
  arithmetic), so the threaded and the serial passes give the same bits, and any thread
  count gives the same bits;
* every follower's candidate obstacles (``optr``, ``oidx``), in ascending obstacle order:
  those whose centre was within ``sqrt(reach2_k) + margin`` of the follower when the list
  was built, found through a uniform grid over the obstacle centres. While no follower has
  moved more than ``margin`` since (the stage check of the step loop), every obstacle that
  acts on a follower is in its list, so the indexed repulsion equals the dense loop's sum
  bit for bit;
* the (follower, obstacle) pairs that can hold the group's clearance (``cfol``, ``cobs``):
  those within ``C + 2 margin`` of a surface, ``C`` the clearance then. After a move of at most
  ``margin`` the nearest pair is among them (every surface distance changed by at most
  ``margin``), so the clearance over them is exact, however far the obstacles are;
* under the CBF filter, every follower's candidates within the filter's pair reach ``R``
  (``leadfollow.consensus.cbf.pair_reach``: no pair row is built farther) plus ``2 margin``
  when the list was built (``fptr``, ``fnbr``), in the order of ``nbr``: after moves of at
  most ``margin`` every pair within ``R`` is among them, and the rows the filter builds from
  them are the same rows in the same order as from the whole list, so it gives the same bits
  from fewer candidates (on ``swarm10k`` at ``cbf_alpha = 2`` with ``max_speed = 3``, 20 of
  35).

Examples
--------
>>> import numpy as np
>>> adj = build_adjacency(np.array([0, 0]), np.array([1, 2]), np.zeros((2, 3)),
...                       np.empty((0, 2)), np.empty(0), np.empty(0), 0.5)
>>> adj.ptr.tolist(), adj.nbr.tolist()  # 0: {1, 2}; 1: {0}; 2: {0}
([0, 2, 3, 4], [1, 2, 0, 0])
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from leadfollow.consensus.jit import jit as _jit
from leadfollow.consensus.numerics import build_tree
from numpy.typing import NDArray

__all__ = [
    "Adjacency",
    "build_adjacency",
    "clearance_pairs",
    "csr_rows",
    "empty_adjacency",
    "near_rows",
    "neighbour_csr",
    "obstacle_lists",
]

Array = NDArray[np.float64]
Index = NDArray[np.int64]

#: relative and absolute slack of the obstacle lists' radius (rounding of the reach test)
_SLACK = 1e-9


class Adjacency(NamedTuple):
    """Per-follower candidates (see the module's docstring); zero-size ``ptr`` / ``optr``:
    none (the serial pair pass, every obstacle)."""

    ptr: Index  #: (N + 1,) row pointers of ``nbr``
    nbr: Index  #: (2 M,) the candidates of each follower, in the pair list's order
    optr: Index  #: (N + 1,) row pointers of ``oidx``
    oidx: Index  #: the candidate obstacles of each follower, ascending
    cfol: Index  #: the followers of the pairs that can hold the clearance
    cobs: Index  #: their obstacles
    fptr: Index  #: (N + 1,) row pointers of ``fnbr``; zero-size: the filter reads ``nbr``
    fnbr: Index  #: the candidates within the CBF filter's pair reach, in ``nbr``'s order


def empty_adjacency() -> Adjacency:
    """No per-follower view: the compiled loop's serial passes over the pair list.

    Examples
    --------
    >>> empty_adjacency().ptr.shape
    (0,)
    """
    z = np.zeros(0, dtype=np.int64)
    return Adjacency(z, z, z, z, z, z, z, z)


@_jit
def neighbour_csr(ci, cj, n):
    """Both directions of the unordered pairs ``(ci, cj)`` as a CSR list (compiled):
    ``indptr`` (``n + 1``) and ``indices``; agent ``i``'s neighbours are
    ``indices[indptr[i]:indptr[i + 1]]``, in the order of the pairs. ``O(n + pairs)``.

    Examples
    --------
    >>> ptr, idx = neighbour_csr(np.array([0, 0]), np.array([1, 2]), 3)
    >>> ptr.tolist(), idx.tolist()
    ([0, 2, 3, 4], [1, 2, 0, 0])
    """
    ptr = np.zeros(n + 1, dtype=np.int64)
    for m in range(ci.shape[0]):
        ptr[ci[m] + 1] += 1
        ptr[cj[m] + 1] += 1
    for p in range(n):
        ptr[p + 1] += ptr[p]
    fill = ptr[:n].copy()
    nbr = np.empty(ptr[n], dtype=np.int64)
    for m in range(ci.shape[0]):  # pair order: each row is filled in ascending m
        p, q = ci[m], cj[m]
        nbr[fill[p]] = q
        fill[p] += 1
        nbr[fill[q]] = p
        fill[q] += 1
    return ptr, nbr


@_jit
def _near_rows(ptr, nbr, xt, lim2):
    """The rows of ``(ptr, nbr)`` cut to the candidates within ``sqrt(lim2)``, in order."""
    n = ptr.shape[0] - 1
    keep = np.zeros(nbr.shape[0], dtype=np.bool_)
    fptr = np.zeros(n + 1, dtype=np.int64)
    for p in range(n):
        got = 0
        for e in range(ptr[p], ptr[p + 1]):
            q = nbr[e]
            r2 = 0.0
            for a in range(xt.shape[0]):
                t = xt[a, p] - xt[a, q]
                r2 += t * t
            keep[e] = r2 <= lim2
            got += keep[e]
        fptr[p + 1] = fptr[p] + got
    return fptr, nbr[keep]


def near_rows(ptr: Index, nbr: Index, xt: Array, radius: float) -> tuple[Index, Index]:
    """The CSR rows ``(ptr, nbr)`` cut to the candidates within ``radius`` of their follower
    in the ``(d, N)`` positions ``xt`` (with a relative slack of 1e-9 for the rounding), each
    row in its order.

    Examples
    --------
    >>> ptr, nbr = csr_rows(np.array([0, 0]), np.array([1, 2]), 3)
    >>> near_rows(ptr, nbr, np.array([[0.0, 1.0, 5.0], [0.0, 0.0, 0.0]]), 2.0)[1].tolist()
    [1, 0]
    """
    lim = float(radius) * (1.0 + _SLACK) + _SLACK
    return _near_rows(ptr, nbr, np.ascontiguousarray(xt, dtype=float), lim * lim)


def csr_rows(ci: NDArray[np.intp], cj: NDArray[np.intp], n: int) -> tuple[Index, Index]:
    """Every follower's candidates from the pair list ``(ci, cj)``, row by row in pair order.

    Examples
    --------
    >>> ptr, nbr = csr_rows(np.array([1, 0]), np.array([2, 2]), 3)
    >>> ptr.tolist(), nbr.tolist()  # 2's row: pair 0 (with 1), then pair 1 (with 0)
    ([0, 1, 2, 4], [2, 2, 1, 0])
    """
    return neighbour_csr(np.asarray(ci, dtype=np.int64), np.asarray(cj, dtype=np.int64), int(n))


@_jit
def _grid(centers, h):
    """A uniform grid of cell ``h`` over the centres' box: ``(lo, shape, start, order)``,
    the obstacles of cell ``c`` being ``order[start[c]:start[c + 1]]``, ascending."""
    m, d = centers.shape
    lo = np.empty(d)
    shape = np.empty(d, dtype=np.int64)
    for a in range(d):
        lo[a] = centers[:, a].min()
        shape[a] = int((centers[:, a].max() - lo[a]) / h) + 1
    cell = np.empty(m, dtype=np.int64)
    for k in range(m):
        c = 0
        for a in range(d):
            c = c * shape[a] + min(int((centers[k, a] - lo[a]) / h), shape[a] - 1)
        cell[k] = c
    start = np.zeros(int(np.prod(shape)) + 1, dtype=np.int64)
    for k in range(m):
        start[cell[k] + 1] += 1
    for c in range(start.shape[0] - 1):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for k in range(m):  # ascending k within a cell
        order[fill[cell[k]]] = k
        fill[cell[k]] += 1
    return lo, shape, start, order


@_jit
def _visit(xt, p, centers, lim2, lo, shape, start, order, h, base, out, at):
    """The obstacles of follower ``p`` within ``sqrt(lim2_k)``: counted (``out`` empty) or
    written to ``out[at:]``, ascending; returns the count. ``base``: a ``(d,)`` scratch."""
    d = centers.shape[1]
    for a in range(d):
        u = (xt[a, p] - lo[a]) / h
        if not abs(u) < 1e15:  # far away (or not a number): no cell near
            return 0
        base[a] = int(math.floor(u))  # noqa: RUF046 (numba: an int64)
    count = 0
    for t in range(3**d):  # the 3^d cells around the follower's
        c, r, div, ok = 0, t, 3 ** (d - 1), True
        for a in range(d):
            ca = base[a] + (r // div) % 3 - 1
            div //= 3
            if ca < 0 or ca >= shape[a]:
                ok = False
                break
            c = c * shape[a] + ca
        if not ok:
            continue
        for s in range(start[c], start[c + 1]):
            k = order[s]
            s2 = 0.0
            for a in range(d):
                u = xt[a, p] - centers[k, a]
                s2 += u * u
            if s2 <= lim2[k]:
                if out.shape[0]:
                    out[at + count] = k
                count += 1
    if out.shape[0] and count > 1:  # the cells come in no particular order: sort the row
        out[at : at + count].sort()
    return count


@_jit
def _obstacle_rows(xt, centers, lim2, h):
    n = xt.shape[1]
    lo, shape, start, order = _grid(centers, h)
    none = np.empty(0, dtype=np.int64)
    base = np.empty(centers.shape[1], dtype=np.int64)
    optr = np.zeros(n + 1, dtype=np.int64)
    for p in range(n):
        got = _visit(xt, p, centers, lim2, lo, shape, start, order, h, base, none, 0)
        optr[p + 1] = optr[p] + got
    oidx = np.empty(optr[n], dtype=np.int64)
    for p in range(n):
        _visit(xt, p, centers, lim2, lo, shape, start, order, h, base, oidx, optr[p])
    return optr, oidx


def obstacle_lists(xt: Array, centers: Array, reach2: Array, margin: float) -> tuple[Index, Index]:
    """Every follower's obstacles whose centre is within ``sqrt(reach2_k) + margin``.

    ``xt`` is ``(d, N)`` (axis-major), ``centers`` ``(M, d)``, ``reach2`` ``(M,)`` the
    squared centre distances within which each obstacle acts. Returns the rows
    ``(optr, oidx)`` (ascending obstacle indices).

    Examples
    --------
    >>> optr, oidx = obstacle_lists(np.array([[0.0, 10.0], [0.0, 0.0]]),
    ...                                np.array([[1.0, 0.0], [30.0, 0.0]]), np.array([4.0, 4.0]), 0.5)
    >>> optr.tolist(), oidx.tolist()  # follower 0 sees obstacle 0; follower 1 none
    ([0, 1, 1], [0])
    """  # noqa: E501
    lim = np.sqrt(np.asarray(reach2, dtype=float)) + float(margin)
    lim = lim * (1.0 + _SLACK) + _SLACK
    h = float(lim.max())
    if not math.isfinite(h) or h <= 0.0:
        raise ValueError(f"obstacle_lists: the reach must be finite and positive, got {h}")
    c = np.ascontiguousarray(centers, dtype=float)
    span = c.max(axis=0) - c.min(axis=0)
    cells = np.prod(np.floor(span / h) + 1.0)
    if cells > 8.0 * len(c) + 64.0:  # a sparse field: larger cells, a bounded grid
        h = max(h, float(span.max()) / max(1.0, (8.0 * len(c)) ** (1.0 / c.shape[1])))
    return _obstacle_rows(np.ascontiguousarray(xt, dtype=float), c, lim * lim, h)


def clearance_pairs(xt: Array, centers: Array, radii: Array, margin: float) -> tuple[Index, Index]:
    """The (follower, obstacle) pairs that can hold the group's clearance after every follower
    moved at most ``margin``: those whose surface distance is within ``C + 2 margin``, ``C``
    the clearance now (each pair's distance changes by at most ``margin``, so the nearest pair
    then was within ``C + 2 margin`` now). Found with a KD-tree of the followers (the nearest
    follower of each obstacle, then each obstacle's ball). Returns ``(followers, obstacles)``,
    ascending by obstacle.

    Examples
    --------
    >>> p, k = clearance_pairs(np.array([[0.0, 20.0], [0.0, 0.0]]),
    ...                        np.array([[3.0, 0.0], [0.0, 3.5], [40.0, 0.0]]),
    ...                        np.array([1.0, 1.0, 1.0]), 0.5)
    >>> p.tolist(), k.tolist()  # follower 0 is 2 and 2.5 from the first two surfaces
    ([0, 0], [0, 1])
    """
    pts = np.ascontiguousarray(np.asarray(xt, dtype=float).T)
    c, r = np.asarray(centers, dtype=float), np.asarray(radii, dtype=float)
    tree = build_tree(pts)
    dist, _ = tree.query(c, k=1)
    lim = float(np.min(dist - r)) + 2.0 * float(margin)
    lim += _SLACK * (1.0 + abs(lim))
    balls = tree.query_ball_point(c, r + lim)
    counts = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(balls))
    followers = np.fromiter((q for b in balls for q in sorted(b)), np.int64, int(counts.sum()))
    return followers, np.repeat(np.arange(len(c), dtype=np.int64), counts)


def build_adjacency(
    ci: NDArray[np.intp],
    cj: NDArray[np.intp],
    xt: Array,
    centers: Array,
    radii: Array,
    reach2: Array,
    margin: float,
    filter_reach: float = math.inf,
) -> Adjacency:
    """The :class:`Adjacency` of the pair list ``(ci, cj)`` of the ``(d, N)`` positions
    ``xt``, with the obstacles' lists valid while no follower moves more than ``margin``.

    ``centers`` ``(M, d)``, ``radii`` ``(M,)``, ``reach2`` ``(M,)`` are the obstacles as the
    closed loop reads them (``RateConstants``); with no obstacle the lists are empty.
    ``filter_reach``: the CBF filter's pair reach (``leadfollow.consensus.kernels.filter_reach``)
    for its cut rows ``fptr``, ``fnbr``; ``inf`` (no filter): none, zero-size.

    Examples
    --------
    >>> adj = build_adjacency(np.array([0]), np.array([1]), np.array([[0.0, 3.0], [0.0, 0.0]]),
    ...                       np.array([[0.0, 20.0]]), np.array([1.0]), np.array([9.0]), 0.5)
    >>> adj.optr.tolist(), adj.cfol.tolist()  # nobody within reach; both can be the nearest
    ([0, 0, 0], [0, 1])
    """
    n = xt.shape[1]
    ptr, nbr = csr_rows(ci, cj, n)
    e = np.zeros(0, dtype=np.int64)
    fptr, fnbr = e, e
    if math.isfinite(filter_reach):
        fptr, fnbr = near_rows(ptr, nbr, xt, filter_reach + 2.0 * margin)
    if len(radii) == 0:
        z = np.zeros(n + 1, dtype=np.int64)
        return Adjacency(ptr, nbr, z, e, e, e, fptr, fnbr)  # (no obstacle: empty lists)
    optr, oidx = obstacle_lists(xt, centers, reach2, margin)
    cfol, cobs = clearance_pairs(xt, centers, radii, margin)
    return Adjacency(ptr, nbr, optr, oidx, cfol, cobs, fptr, fnbr)
