"""Compiled (numba) kernels of the planner's geometry: the marching segment test of
:func:`leadfollow.planner.geometry.segments_clear` over an
:class:`~leadfollow.planner.geometry.ObstacleGrid`, and the free bitangents of many circle
pairs for :mod:`leadfollow.planner.optimal` (the same closed forms as its NumPy code, tested by
the same march, without materialising the candidates).

Each segment is walked in steps of one cell from its first end; at each step the obstacles
listed in the cells around the step (one cell when the grid is padded by a cell, else the
``3^dim`` block) are tested with the closed-form closest-point distance, in the order NumPy
uses for :func:`~leadfollow.planner.geometry.segments_clear` without a grid (``t`` clipped to
``[0, 1]``, ``dist = sqrt(sum((rel - t d)^2))``, blocked when ``not dist > r + tol``), and the
walk stops at the first hit. Single-threaded, no ``fastmath``: equal inputs give equal outputs.

Compilation: ``njit(cache=True)`` beside this file (numba's per-user cache directory when that
is not writable; uncached, with one ``RuntimeWarning``, when neither is). The module is imported
lazily, only for many obstacles.

Examples
--------
>>> import numpy as np
>>> from leadfollow.planner.geometry import ObstacleGrid
>>> c, r = np.array([[5.0, 5.0]]), np.array([1.0])
>>> g = ObstacleGrid.build(c, r, (0, 0), (10, 10), pad=3.0, cell=2.5)
>>> a, b = np.array([[0.0, 5.0], [0.0, 7.0]]), np.array([[10.0, 5.0], [10.0, 7.0]])
>>> out = np.ones(2, dtype=bool)
>>> march_clear(a, b - a, np.zeros(2), np.full((2, 0), -1), c, r, g.origin, g.cell,
...             np.asarray(g.shape), g.start, g.items, 0, out)
>>> out.tolist()
[False, True]
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from leadfollow.numba_cache import cache_works

__all__ = ["bounded_pair_counts", "bounded_pairs", "free_bitangents", "march_clear"]


def _cache_probe() -> None:  # a function of this file: can numba cache beside it?
    pass


_CACHE = cache_works(_cache_probe, "leadfollow.planner.kernels")


@numba.njit(cache=_CACHE, nogil=True)
def _hit(pa, d, ll, tl, ex, s, k, j, ic, ir) -> bool:
    """Obstacle ``k`` (listed as item ``j``: centre ``ic[j]``, radius ``ir[j]``) blocks
    segment ``s``."""
    for e in range(ex.shape[1]):
        if ex[s, e] == k:
            return False
    dim = pa.shape[1]
    dot = 0.0
    for q in range(dim):
        dot += (ic[j, q] - pa[s, q]) * d[s, q]
    t = dot / ll if ll > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    acc = 0.0
    for q in range(dim):
        w = (ic[j, q] - pa[s, q]) - t * d[s, q]
        acc += w * w
    return not math.sqrt(acc) > ir[j] + tl[s]


@numba.njit(cache=_CACHE, nogil=True)
def march_clear(
    pa: NDArray[np.float64],
    d: NDArray[np.float64],
    tl: NDArray[np.float64],
    ex: NDArray[np.intp],
    c: NDArray[np.float64],
    r: NDArray[np.float64],
    origin: NDArray[np.float64],
    cell: float,
    shape: NDArray[np.intp],
    start: NDArray[np.intp],
    items: NDArray[np.intp],
    reach: int,
    out: NDArray[np.bool_],
) -> None:
    """Set ``out[s] = False`` for every segment ``pa[s] -> pa[s] + d[s]`` that comes within
    ``tl[s]`` of an obstacle not in ``ex[s]`` (see the module notes)."""
    ic = np.ascontiguousarray(c[items])  # obstacles in cell order: contiguous reads
    ir = np.ascontiguousarray(r[items])
    cells = np.empty(pa.shape[1], dtype=np.intp)
    for s in range(pa.shape[0]):
        if not _clear_one(
            pa, d, tl, ex, s, ic, ir, origin, cell, shape, start, items, reach, cells
        ):
            out[s] = False


@numba.njit(cache=_CACHE, nogil=True)
def _clear_one(pa, d, tl, ex, s, ic, ir, origin, cell, shape, start, items, reach, cells) -> bool:
    dim = pa.shape[1]
    ll = 0.0
    for q in range(dim):
        ll += d[s, q] * d[s, q]
    length = math.sqrt(ll)
    steps = max(1, math.ceil(length / cell))
    span = 2 * reach + 1
    for step in range(steps):
        frac = step * cell / length if length > 0 else 0.0
        for q in range(dim):
            v = math.floor((pa[s, q] + frac * d[s, q] - origin[q]) / cell)
            cells[q] = min(max(v, 0), shape[q] - 1)
        for off in range(span**dim):
            flat = 0
            rest = off
            inside = True
            for q in range(dim):
                w = cells[q] + (rest % span) - reach
                rest //= span
                if w < 0 or w >= shape[q]:
                    inside = False
                    break
                flat = flat * shape[q] + w
            if not inside:
                continue
            for j in range(start[flat], start[flat + 1]):
                if _hit(pa, d, ll, tl, ex, s, items[j], j, ic, ir):
                    return False
    return True


@numba.njit(cache=_CACHE, nogil=True)
def free_bitangents(
    ii: NDArray[np.intp],
    jj: NDArray[np.intp],
    c: NDArray[np.float64],
    r: NDArray[np.float64],
    tol: float,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    origin: NDArray[np.float64],
    cell: float,
    shape: NDArray[np.intp],
    start: NDArray[np.intp],
    items: NDArray[np.intp],
    reach: int,
    out_i: NDArray[np.intp],
    out_j: NDArray[np.intp],
    out_ti: NDArray[np.float64],
    out_tj: NDArray[np.float64],
    ends: NDArray[np.float64],
    bound: float,
) -> int:
    """The free bitangents of the 2-D circle pairs ``(ii[p], jj[p])``, written to the
    ``out_*`` arrays (length ``>= 4 len(ii)``); returns how many.

    For each pair and sign (outer +1 when ``D > |r_i - r_j|``, inner -1 when the gap exceeds
    ``tol``) the two tangent lines with unit normal at ``base +- atan2(h, cos)``, where
    ``cos = (r_i - sign r_j) / D``; kept when both tangent points lie more than ``tol`` inside
    the box ``lo .. hi`` and the segment clears every other obstacle by more than ``tol``.
    ``ends`` holds the start and the goal (rows 0, 1): a bitangent ``u -> v`` is dropped
    before its test when ``|s u| + |u v| + |v g|`` exceeds ``bound`` both ways round (no path
    through it is that short).
    """
    pa = np.empty((1, 2))
    d = np.empty((1, 2))
    tl = np.full(1, tol)
    ex = np.empty((1, 2), dtype=np.intp)
    cells = np.empty(2, dtype=np.intp)
    ic = np.ascontiguousarray(c[items])
    ir = np.ascontiguousarray(r[items])
    n = 0
    for p in range(len(ii)):
        i, j = ii[p], jj[p]
        dx, dy = c[j, 0] - c[i, 0], c[j, 1] - c[i, 1]
        dist = math.sqrt(dx * dx + dy * dy)
        if not dist > 0:
            continue
        base = math.atan2(dy / dist, dx / dist)
        for sign in (1.0, -1.0):
            cos_ = (r[i] - sign * r[j]) / dist
            if not abs(cos_) < 1.0:
                continue
            if sign < 0 and not dist - r[i] - r[j] > tol:
                continue
            h = math.sqrt(1.0 - cos_ * cos_)
            for tau in (1.0, -1.0):
                ti = base + tau * math.atan2(h, cos_)
                tj = ti if sign > 0 else ti + math.pi
                ax, ay = c[i, 0] + r[i] * math.cos(ti), c[i, 1] + r[i] * math.sin(ti)
                bx, by = c[j, 0] + r[j] * math.cos(tj), c[j, 1] + r[j] * math.sin(tj)
                if not (ax > lo[0] + tol and ax < hi[0] - tol and ay > lo[1] + tol):
                    continue
                if not (ay < hi[1] - tol and bx > lo[0] + tol and bx < hi[0] - tol):
                    continue
                if not (by > lo[1] + tol and by < hi[1] - tol):
                    continue
                uv = math.hypot(bx - ax, by - ay)
                su = math.hypot(ax - ends[0, 0], ay - ends[0, 1])
                sv = math.hypot(bx - ends[0, 0], by - ends[0, 1])
                ug = math.hypot(ax - ends[1, 0], ay - ends[1, 1])
                vg = math.hypot(bx - ends[1, 0], by - ends[1, 1])
                if min(su + vg, sv + ug) + uv > bound:
                    continue
                pa[0, 0], pa[0, 1] = ax, ay
                d[0, 0], d[0, 1] = bx - ax, by - ay
                ex[0, 0], ex[0, 1] = i, j
                if _clear_one(
                    pa, d, tl, ex, 0, ic, ir, origin, cell, shape, start, items, reach, cells
                ):
                    out_i[n], out_j[n], out_ti[n], out_tj[n] = i, j, ti, tj
                    n += 1
    return n


@numba.njit(cache=_CACHE, nogil=True)
def _pair_ok(c, r, a, b, bound, reach, i, j) -> bool:
    dx, dy = c[j, 0] - c[i, 0], c[j, 1] - c[i, 1]
    dist = math.sqrt(dx * dx + dy * dy)
    if dist > reach:
        return False
    gap = max(dist - r[i] - r[j], 0.0)
    return gap + min(a[i] + b[j], a[j] + b[i]) <= bound


@numba.njit(cache=_CACHE, nogil=True)
def bounded_pair_counts(c, r, a, b, bound: float, reach: float) -> NDArray[np.intp]:
    """For each circle ``i``, how many ``j > i`` have centres within ``reach`` and
    ``max(|c_i c_j| - r_i - r_j, 0) + min(a_i + b_j, a_j + b_i) <= bound``."""
    m = len(r)
    out = np.zeros(m, dtype=np.intp)
    for i in range(m):
        for j in range(i + 1, m):
            if _pair_ok(c, r, a, b, bound, reach, i, j):
                out[i] += 1
    return out


@numba.njit(cache=_CACHE, nogil=True)
def bounded_pairs(c, r, a, b, bound: float, reach: float, row0: int, row1: int, out) -> int:
    """The pairs counted by :func:`bounded_pair_counts` for rows ``row0 <= i < row1``, written
    to ``out`` (shape ``(>= n, 2)``); returns ``n``."""
    m = len(r)
    n = 0
    for i in range(row0, row1):
        for j in range(i + 1, m):
            if _pair_ok(c, r, a, b, bound, reach, i, j):
                out[n, 0] = i
                out[n, 1] = j
                n += 1
    return n
