"""Compiled (numba) kernels for many agents: cell-list neighbour pairs and the fused closed loop.

These are the large-``N`` counterparts of the vectorised NumPy laws in
``leadfollow.consensus.laws`` and of the KD-tree queries in ``leadfollow.consensus.neighbors``:
the ``numba`` backend of ``leadfollow.consensus.protocol`` and of the ``auto`` methods of
``leadfollow.consensus.neighbors``, chosen from
``leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`` points on
(:func:`leadfollow.consensus.backend.kernels_for`). They compute the same quantities with the
same formulas (same clamps, same cut-off tests) in a few passes, without temporaries:

* :func:`cell_pairs` — every pair within ``r`` from a uniform grid of cells of side ``>= r``
  (counting sort of the points by cell, then each cell against itself and the half of its
  3^d - 1 neighbours that come after it, as contiguous ranges of the sorted points),
  ``O(N)`` for bounded density instead of the KD-tree's ``O(N log N)``; about 3.5x faster than
  ``cKDTree`` build + ``query_pairs`` at 10^4 points (and the tree itself when the grid would
  be too sparse: far outliers);
* :func:`edge_sums` — the edge part of the consensus error, ``sum_j a_ij (x_i - x_j)``, and the
  inter-agent repulsion ``u_b`` (eqs. 7 and 9) over candidate edges, keeping only the edges within
  ``rho`` (the distance filter of a Verlet list) in the same loop;
* :func:`closed_loop_into` — the whole closed loop of ``leadfollow.consensus.protocol``
  (follower law, eq. 11, and leader law, eq. 12): the edge pass, then over the agents the
  leader links, the controller output and derivative (eq. 4), and the dense obstacle
  repulsion (eqs. 8 and 10), written straight into the caller's output blocks;
* :func:`closed_loop_rate` — the same fused closed loop as a compiled function that other
  compiled code calls (``leadfollow.sim.stepper``'s many-steps loop), with its constants packed
  once by :func:`rate_constants`;
* :func:`max_displacement` — the Verlet list's staleness test.

Layout: the kernels read positions *axis-major*, ``xt`` of shape ``(d, N)`` C-contiguous (what
``leadfollow.sim.dynamics.State`` stores); the public wrappers take the usual ``(N, d)`` arrays
and transpose them (free for a transposed view of an axis-major block, one copy otherwise), and
return ``(N, d)`` views of axis-major results. ``d`` is 2 or 3, from the data. The kernels are
specialised on ``d`` and on the controller order ``nc`` (passed as the length of a tuple, a
compile-time constant, so that the short axis and controller loops unroll: about 10x faster
than run-time bounds), hence compiled once per (d, nc) in use.

Memory: every array a kernel fills is allocated by NumPy in the wrapper (visible to
``tracemalloc``); the kernels themselves allocate two length-``d`` scratch vectors.

Determinism: every loop runs in a fixed order (edges in their given order, agents and
obstacles by index, cells by flat index), single-threaded and without ``fastmath``, so equal
inputs give bitwise-equal outputs, in every process. Sums are accumulated edge by edge, not by
:func:`numpy.bincount` per endpoint, so results differ from the NumPy laws in the last bits
(relative 1e-15 or so), never in which terms are included.

Compilation: ``@njit(cache=True)``. The first call of each kernel in a process loads its
machine code from the cache beside this file (``__pycache__``; numba falls back to its
per-user cache directory when that is not writable, and this module to no caching, with one
``RuntimeWarning``, when neither is; ``NUMBA_CACHE_DIR`` chooses another place). Measured here:
importing numba about 0.3 s; loading all the kernels about 0.5 s; compiling them (cold cache,
after an edit of this file) about 2 s for the cell list and 2 s for the closed loop, per
dimension and controller order. That is why the callers import this module lazily, only for
large groups.

Examples
--------
>>> import numpy as np
>>> x = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
>>> i, j = cell_pairs(x, 1.5)
>>> list(zip(i.tolist(), j.tolist()))
[(0, 1)]
>>> e, ub = edge_sums(x, i, j, rho=1.5, mu_b=1.0, d_b=2.0)
>>> e.tolist(), ub.tolist()  # (1/1 - 1/2) / 1 = 0.5, pushing the two apart
([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0]], [[-0.5, 0.0], [0.5, 0.0], [0.0, 0.0]])
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np
from leadfollow.consensus.adjacency import Adjacency, empty_adjacency
from leadfollow.consensus.cbf import filter_pairs, filter_rows, pair_reach
from leadfollow.consensus.jit import jit as _jit
from leadfollow.consensus.jit import threaded as _threaded
from leadfollow.consensus.numerics import LEADER_INFO, MIN_DISTANCE_FRACTION, SAFETY, build_tree
from leadfollow.consensus.unicycle import lookahead_rate_kernel
from numpy.typing import NDArray

__all__ = [
    "RateConstants",
    "cell_pairs",
    "cell_pairs_t",
    "closed_loop_into",
    "closed_loop_rate",
    "edge_sums",
    "filter_reach",
    "leader_velocity",
    "max_displacement",
    "max_displacement_t",
    "obstacle_reach2",
    "rate_constants",
    "relay_rows_kernel",
]

#: Largest number of cells of the grid, as a multiple of the number of points, or at least
#: ``_MIN_CELLS``: beyond, :func:`cell_pairs` uses a KD-tree (memory stays O(n)).
_CELLS_PER_POINT = 32
_MIN_CELLS = 4096

Array = NDArray[np.float64]

#: ``RateConstants.leader_info`` codes: indices into ``LEADER_INFO`` (direct, observer, relay).
_OBSERVER, _RELAY = LEADER_INFO.index("observer"), LEADER_INFO.index("relay")
#: ``RateConstants.safety`` codes: indices into ``SAFETY`` (apf, cbf, apf+cbf).
_CBF = SAFETY.index("cbf")


# The grid is always indexed as 3-D, (g0, g1, g2) with g2 the fastest (2-D points use g1, g2
# and g0 = 0), so that the cells of one row (g0, g1) are contiguous in the sorted order. Half
# of the 3 x 3 x 3 stencil is then five contiguous ranges: the cell's own row from the cell on
# (g2 and g2 + 1), and the rows (0, +1), (+1, -1), (+1, 0), (+1, +1) each over g2 - 1 .. g2 + 1;
# every unordered pair of neighbouring cells is visited once.
_ROWS = np.array([(0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64)


def _cell_ranges(c, shape, start, rows, lo_k, hi_k):
    """Fill the candidate ranges of cell ``c``; range 0 is its own row (ends only)."""
    n0, n1, n2 = shape[0], shape[1], shape[2]
    g2 = c % n2
    g1 = (c // n2) % n1
    g0 = c // (n1 * n2)
    z0 = max(g2 - 1, 0)
    z1 = min(g2 + 1, n2 - 1)
    lo_k[0] = start[c + 1]
    hi_k[0] = start[(g0 * n1 + g1) * n2 + z1 + 1]
    cnt = 1
    for k in range(rows.shape[0]):
        r0 = g0 + rows[k, 0]
        r1 = g1 + rows[k, 1]
        if r0 < n0 and 0 <= r1 < n1:
            base = (r0 * n1 + r1) * n2
            lo_k[cnt] = start[base + z0]
            hi_k[cnt] = start[base + z1 + 1]
            cnt += 1
    return cnt


_cell_ranges = numba.njit(inline="always", cache=False)(_cell_ranges)  # inlined: not cached


@_jit
def _cell_sort(pt, lo, inv_cell, shape, rows, cid, start, order, ps, dtag):
    """Counting sort of the points by cell; returns the number of candidate pairs."""
    d = len(dtag)  # a compile-time constant: one specialisation per dimension, axis loops unroll
    n = pt.shape[1]
    ncell = shape[0] * shape[1] * shape[2]
    for p in range(n):
        c = 0
        for a in range(d):
            g = int((pt[a, p] - lo[a]) * inv_cell)
            c = c * shape[3 - d + a] + min(max(g, 0), shape[3 - d + a] - 1)
        cid[p] = c
    for c in range(ncell + 1):
        start[c] = 0
    for p in range(n):
        start[cid[p] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    for p in range(n):  # stable: the points of a cell stay in index order
        order[start[cid[p]]] = p
        start[cid[p]] += 1
    for c in range(ncell, 0, -1):  # the loop above shifted the starts by one cell
        start[c] = start[c - 1]
    start[0] = 0
    for u in range(n):  # coordinates in cell order: the pair loops read them contiguously
        for a in range(d):
            ps[a, u] = pt[a, order[u]]
    lo_k = np.empty(5, np.int64)
    hi_k = np.empty(5, np.int64)
    bound = 0
    for c in range(ncell):
        cnt = start[c + 1] - start[c]
        if cnt == 0:
            continue
        nr = _cell_ranges(c, shape, start, rows, lo_k, hi_k)
        bound += cnt * (cnt - 1) // 2
        for k in range(nr):
            bound += cnt * (hi_k[k] - lo_k[k])
    return bound


@_jit
def _cell_fill(ps, order, start, shape, rows, r2, oi, oj, dtag):
    """Write the pairs within ``sqrt(r2)`` (cell by cell); returns their number."""
    d = len(dtag)
    lo_k = np.empty(5, np.int64)
    hi_k = np.empty(5, np.int64)
    m = 0
    for c in range(shape[0] * shape[1] * shape[2]):
        s0, s1 = start[c], start[c + 1]
        if s0 == s1:
            continue
        nr = _cell_ranges(c, shape, start, rows, lo_k, hi_k)
        for u in range(s0, s1):
            p = order[u]
            for k in range(nr):
                for v in range(u + 1 if k == 0 else lo_k[k], hi_k[k]):
                    d2 = 0.0
                    for a in range(d):
                        t = ps[a, u] - ps[a, v]
                        d2 += t * t
                    q = order[v]  # branch-free: always write, keep if within r
                    oi[m] = min(p, q)
                    oj[m] = max(p, q)
                    m += d2 <= r2
    return m


def cell_pairs_t(pt: Array, r: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """:func:`cell_pairs` of axis-major points ``pt`` (d, n); no validation (hot path).

    ``pt`` must be finite (a non-finite coordinate raises ``ValueError``). Pairs come grouped
    by cell (deterministic, unspecified order), each once, with ``i < j``. All memory is
    allocated here with NumPy (the kernels only fill it): ``O(n)`` scratch plus the candidate
    pairs of neighbouring cells (about 3x the result in 2-D). When the grid of cells of side
    ``r`` over the points' bounding box would have more than ``max(4096, 32 n)`` cells (very
    sparse or spread-out points, e.g. one far outlier), the pairs come from a KD-tree instead
    (:func:`leadfollow.consensus.numerics.build_tree`), still deterministic and exact.
    """
    pt = np.ascontiguousarray(pt, dtype=np.float64)
    d, n = pt.shape
    if n < 2:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    lo = pt.min(axis=1)
    hi = pt.max(axis=1)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("cell_pairs: points must be finite")
    # cells slightly larger than r, so that a pair within r is never two cells apart
    # through rounding
    cell = float(r) * (1.0 + 1e-6)
    counts = np.floor((hi - lo) / cell) + 1.0
    if not float(np.prod(counts)) <= max(_MIN_CELLS, _CELLS_PER_POINT * n):
        # sparse or spread-out points (one far outlier is enough): a dense grid would be
        # mostly empty, a coarser one would make O(n^2) candidates; the tree is exact here
        ij = build_tree(np.ascontiguousarray(pt.T)).query_pairs(r, output_type="ndarray")
        return np.ascontiguousarray(ij[:, 0]), np.ascontiguousarray(ij[:, 1])
    shape = np.ones(3, np.int64)
    shape[3 - d :] = counts.astype(np.int64)
    tag = (0,) * d
    cid = np.empty(n, np.int64)
    start = np.empty(int(np.prod(shape)) + 1, np.int64)
    order = np.empty(n, np.int64)
    ps = np.empty((d, n))
    bound = _cell_sort(pt, lo, 1.0 / cell, shape, _ROWS, cid, start, order, ps, tag)
    oi = np.empty(bound, np.intp)
    oj = np.empty(bound, np.intp)
    m = _cell_fill(ps, order, start, shape, _ROWS, float(r) * float(r), oi, oj, tag)
    return oi[:m].copy(), oj[:m].copy()


def cell_pairs(points: Array, r: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """All pairs of points at distance ``<= r`` from a cell list, as ``(i, j)``, ``i < j``.

    Parameters
    ----------
    points : ndarray, shape (n, d)
        Finite coordinates (not checked beyond that: see
        ``leadfollow.consensus.neighbors.radius_pairs``
        for the validated entry point).
    r : float
        Positive radius.

    Returns
    -------
    i, j : ndarray of intp
        Deterministic order (grouped by cell); the same *set* as a KD-tree ``query_pairs(r)``
        up to the rounding of distances equal to ``r``.

    Examples
    --------
    >>> i, j = cell_pairs(np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 3.0, 0.0]]), 2.0)
    >>> sorted(zip(i.tolist(), j.tolist()))
    [(0, 1), (1, 2)]
    """
    return cell_pairs_t(np.asarray(points, dtype=np.float64).T, r)


@_jit
def _max_disp2_kernel(xt, rt):
    d, n = xt.shape
    best = 0.0
    for p in range(n):
        s = 0.0
        for a in range(d):
            t = xt[a, p] - rt[a, p]
            s += t * t
        if not s <= best:  # also takes NaN, which then stays
            if s != s:
                return s
            best = s
    return best


def max_displacement_t(xt: Array, rt: Array) -> float:
    """:func:`max_displacement` of axis-major arrays (d, n); NaN if any coordinate is NaN."""
    xt = np.ascontiguousarray(xt, dtype=np.float64)
    rt = np.ascontiguousarray(rt, dtype=np.float64)
    return math.sqrt(_max_disp2_kernel(xt, rt))


def max_displacement(points: Array, reference: Array) -> float:
    """Largest Euclidean distance between corresponding rows of two ``(n, d)`` arrays.

    Equal, bitwise, to the NumPy per-axis sum of squares (same operation order).

    Examples
    --------
    >>> max_displacement(np.array([[0.0, 0.0], [3.0, 4.0]]), np.zeros((2, 2)))
    5.0
    """
    return max_displacement_t(np.asarray(points).T, np.asarray(reference).T)


@numba.njit(inline="always", cache=False)
def _repulsion(delta, mu, inv_cutoff, dmin):
    """``mu (1/delta - 1/cutoff) / delta`` with ``delta`` clamped below at ``dmin``: the one
    compiled repulsion magnitude (eqs. 7-10; the caller tests the cut-off), the counterpart of
    ``leadfollow.consensus.laws.repulsion_magnitude`` (same operations in the same order)."""
    de = max(delta, dmin)
    return (1.0 / de - inv_cutoff) / de * mu


@_jit
def _edge_pass(xt, ot, ci, cj, rho2, db2, mu_b, inv_db, dmin_b, e, ub, dtag):
    """Consensus differences and pair repulsion over the candidate pairs; returns the smallest
    squared distance of a candidate pair (inf without pairs): the step loop's nearest pair."""
    d = len(dtag)
    best2 = math.inf
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        d2 = 0.0
        for a in range(d):
            t = xt[a, p] - xt[a, q]
            d2 += t * t
        best2 = min(best2, d2)
        # a_ij = 0 beyond rho: the difference is masked (branch-free; most candidates are
        # edges, but which ones is unpredictable), and there is no repulsion either
        w = 1.0 if d2 <= rho2 else 0.0
        for a in range(d):  # consensus on x - delta (ot: the offsets, zeros for the paper)
            t = ((xt[a, p] - xt[a, q]) - (ot[a, p] - ot[a, q])) * w
            e[a, p] += t
            e[a, q] -= t
        if d2 <= db2 and d2 <= rho2 and d2 > 0.0:  # eqs. (7), (9), rare: a branch
            dist = math.sqrt(d2)
            scale = _repulsion(dist, mu_b, inv_db, dmin_b) / dist
            for a in range(d):
                f = (xt[a, p] - xt[a, q]) * scale
                ub[a, p] += f
                ub[a, q] -= f
    return best2


@numba.njit(inline="always", cache=False)
def _obstacle_magnitude(s, radius, reach2, surface, d_c, mu_c, inv_dc, dmin_c):
    """``(|u_c|, distance)`` of one obstacle at squared centre distance ``s`` (eqs. 8, 10);
    ``(0, 0)`` beyond its reach."""
    if not s <= reach2:
        return 0.0, 0.0
    dist = math.sqrt(s)
    delta = dist - radius if surface else dist
    if delta > d_c:
        return 0.0, 0.0
    return _repulsion(delta, mu_c, inv_dc, dmin_c), dist


@numba.njit(inline="always", cache=False)
def _obstacle_add(pos, c, acc):
    """Add the repulsion of every obstacle of ``c`` within reach of ``pos`` to ``acc`` (eqs. 8,
    10), in ascending obstacle order."""
    d = len(c.dim_tag)
    for k in range(c.centers.shape[0]):
        s = 0.0
        for a in range(d):
            t = pos[a] - c.centers[k, a]
            s += t * t
        mag, dist = _obstacle_magnitude(
            s, c.radii[k], c.reach2[k], c.surface, c.d_c, c.mu_c, c.inv_dc, c.dmin_c
        )
        if dist > 0.0:
            scale = mag / dist
            for a in range(d):
                acc[a] += (pos[a] - c.centers[k, a]) * scale
        elif mag > 0.0:  # at the centre the normal is undefined: push along axis 0
            acc[0] += mag


# The passes of the closed loop. Separate passes, each with loop-invariant branches only (LLVM
# unswitches and vectorises them; one fused per-agent loop is 3x slower), inlined into
# _closed_loop_kernel. ``d`` and ``nc`` are compile-time constants (tuple lengths): the small
# loops unroll, which makes the agent passes about 10x faster than with run-time bounds.


@numba.njit(inline="always", cache=False)
def _leader_links(xt, x0, ot, c, e, out_xt):
    """``e_i += a_i0 (x_i - delta_i - x0)``, and eq. (7) over ``j = 0`` with leader repulsion."""
    d = len(c.dim_tag)
    for p in range(xt.shape[1]):
        l2 = 0.0
        for a in range(d):
            t = xt[a, p] - x0[a]
            l2 += t * t
        if l2 <= c.rho2:
            for a in range(d):
                e[a, p] += (xt[a, p] - ot[a, p]) - x0[a]
        if c.leader_repulsion and l2 <= c.db2 and l2 <= c.rho2 and l2 > 0.0:
            dist = math.sqrt(l2)
            scale = _repulsion(dist, c.mu_b, c.inv_db, c.dmin_b) / dist
            for a in range(d):
                out_xt[a, p] += (xt[a, p] - x0[a]) * scale


@numba.njit(inline="always", cache=False)
def _wall_pass(xt, c, out_xt):
    """The box faces as obstacle surfaces (eqs. 8, 10), each face on its own."""
    for a in range(len(c.dim_tag)):
        for p in range(xt.shape[1]):
            lo = xt[a, p] - c.wall_lo[a]
            if lo <= c.d_c:
                out_xt[a, p] += _repulsion(lo, c.mu_c, c.inv_dc, c.dmin_c)
            hi = c.wall_hi[a] - xt[a, p]
            if hi <= c.d_c:
                out_xt[a, p] -= _repulsion(hi, c.mu_c, c.inv_dc, c.dmin_c)


@numba.njit(inline="always", cache=False)
def _controller_pass(zt, c, e, out_xt, out_zt):
    """Eq. (4): ``dx/dt = -k (C z + D e) + (what out_xt holds)``, ``dz/dt = A z + B e``."""
    nc = len(c.order_tag)
    for a in range(len(c.dim_tag)):
        for p in range(zt.shape[2]):
            y = 0.0
            for r in range(nc):
                if c.c_vec[r] != 0.0:
                    y += c.c_vec[r] * zt[r, a, p]
            if c.d_gain != 0.0:
                y += c.d_gain * e[a, p]
            v = y * -c.k
            v += out_xt[a, p]
            out_xt[a, p] = v
        for r in range(nc):
            for p in range(zt.shape[2]):
                s = 0.0
                for q in range(nc):
                    s += c.a_mat[r, q] * zt[q, a, p]
                if c.b_vec[r] != 0.0:
                    s += c.b_vec[r] * e[a, p]
                out_zt[r, a, p] = s


@numba.njit(inline="always", cache=False)
def _obstacle_pass(xt, c, out_xt, pos, uc):
    """``+ u_c`` for every follower, summed over the obstacles first (eqs. 8, 10)."""
    d = len(c.dim_tag)
    for p in range(xt.shape[1]):
        for a in range(d):
            pos[a] = xt[a, p]
            uc[a] = 0.0
        _obstacle_add(pos, c, uc)
        for a in range(d):
            out_xt[a, p] += uc[a]


@_threaded
def _edge_rows(xt, ot, ptr, nbr, rho2, db2, mu_b, inv_db, dmin_b, e, ub, best, dtag, offs):
    """:func:`_edge_pass` follower by follower over the CSR rows (threaded): ``e`` and ``ub``
    are written (not added to), ``best[p]`` gets row ``p``'s smallest squared distance. Rows in
    the pair list's order give :func:`_edge_pass`'s sums bit for bit
    (``leadfollow.consensus.adjacency``). ``dtag`` is a zero-size array of ``d`` dimensions
    (a threaded pass takes no tuple): ``d`` is a compile-time constant, 2 or 3. ``offs``
    False: the offsets are zeros and are not read (``t - (0 - 0)`` is ``t``, exactly)."""
    for p in numba.prange(xt.shape[1]):
        three = dtag.ndim == 3
        x0, x1, x2 = xt[0, p], xt[1, p], xt[2, p] if three else 0.0
        o0, o1, o2 = ot[0, p], ot[1, p], ot[2, p] if three else 0.0
        e0 = e1 = e2 = u0 = u1 = u2 = 0.0
        b2 = math.inf
        for r in range(ptr[p], ptr[p + 1]):
            q = nbr[r]
            t0, t1 = x0 - xt[0, q], x1 - xt[1, q]
            t2 = x2 - xt[2, q] if three else 0.0
            d2 = t0 * t0
            d2 += t1 * t1
            if three:
                d2 += t2 * t2
            b2 = min(b2, d2)
            w = 1.0 if d2 <= rho2 else 0.0
            if offs:
                e0 += (t0 - (o0 - ot[0, q])) * w
                e1 += (t1 - (o1 - ot[1, q])) * w
                if three:
                    e2 += (t2 - (o2 - ot[2, q])) * w
            else:
                e0 += t0 * w
                e1 += t1 * w
                if three:
                    e2 += t2 * w
            if d2 <= db2 and d2 <= rho2 and d2 > 0.0:
                dist = math.sqrt(d2)
                scale = _repulsion(dist, mu_b, inv_db, dmin_b) / dist
                u0 += t0 * scale
                u1 += t1 * scale
                if three:
                    u2 += t2 * scale
        e[0, p], e[1, p], ub[0, p], ub[1, p] = e0, e1, u0, u1
        if three:
            e[2, p], ub[2, p] = e2, u2
        best[p] = b2


@_threaded
def _obstacle_rows(
    xt, optr, oidx, centers, radii, reach2, surface, d_c, mu_c, inv_dc, dmin_c, out_xt, dtag
):  # fmt: skip
    """:func:`_obstacle_pass` over each follower's listed obstacles (threaded): the listed
    obstacles, ascending, hold every one within reach, so the sums are the dense loop's bit for
    bit (``dtag`` as in :func:`_edge_rows`)."""
    for p in numba.prange(xt.shape[1]):
        three = dtag.ndim == 3
        x0, x1, x2 = xt[0, p], xt[1, p], xt[2, p] if three else 0.0
        a0 = a1 = a2 = 0.0
        for r in range(optr[p], optr[p + 1]):
            k = oidx[r]
            t0, t1 = x0 - centers[k, 0], x1 - centers[k, 1]
            t2 = x2 - centers[k, 2] if three else 0.0
            s = t0 * t0
            s += t1 * t1
            if three:
                s += t2 * t2
            mag, dist = _obstacle_magnitude(
                s, radii[k], reach2[k], surface, d_c, mu_c, inv_dc, dmin_c
            )
            if dist > 0.0:
                scale = mag / dist
                a0 += t0 * scale
                a1 += t1 * scale
                if three:
                    a2 += t2 * scale
            elif mag > 0.0:  # at the centre: along axis 0, as the dense loop
                a0 += mag
        out_xt[0, p] += a0
        out_xt[1, p] += a1
        if three:
            out_xt[2, p] += a2


@_threaded
def relay_rows_kernel(
    stamp, px0t, pu0t, xt, x0, u0, t, ptr, nbr, rho2, out_stamp, out_x0t, out_u0t
):
    """One relay round (``leadfollow.consensus.leader_info``'s compiled
    ``relay_round_into``) follower by follower over the CSR rows, threaded: each follower meets
    its neighbours in the pair list's order, so it keeps the same packet (the first newest)
    as the pair pass, bit for bit. The outputs must not alias the inputs."""
    d, n = xt.shape
    for p in numba.prange(n):
        best = stamp[p]
        take = -1  # its own packet
        for r in range(ptr[p], ptr[p + 1]):
            q = nbr[r]
            d2 = 0.0
            for a in range(d):
                s = xt[a, p] - xt[a, q]
                d2 += s * s
            if d2 <= rho2 and stamp[q] > best:
                best = stamp[q]
                take = q
        l2 = 0.0
        for a in range(d):
            s = xt[a, p] - x0[a]
            l2 += s * s
        if l2 <= rho2:
            out_stamp[p] = t
            for a in range(d):
                out_x0t[a, p] = x0[a]
                out_u0t[a, p] = u0[a]
        else:
            out_stamp[p] = best
            for a in range(d):
                if take < 0:
                    out_x0t[a, p] = px0t[a, p]
                    out_u0t[a, p] = pu0t[a, p]
                else:
                    out_x0t[a, p] = px0t[a, take]
                    out_u0t[a, p] = pu0t[a, take]


#: followers per block of the threaded controller pass (its inner loops vectorise)
_BLOCK = 512


@_threaded
def _controller_rows(zt, a_mat, b_vec, c_vec, d_gain, k, e, out_xt, out_zt, dtag, otag):
    """:func:`_controller_pass`, threaded over blocks of followers: in each block the loops of
    :func:`_controller_pass` in its order, so every entry gets the same operations (``dtag``
    as in :func:`_edge_rows`, ``otag`` zero-size of ``nc`` dimensions: the controller order as
    a type)."""
    n = zt.shape[2]
    for blk in numba.prange((n + _BLOCK - 1) // _BLOCK):
        nc, lo, hi = otag.ndim, blk * _BLOCK, min(n, (blk + 1) * _BLOCK)
        for a in range(dtag.ndim):
            for p in range(lo, hi):
                y = 0.0
                for r in range(nc):
                    if c_vec[r] != 0.0:
                        y += c_vec[r] * zt[r, a, p]
                if d_gain != 0.0:
                    y += d_gain * e[a, p]
                v = y * -k
                v += out_xt[a, p]
                out_xt[a, p] = v
            for r in range(nc):
                for p in range(lo, hi):
                    s = 0.0
                    for q in range(nc):
                        s += a_mat[r, q] * zt[q, a, p]
                    if b_vec[r] != 0.0:
                        s += b_vec[r] * e[a, p]
                    out_zt[r, a, p] = s


@numba.njit(inline="always", cache=False)
def _leader_rate(x0, target, c, out_x0, uc):
    """Eq. (12): ``gamma (gain (target - x0) + u_c,0)``, plus the caller's ``leader_force``."""
    d = len(c.dim_tag)
    for a in range(d):
        uc[a] = 0.0
    _obstacle_add(x0, c, uc)
    for a in range(d):
        u = (target[a] - x0[a]) * c.leader_gain
        u += uc[a]
        u += c.leader_force[a]
        out_x0[a] = u * c.gamma


@numba.njit(inline="always", cache=False)
def _pair_d2(xt, p, q, dim_tag):
    """``|x_p - x_q|^2`` of two followers (axis-major ``xt``), summed axis by axis."""
    d2 = 0.0
    for a in range(len(dim_tag)):
        t = xt[a, p] - xt[a, q]
        d2 += t * t
    return d2


@numba.njit(inline="always", cache=False)
def _leader_d2(xt, x0, p, dim_tag):
    """``|x_p - x_0|^2`` of follower ``p`` and the leader, summed axis by axis."""
    l2 = 0.0
    for a in range(len(dim_tag)):
        t = xt[a, p] - x0[a]
        l2 += t * t
    return l2


@numba.njit(inline="always", cache=False)
def _relay_links(xt, x0, ot, c, lt, rpin, e, out_xt):
    """Relay mode's leader term: ``e_i += pinned_i (x_i - delta_i - x0_hat_i)`` (``lt[0]`` holds
    ``x0_hat``), and eq. (7) over ``j = 0`` on the real leader as in :func:`_leader_links`."""
    d = len(c.dim_tag)
    for p in range(xt.shape[1]):
        if rpin[p] != 0.0:
            for a in range(d):
                e[a, p] += (xt[a, p] - ot[a, p]) - lt[0, a, p]
        if c.leader_repulsion:
            l2 = _leader_d2(xt, x0, p, c.dim_tag)
            if l2 <= c.db2 and l2 <= c.rho2 and l2 > 0.0:
                dist = math.sqrt(l2)
                scale = _repulsion(dist, c.mu_b, c.inv_db, c.dmin_b) / dist
                for a in range(d):
                    out_xt[a, p] += (xt[a, p] - x0[a]) * scale


@numba.njit(inline="always", cache=False)
def _observer_pass(xt, x0, ci, cj, c, own, far, u0, lt, out_xt, out_lt):
    """Observer mode: ``dx_i/dt += v_i`` (the feed-forward, ``lt[0]``: the current ``v``) and
    the estimate's rate ``dv_i/dt = -gamma_v [sum_j a_ij (s_i - w_j) + a_i0 (s_i - u_0)]``
    (``leadfollow.consensus.leader_info``). Without a delay ``s = w = v`` (``own``, ``far``)
    and ``u0`` the leader's velocity of this stage; with one ``w = v(t - tau)``, ``u0`` the
    leader's at ``t - tau`` and ``s = v(t - tau)`` ("all") or ``v(t)`` ("neighbors")."""
    d, n = len(c.dim_tag), xt.shape[1]
    for a in range(d):
        for p in range(n):
            out_lt[0, a, p] = 0.0
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        if _pair_d2(xt, p, q, c.dim_tag) <= c.rho2:
            for a in range(d):
                out_lt[0, a, p] += own[a, p] - far[a, q]
                out_lt[0, a, q] += own[a, q] - far[a, p]
    for p in range(n):
        if _leader_d2(xt, x0, p, c.dim_tag) <= c.rho2:
            for a in range(d):
                out_lt[0, a, p] += own[a, p] - u0[a]
    for a in range(d):
        for p in range(n):
            out_lt[0, a, p] = 0.0 - c.gamma_v * out_lt[0, a, p]
            out_xt[a, p] += lt[0, a, p]


@numba.njit(inline="always", cache=False)
def _relay_feedforward(c, ru0t, out_xt, out_lt):
    """Relay mode: ``dx_i/dt += u0_i`` (the relayed leader velocity, zero where not pinned) and
    ``d x0_hat_i / dt = u0_i`` (the age compensation, integrated with the state)."""
    for a in range(len(c.dim_tag)):
        for p in range(out_xt.shape[1]):
            out_xt[a, p] += ru0t[a, p]
            out_lt[0, a, p] = ru0t[a, p]


@numba.njit(inline="always", cache=False)
def _delayed_error_pass(xt, x0, ot, ci, cj, c, e, lt, rpin):
    """The consensus error of the delayed links, into ``e`` (reset): the graph of the current
    positions, the positions from ``c.xd``/``c.x0d`` (t - tau); the follower's own position is
    delayed too (``c.delay_model == 1``, "all") or current (2, "neighbors"). The reference is
    ``leadfollow.consensus.laws.delayed_consensus_error``. Relay mode: the leader term is the
    pin on the follower's own estimate, ``x0_hat(t - tau)`` (``c.ld``) with the pins of
    ``t - tau`` (``c.pd``) for "all", ``x0_hat(t)`` (``lt[0]``) and ``rpin`` for "neighbors"."""
    d = len(c.dim_tag)
    xd, x0d = c.xd, c.x0d
    every = c.delay_model == 1
    e[...] = 0.0
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        if _pair_d2(xt, p, q, c.dim_tag) <= c.rho2:
            for a in range(d):
                sp = xd[a, p] if every else xt[a, p]
                sq = xd[a, q] if every else xt[a, q]
                e[a, p] += (sp - ot[a, p]) - (xd[a, q] - ot[a, q])
                e[a, q] += (sq - ot[a, q]) - (xd[a, p] - ot[a, p])
    relay = c.leader_info == _RELAY
    for p in range(xt.shape[1]):
        if relay:
            pinned = (c.pd[p] if every else rpin[p]) != 0.0
        else:
            pinned = _leader_d2(xt, x0, p, c.dim_tag) <= c.rho2
        if pinned:
            for a in range(d):
                sp = xd[a, p] if every else xt[a, p]
                if relay:
                    e[a, p] += (sp - ot[a, p]) - (c.ld[a, p] if every else lt[0, a, p])
                else:
                    e[a, p] += (sp - ot[a, p]) - x0d[a]


@numba.njit(inline="always", cache=False)
def _leader_info_pass(xt, x0, ci, cj, c, out_x0, lt, out_xt, out_lt, ru0t):
    """The observer's rate and feed-forward (current, or its delayed links), or the relay's
    feed-forward (``c.leader_info`` 1 or 2)."""
    if c.leader_info == _OBSERVER and c.delay_model == 0:
        _observer_pass(xt, x0, ci, cj, c, lt[0], lt[0], out_x0, lt, out_xt, out_lt)
    elif c.leader_info == _OBSERVER and c.delay_model == 1:  # "all": every estimate of t - tau
        _observer_pass(xt, x0, ci, cj, c, c.ld, c.ld, c.u0d, lt, out_xt, out_lt)
    elif c.leader_info == _OBSERVER:  # "neighbors": the own estimate now
        _observer_pass(xt, x0, ci, cj, c, lt[0], c.ld, c.u0d, lt, out_xt, out_lt)
    elif c.leader_info == _RELAY:
        _relay_feedforward(c, ru0t, out_xt, out_lt)


@numba.njit(inline="always", cache=False)
def _safety_pass(xt, x0, ci, cj, adj, c, out_xt, out_x0, rows):
    """The CBF filter over every follower's velocity in ``out_xt``, in place, with the leader's
    velocity ``out_x0`` in its constraint: over the per-follower rows and obstacle lists
    (``leadfollow.consensus.cbf.filter_rows``, threaded; the rows cut to the filter's reach
    when ``adj`` has them) or the pair list (``filter_pairs``), with the same results. The
    relaxed count and the largest violation go to ``c.cbf_stats`` (added, max)."""
    n = xt.shape[1]
    status = np.empty(n, dtype=np.int8)
    active = np.empty(n, dtype=np.int64)
    viol = np.empty(n)
    wlo = c.wall_lo if c.walls else c.wall_lo[:0]
    whi = c.wall_hi if c.walls else c.wall_hi[:0]
    if rows:
        cut = adj.fptr.shape[0] > 0  # the candidates within the pair rows' reach
        bad = filter_rows(
            xt, out_xt, adj.fptr if cut else adj.ptr, adj.fnbr if cut else adj.nbr, adj.optr,
            adj.oidx, x0, out_x0, c.centers, c.radii, wlo, whi, c.cbf, out_xt, status, active,
            viol, c.dim_arr,
        )  # fmt: skip
    else:
        bad = filter_pairs(
            xt, out_xt, ci, cj, x0, out_x0, c.centers, c.radii, wlo, whi, c.cbf, out_xt, status,
            active, viol, c.dim_arr,
        )  # fmt: skip
    c.cbf_stats[0] += bad
    worst = c.cbf_stats[1]
    for p in range(n):
        if viol[p] > worst:
            worst = viol[p]
    c.cbf_stats[1] = worst


@numba.njit(inline="always", cache=False)
def _edge_terms(xt, offsets_t, ci, cj, adj, c, e, out_xt, rows):
    """The consensus differences into ``e`` and ``u_b`` into ``out_xt`` (both reset), over
    the CSR rows (threaded) or the pair list; returns the nearest candidate's squared
    distance."""
    if rows:
        best = np.empty(xt.shape[1])
        _edge_rows(
            xt, offsets_t, adj.ptr, adj.nbr, c.rho2, c.db2, c.mu_b, c.inv_db, c.dmin_b, e, out_xt,
            best, c.dim_arr, np.any(offsets_t != 0.0),
        )  # fmt: skip
        return best.min() if best.shape[0] else math.inf
    e[...] = 0.0
    out_xt[...] = 0.0
    return _edge_pass(
        xt, offsets_t, ci, cj, c.rho2, c.db2, c.mu_b, c.inv_db, c.dmin_b, e, out_xt, c.dim_tag
    )


@numba.njit(inline="always", cache=False)
def _other_terms(xt, zt, adj, c, e, out_xt, out_zt, rows, apf):
    """The controller (eq. 4) and the obstacles' ``u_c`` (with ``apf``), threaded over the
    followers with ``rows`` (the obstacle lists when ``adj`` has them); returns a ``(d,)``
    scratch."""
    if rows:
        _controller_rows(
            zt, c.a_mat, c.b_vec, c.c_vec, c.d_gain, c.k, e, out_xt, out_zt, c.dim_arr,
            c.order_arr,
        )  # fmt: skip
    else:
        _controller_pass(zt, c, e, out_xt, out_zt)
    pos = np.empty(len(c.dim_tag))
    uc = np.empty(len(c.dim_tag))
    if c.centers.shape[0] and apf:
        if rows and adj.optr.shape[0]:
            _obstacle_rows(
                xt, adj.optr, adj.oidx, c.centers, c.radii, c.reach2, c.surface, c.d_c, c.mu_c,
                c.inv_dc, c.dmin_c, out_xt, c.dim_arr,
            )  # fmt: skip
        else:
            _obstacle_pass(xt, c, out_xt, pos, uc)
    return uc


@_jit
def leader_velocity(x0, target, consts, out_x0, uc):
    """Eq. (12), the leader's velocity alone, into ``out_x0`` (``uc``: a ``(d,)`` scratch), for
    compiled callers (the relay's rounds)."""
    _leader_rate(x0, target, consts, out_x0, uc)


@_jit
def closed_loop_rate(
    xt, x0, zt, offsets_t, ci, cj, target, consts, out_xt, out_zt, out_x0, e, lt, out_lt, ru0t,
    rpin, ht, out_ht, adj, first_stage,
):  # fmt: skip
    """The fused closed loop of :func:`closed_loop_into`, callable from compiled code.

    ``consts`` is the :class:`RateConstants` of :func:`rate_constants` (built once per run);
    ``e`` a ``(d, N)`` scratch array; ``offsets_t`` the ``(d, N)`` formation offsets,
    axis-major (zeros: the paper's protocol). No validation: a hot path inside a compiled loop.
    Returns the smallest squared distance over the candidate pairs (``inf`` without pairs),
    which the step loop's metrics take instead of another pass.

    ``lt`` / ``out_lt`` are the leader-information state block and its rate, ``(nl, d, N)``
    (``nl = 0`` for ``consts.leader_info == 0``, direct; the observer's ``v_hat`` or the
    relay's ``x0_hat`` otherwise); ``ru0t`` ``(d, N)`` and ``rpin`` ``(N,)`` (1.0: pinned) are
    the relay's packets between rounds, read only in relay mode (else any arrays); ``ht`` /
    ``out_ht`` ``(N,)`` the unicycles' headings and their rates (``consts.unicycle``).
    ``first_stage``: the rate at a step's start; with ``consts.cbf_step`` the CBF filter runs
    only there (its output stored in ``consts.cbf_held``) and the other stages use that output.

    Examples
    --------
    >>> from leadfollow.consensus.params import ProtocolParams
    >>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
    >>> xt, dx, dz, d0 = np.array([[3.0, 0.0], [0.0, 3.0]]), np.empty((2, 2)), np.empty((1, 2, 2)), np.empty(2)
    >>> closed_loop_rate(xt, np.zeros(2), np.zeros((1, 2, 2)), np.zeros((2, 2)), np.array([0]),
    ...                  np.array([1]), np.array([10.0, 0.0]), rate_constants(p, 2), dx, dz, d0,
    ...                  np.empty((2, 2)), np.empty((0, 2, 2)), np.empty((0, 2, 2)),
    ...                  np.empty((2, 0)), np.empty(0), np.empty(0), np.empty(0),
    ...                  empty_adjacency(), True)
    18.0
    >>> d0.tolist(), dz[0].T.tolist()  # dz/dt = -z + e, e_i = (x_i - x_j) + (x_i - x0)
    ([2.0, 0.0], [[6.0, -3.0], [-3.0, 6.0]])
    """  # noqa: E501
    c = consts
    rows = adj.ptr.shape[0] > 0  # the per-follower passes, threaded (large groups)
    best2 = _edge_terms(xt, offsets_t, ci, cj, adj, c, e, out_xt, rows)  # u_b
    if c.leader_info == _RELAY:
        _relay_links(xt, x0, offsets_t, c, lt, rpin, e, out_xt)
    else:
        _leader_links(xt, x0, offsets_t, c, e, out_xt)
    if c.delay_model:  # delayed links: e from t - tau (the repulsion above stays current)
        _delayed_error_pass(xt, x0, offsets_t, ci, cj, c, e, lt, rpin)
    apf = c.safety != _CBF  # the followers' potential fields (off under the filter alone)
    if c.walls and apf:
        _wall_pass(xt, c, out_xt)
    uc = _other_terms(xt, zt, adj, c, e, out_xt, out_zt, rows, apf)  # eq. (4), u_c
    _leader_rate(x0, target, c, out_x0, uc)
    if c.leader_info:
        _leader_info_pass(xt, x0, ci, cj, c, out_x0, lt, out_xt, out_lt, ru0t)
    if c.safety and (first_stage or not c.cbf_step):  # the filter acts on the whole velocity
        _safety_pass(xt, x0, ci, cj, adj, c, out_xt, out_x0, rows)
        if c.cbf_step:  # held over the step: the other stages read it
            c.cbf_held[...] = out_xt
    elif c.safety:
        out_xt[...] = c.cbf_held
    if c.unicycle:  # last: the bodies realise (a scaled) u at their look-ahead points
        c.uni_stats[0] += lookahead_rate_kernel(ht, out_xt, c.uni[0], c.uni[1], c.uni[2], out_ht)
    return best2


def _contig(a: object, dtype: type = np.float64) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=dtype)


def edge_sums(
    x: Array,
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    rho: float,
    mu_b: float,
    d_b: float,
    *,
    min_distance: float | None = None,
) -> tuple[Array, Array]:
    """Edge terms of the closed loop over candidate edges, filtered to ``|x_i - x_j| <= rho``.

    Returns ``(e, u_b)``: ``e_i = sum_j a_ij (x_i - x_j)`` (the consensus error without the
    leader term, as ``leadfollow.consensus.laws.pair_sum``) and the repulsion of eqs. (7) and (9)
    (as ``leadfollow.consensus.laws.pair_repulsion_sum``, which requires both ``a_ij`` and
    ``b_ij``). No validation of the indices (hot path).

    Examples
    --------
    >>> x = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 5.0]])
    >>> e, ub = edge_sums(x, np.array([0, 1]), np.array([1, 2]), 3.0, 2.0, 2.0)
    >>> e[:, 1].tolist(), ub[:, 1].tolist()  # (1, 2) is 4 apart: beyond rho
    ([-1.0, 1.0, 0.0], [-1.0, 1.0, 0.0])
    """
    xt = _contig(np.asarray(x).T)
    d, n = xt.shape
    dmin = MIN_DISTANCE_FRACTION * d_b if min_distance is None else float(min_distance)
    e = np.zeros((d, n))
    ub = np.zeros((d, n))
    _edge_pass(
        xt,
        np.zeros_like(xt),
        _contig(i, np.intp),
        _contig(j, np.intp),
        float(rho) * float(rho),
        float(d_b) * float(d_b),
        float(mu_b),
        1.0 / float(d_b),
        dmin,
        e,
        ub,
        (0,) * d,
    )
    return e.T, ub.T


def closed_loop_into(
    xt: Array,
    x0: Array,
    zt: Array,
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    target: Array,
    consts: RateConstants,
    out: tuple[Array, Array, Array],
    *,
    offsets: Array | None = None,
    leader_state: tuple[Array, Array] | None = None,
    relay: tuple[Array, Array] | None = None,
    heading: tuple[Array, Array] | None = None,
    adjacency: Adjacency | None = None,
    first_stage: bool = True,
) -> None:
    """The fused closed loop (eqs. 11 and 12), written into ``out``: the ``numba`` backend of
    ``leadfollow.consensus.protocol.closed_loop``.

    Parameters
    ----------
    xt : ndarray, shape (d, N)
        Follower positions, axis-major, C-contiguous.
    x0, target : ndarray, shape (d,)
        The leader and its current waypoint.
    zt : ndarray, shape (nc, d, N)
        Controller states, C-contiguous.
    i, j : ndarray of intp
        Candidate edges (a superset of the edges within ``rho``; the rest are skipped).
    consts : RateConstants
        The parameters, from :func:`rate_constants`.
    out : (dxt, dzt, dx0)
        C-contiguous outputs of shapes ``(d, N)``, ``(nc, d, N)``, ``(d,)``.
    offsets : ndarray, shape (d, N), optional
        Formation offsets, axis-major: the consensus error is taken on ``x - delta``
        (``leadfollow.consensus.protocol``, "Formations"); ``None`` is zeros (the paper).
    leader_state : (lt, out_lt), optional
        The leader-information block ``(1, d, N)`` and its rate (observer and relay modes).
    relay : (ru0t, rpin), optional
        The relay's packets: velocities ``(d, N)`` and the pinned flags ``(N,)`` (1.0/0.0).
    heading : (ht, out_ht), optional
        The unicycles' headings ``(N,)`` and their rates (``consts.unicycle``).
    adjacency : Adjacency, optional
        The per-follower rows of ``(i, j)`` and the obstacles' lists
        (``leadfollow.consensus.adjacency.build_adjacency``): the edge, controller and obstacle
        passes then run follower by follower over numba's threads, with the same bits as
        without (``None``: the serial passes over the pair list, every obstacle).
    first_stage : bool
        The rate at a step's start (the default). With a held filter (``consts.cbf_step``,
        ``rate_constants(..., filter_hold=)``) the filter runs only then, its output stored in
        the hold, and a later stage (``False``) uses the stored output.

    Notes
    -----
    ``dx/dt = -k (C z + D e) + u_b + u_c``, ``dz/dt = A z + B e``,
    ``dx0/dt = gamma (gain (target - x0) + u_c,0)`` with ``e`` the consensus error over the
    edges within ``rho`` plus the leader links ``|x_i - x0| <= rho``. One scratch ``(d, N)``
    array (``e``) is allocated.
    """
    d, n = xt.shape
    dxt, dzt, dx0 = out
    lt, olt = leader_state if leader_state is not None else (np.empty((0, d, n)),) * 2
    ru0t, rpin = relay if relay is not None else (np.empty((d, 0)), np.empty(0))
    if consts.unicycle and heading is None:
        raise ValueError("heading: the unicycles' (headings, rates) are required (consts.unicycle)")
    ht, oht = heading if heading is not None else (np.empty(0), np.empty(0))
    closed_loop_rate(
        xt,
        _contig(x0),
        zt,
        np.zeros((d, n)) if offsets is None else _contig(offsets),
        _contig(i, np.intp),
        _contig(j, np.intp),
        _contig(target),
        consts,
        dxt,
        dzt,
        dx0,
        np.empty((d, n)),
        _contig(lt),
        olt,
        _contig(ru0t),
        _contig(rpin),
        _contig(ht),
        oht,
        empty_adjacency() if adjacency is None else adjacency,
        first_stage,
    )


class RateConstants(NamedTuple):
    """The protocol's parameters as the compiled closed loop reads them, by name.

    Built once per run by :func:`rate_constants` from a
    :class:`~leadfollow.consensus.params.ProtocolParams` (numba takes a ``NamedTuple`` as a
    typed record: a field is read as ``c.rho2`` in compiled code). ``dim_tag`` and
    ``order_tag`` are ``(0,) * d`` and ``(0,) * nc``: their lengths specialise the compiled
    code on the dimension and the controller order.
    """

    a_mat: Array  #: A, (nc, nc)
    b_vec: Array  #: B as a vector, (nc,)
    c_vec: Array  #: C as a vector, (nc,)
    d_gain: float  #: D
    k: float
    rho2: float  #: rho^2
    db2: float  #: d_b^2
    mu_b: float
    inv_db: float  #: 1 / d_b
    dmin_b: float  #: the clamp of agent distances (MIN_DISTANCE_FRACTION d_b)
    centers: Array  #: obstacles handled per agent, (M, d)
    radii: Array  #: (M,)
    reach2: Array  #: squared centre distance within which an obstacle acts, (M,)
    mu_c: float
    inv_dc: float  #: 1 / d_c
    d_c: float
    dmin_c: float  #: the clamp of obstacle distances (MIN_DISTANCE_FRACTION d_c)
    surface: bool  #: measure == "surface"
    leader_gain: float
    gamma: float
    leader_force: Array  #: an extra obstacle force on the leader (the caller's share), (d,)
    leader_repulsion: bool
    walls: bool
    wall_lo: Array  #: (d,), zeros without walls
    wall_hi: Array  #: (d,)
    leader_info: int  #: 0 direct, 1 observer, 2 relay (``ProtocolParams.leader_info``)
    gamma_v: float  #: the observer's gain
    dim_tag: tuple[int, ...]
    order_tag: tuple[int, ...]
    delay_model: int = 0  #: 0 no delay, 1 "all", 2 "neighbors" (``params.delay > 0``)
    xd: Array = np.zeros((0, 0))  #: followers at t - tau, (d, N): the caller fills it
    x0d: Array = np.zeros(0)  #: the leader at t - tau, (d,)
    ld: Array = np.zeros((0, 0))  #: the leader-information block at t - tau, (d, N)
    u0d: Array = np.zeros(0)  #: the leader's velocity at t - tau, (d,) (the observer's)
    pd: Array = np.zeros(0)  #: the relay's pins at t - tau, (N,) (1.0: pinned; "all")
    safety: int = 0  #: 0 apf, 1 cbf, 2 apf+cbf (``ProtocolParams.safety``)
    cbf: Array = np.zeros(6)  #: the filter's settings (``CBFParams.pack``)
    #: the filter's figures, mutated by every rate: [relaxed agent count (added), largest
    #: violation (max)]; the caller resets it (``rate_constants(..., safety_stats=)``)
    cbf_stats: Array = np.zeros(2)
    #: the filter held over each step (``ProtocolParams.cbf_update = "step"``): a rate with
    #: ``first_stage`` filters and stores its output in ``cbf_held`` (d, N), the other stages
    #: of the step read it back (``rate_constants(..., filter_hold=)``)
    cbf_step: bool = False
    cbf_held: Array = np.zeros((0, 0))
    unicycle: bool = False  #: ``ProtocolParams.model == "unicycle"``
    uni: Array = np.zeros(3)  #: [lookahead, max forward speed, max turn rate]
    #: the unicycle's figure, mutated by every rate: [saturated followers (added)]; the caller
    #: resets it (``rate_constants(..., saturation_stats=)``)
    uni_stats: Array = np.zeros(1)
    #: zero-size, of ``d`` dimensions: the dimension as a type for the threaded passes
    dim_arr: Array = np.zeros((0, 0))
    #: zero-size, of ``nc`` dimensions: the controller order as a type (likewise)
    order_arr: Array = np.zeros((0,))


def _realisation(p: Any) -> dict[str, Any]:
    """``C(s)``'s fields of :class:`RateConstants`."""
    nc = p.nc
    return {
        "a_mat": _contig(p.A.reshape(nc, nc)),
        "b_vec": _contig(p.B[:, 0] if nc else np.empty(0)),
        "c_vec": _contig(p.C[0] if nc else np.empty(0)),
        "d_gain": float(p.D[0, 0]),
        "order_tag": (0,) * nc,
        "order_arr": np.zeros((0,) * nc),
    }


def _obstacle_fields(p: Any, dim: int, dense: bool) -> dict[str, Any]:
    """The obstacles' and walls' fields of :class:`RateConstants`."""
    c, r = _contig(p.centers), _contig(p.radii)
    if len(r) == 0 or not dense:
        c, r = np.empty((0, dim)), np.empty(0)
    surface = p.measure == "surface"
    reach = p.d_c + r if surface else np.full(len(r), float(p.d_c))
    walls = None if p.walls is None else np.asarray(p.walls, dtype=float)
    return {
        "dim_arr": np.zeros((0,) * dim),  # (the dimension as a type, for the threaded passes)
        "centers": c,
        "radii": r,
        "reach2": _contig(reach * reach),
        "surface": bool(surface),
        "walls": walls is not None,
        "wall_lo": np.zeros(dim) if walls is None else _contig(walls[0]),
        "wall_hi": np.zeros(dim) if walls is None else _contig(walls[1]),
    }


def filter_reach(consts: RateConstants) -> float:
    """The CBF filter's pair reach (``leadfollow.consensus.cbf.pair_reach``): the centre
    distance beyond which it builds no row towards another follower; ``inf`` without the
    filter. What the cut rows of ``leadfollow.consensus.adjacency.build_adjacency`` take.

    Examples
    --------
    >>> from leadfollow.consensus.params import ProtocolParams
    >>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
    >>> filter_reach(rate_constants(p, 2))
    inf
    >>> import dataclasses
    >>> q = dataclasses.replace(p, safety="cbf", max_speed=1.0, cbf_alpha=2.0)
    >>> round(filter_reach(rate_constants(q, 2)), 4)
    3.1463
    """
    if not consts.safety:
        return math.inf
    return pair_reach(consts.cbf, len(consts.dim_tag))


def obstacle_reach2(consts: RateConstants) -> Array:
    """The squared centre distance within which some term of the closed loop reads each
    obstacle: its repulsion's reach, and under the CBF filter also ``radius + r_k`` (the
    filter's rows). What the per-follower obstacle lists (``leadfollow.consensus.adjacency``)
    must cover.

    Examples
    --------
    >>> from leadfollow.consensus.params import ProtocolParams
    >>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0,
    ...     centers=np.array([[0.0, 0.0]]), radii=np.array([1.0]), measure="surface")
    >>> obstacle_reach2(rate_constants(p, 2)).tolist()  # (d_c + r)^2
    [9.0]
    >>> q = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0,
    ...     centers=np.array([[0.0, 0.0]]), radii=np.array([1.0]), measure="surface",
    ...     safety="cbf")
    >>> obstacle_reach2(rate_constants(q, 2)).tolist()  # the filter's (radius + r)^2, radius = rho
    [49.0]
    """
    c = consts
    if not c.safety:
        return c.reach2
    rr = c.cbf[2] + c.radii
    return np.maximum(c.reach2, rr * rr)


def rate_constants(
    params: Any,
    dim: int,
    *,
    dense_obstacles: bool = True,
    leader_force: Array | None = None,
    delayed: tuple[Array, ...] | None = None,
    safety_stats: Array | None = None,
    saturation_stats: Array | None = None,
    filter_hold: Array | None = None,
) -> RateConstants:
    """The :class:`RateConstants` of ``params`` (``ProtocolParams``) for ``dim``-D agents.

    ``dense_obstacles=False`` leaves the obstacles out (the caller adds their force itself:
    many obstacles go through a KD-tree); ``leader_force`` is then the obstacle force on the
    leader (``None``: zeros). ``delayed = (x0d (d,), xdt (d, N))``: the arrays the compiled
    loop reads the positions at ``t - params.delay`` from (required when ``params.delay > 0``;
    filled by the caller, or views of ``leadfollow.sim.history.HistoryBuffers``); outside the direct
    mode ``(x0d, xdt, ldt (d, N), u0d (d,), pd (N,))``, with the leader-information block,
    the leader's velocity and the relay's pins at ``t - tau`` too. ``safety_stats`` ``(2,)``
    gets the CBF filter's relaxed count (added) and largest violation (maxed),
    ``saturation_stats`` ``(1,)`` the unicycles' saturated count (``None``: fresh arrays).
    ``filter_hold`` ``(d, N)``: the held filter output's buffer (``cbf_update = "step"``).

    Examples
    --------
    >>> from leadfollow.consensus.params import ProtocolParams
    >>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
    >>> c = rate_constants(p, 2)
    >>> c.rho2, c.inv_db, c.dim_tag, c.order_tag
    (36.0, 0.5, (0, 0), (0,))
    """
    d_b, d_c = float(params.d_b), float(params.d_c)
    safety = SAFETY.index(getattr(params, "safety", "apf"))
    apf = safety != _CBF  # under the filter alone the followers' u_b is off (db2 < 0)
    return RateConstants(
        k=float(params.k),
        rho2=float(params.rho) * float(params.rho),
        db2=d_b * d_b if apf else -1.0,
        mu_b=float(params.mu_b),
        inv_db=1.0 / d_b,
        dmin_b=MIN_DISTANCE_FRACTION * d_b,
        mu_c=float(params.mu_c),
        inv_dc=1.0 / d_c,
        d_c=d_c,
        dmin_c=MIN_DISTANCE_FRACTION * d_c,
        leader_gain=float(params.leader_gain),
        gamma=float(params.gamma),
        leader_force=np.zeros(dim) if leader_force is None else _contig(leader_force),
        leader_repulsion=bool(params.leader_repulsion) and apf,
        leader_info=LEADER_INFO.index(getattr(params, "leader_info", "direct")),
        gamma_v=float(getattr(params, "observer_gain", 1.0)),
        dim_tag=(0,) * dim,
        **_realisation(params),
        **_obstacle_fields(params, dim, dense_obstacles),
        **_delay_fields(params, dim, delayed),
        **_safety_fields(params, dim, safety, safety_stats, filter_hold),
        **_model_fields(params, saturation_stats),
    )


def _safety_fields(
    params: Any, dim: int, safety: int, stats: Array | None, hold: Array | None
) -> dict[str, Any]:
    """The CBF filter's fields of :class:`RateConstants` (``safety`` its code); ``hold`` is
    checked here, the compiled loop reads it unchecked."""
    if hold is not None:
        if not safety:
            raise ValueError("filter_hold: given; expected None without the CBF filter")
        if not (
            isinstance(hold, np.ndarray)
            and hold.dtype == np.float64
            and hold.flags.c_contiguous
            and hold.ndim == 2
            and hold.shape[0] == dim
        ):
            got = getattr(hold, "shape", type(hold).__name__)
            raise ValueError(f"filter_hold: got {got}; expected a C-contiguous ({dim}, N) array")
    held = bool(safety) and hold is not None
    return {
        "safety": safety,
        "cbf": params.cbf_params().pack() if safety else np.zeros(6),
        "cbf_stats": np.zeros(2) if stats is None else stats,
        "cbf_step": held,
        "cbf_held": hold if held else np.zeros((dim, 0)),
    }


def _model_fields(params: Any, saturation_stats: Array | None) -> dict[str, Any]:
    """The body model's fields of :class:`RateConstants` (the unicycle's limits)."""
    uni = getattr(params, "model", "single") == "unicycle"
    limits = (params.lookahead, params.max_forward_speed, params.max_turn_rate) if uni else (0,) * 3
    return {
        "unicycle": uni,
        "uni": np.array(limits, dtype=np.float64),
        "uni_stats": np.zeros(1) if saturation_stats is None else saturation_stats,
    }


def _delay_fields(params: Any, dim: int, delayed: tuple[Array, ...] | None) -> dict[str, Any]:
    """The delay's fields of :class:`RateConstants` (none without a delay)."""
    delay = float(getattr(params, "delay", 0.0))
    if delay == 0.0:
        return {"delay_model": 0, "xd": np.zeros((dim, 0)), "x0d": np.zeros(dim)}
    if delayed is None:
        raise ValueError(f"delayed: positions at t - tau needed (params.delay = {delay:g})")
    x0d, xdt = delayed[0], delayed[1]
    if x0d.shape != (dim,) or xdt.ndim != 2 or xdt.shape[0] != dim:
        raise ValueError(f"delayed: shapes ({dim},) and ({dim}, N) expected")
    out = {"delay_model": 1 if params.delay_model == "all" else 2, "xd": xdt, "x0d": x0d}
    if getattr(params, "leader_info", "direct") != "direct":
        if len(delayed) != 5 or delayed[2].shape != xdt.shape:
            raise ValueError(
                "delayed: (x0d, xdt, ldt, u0d, pd) expected outside leader_info 'direct'"
            )
        out.update(ld=delayed[2], u0d=delayed[3], pd=delayed[4])
    return out
