"""Workspace geometry: an axis-aligned box with disjoint-or-not circular (2-D) or spherical
(3-D) obstacles, and exact, vectorised point and segment tests against them.

All arrays are shaped ``(n, dim)`` for points and ``(m, dim)`` / ``(m,)`` for obstacle centres
and radii; nothing here loops over points in Python.

Many obstacles: a :class:`Workspace` with more than :data:`GRID_MIN_OBSTACLES` obstacles builds
(once, on first use) an :class:`ObstacleGrid`, a uniform grid over the box listing in each cell
every obstacle whose bounding box meets it. Point tests then look at the obstacles of the
point's cell only, and segment tests (:func:`segments_clear`) march along each segment in steps
of one cell, testing the obstacles of the cells around each step. Every obstacle that can meet
the point or segment is among those tested, and the test itself is the same closed-form
distance, so the answers are exactly those of the brute-force test over all obstacles; only
the work changes (memory stays bounded: segments are processed in chunks).

Examples
--------
>>> import numpy as np
>>> ws = Workspace(lower=(0, 0), upper=(10, 10), centers=[(5, 5)], radii=[1])
>>> ws.dim
2
>>> bool(ws.point_free((0.0, 0.0))[0])
True
>>> bool(ws.segment_free((0, 5), (10, 5)))
False
>>> float(ws.clearance((5, 8))[0])
2.0
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from leadfollow.planner.errors import PlannerInputError
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "GRID_MIN_OBSTACLES",
    "ObstacleGrid",
    "ScalarIndex",
    "Workspace",
    "point_meets",
    "point_segment_distance",
    "segment_meets",
    "segments_clear",
]

#: Workspaces with more obstacles than this index them in an :class:`ObstacleGrid`; with fewer,
#: testing every obstacle is cheaper than the index.
GRID_MIN_OBSTACLES = 32
#: Segments processed per vectorised chunk in :func:`segments_clear` (bounds the memory).
_SEGMENT_CHUNK = 65536


def _as_points(x: ArrayLike, dim: int) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.shape[-1] != dim:
        raise PlannerInputError("point", x, f"{dim} coordinates")
    return arr


def point_segment_distance(points: ArrayLike, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Exact distance from each point to the closed segment ``[a, b]``.

    Parameters
    ----------
    points : array_like, shape (m, dim)
    a, b : array_like, shape (dim,)

    Returns
    -------
    ndarray, shape (m,)

    Examples
    --------
    >>> point_segment_distance([[0.0, 1.0], [3.0, 0.0]], [0, 0], [2, 0]).tolist()
    [1.0, 1.0]
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    a = np.asarray(a, dtype=float)
    d = np.asarray(b, dtype=float) - a
    ll = float(d @ d)
    rel = p - a
    t = np.zeros(len(p)) if ll == 0.0 else np.clip(rel @ d / ll, 0.0, 1.0)
    return np.linalg.norm(rel - t[:, None] * d, axis=1)


@dataclass(frozen=True, eq=False)
class ObstacleGrid:
    """A uniform grid over a box listing, per cell, the obstacles whose padded bounding box
    meets the cell (2-D or 3-D, the same code).

    Build it with :meth:`build`. Obstacle ``k`` is listed in every cell that meets the box
    ``centers[k] +- (radii[k] + pad)`` (clipped to the grid), so a point of the box within
    ``pad`` of obstacle ``k`` lies in a cell that lists ``k``. Points outside the box are
    clamped to the border cells (a superset is always safe: the lists only select which
    obstacles an exact test looks at).

    Attributes
    ----------
    origin : ndarray, shape (dim,)
        Lower corner of the grid (the box's).
    cell : float
        Cell side.
    shape : tuple of int
        Cells per axis.
    pad : float
        Padding of the bounding boxes.
    start, items : ndarray of intp
        CSR lists: the obstacles of flat cell ``c`` are ``items[start[c]:start[c + 1]]``.

    Examples
    --------
    >>> g = ObstacleGrid.build([[1.0, 1.0], [8.0, 8.0]], [0.5, 0.5], (0, 0), (10, 10), cell=2.5)
    >>> g.shape
    (4, 4)
    >>> g.near_points([[1.2, 0.9], [5.0, 5.0]])[1].tolist()  # (point, obstacle) candidates
    [0]
    """

    origin: NDArray[np.float64]
    cell: float
    shape: tuple[int, ...]
    pad: float
    start: NDArray[np.intp] = field(repr=False)
    items: NDArray[np.intp] = field(repr=False)

    @classmethod
    def build(
        cls,
        centers: ArrayLike,
        radii: ArrayLike,
        lower: ArrayLike,
        upper: ArrayLike,
        *,
        pad: float = 0.0,
        cell: float | None = None,
    ) -> ObstacleGrid:
        """Index balls ``(centers, radii)`` in a grid over the box ``lower .. upper``.

        ``cell`` defaults to the larger of the mean obstacle spacing ``(volume / m)^(1/dim)``
        and the median diameter, and is raised so that the grid has at most ``4 m + 64``
        cells.
        """
        c = np.asarray(centers, dtype=float)
        r = np.asarray(radii, dtype=float)
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        dim, m = len(lo), len(r)
        side = hi - lo
        if cell is None:
            cell = cls.default_cell(r, lo, hi)
        shape = tuple(max(1, math.ceil(float(x) / cell)) for x in side)
        dims = np.asarray(shape)
        first = np.clip(np.floor((c - (r + pad)[:, None] - lo) / cell), 0, dims - 1).astype(np.intp)
        last = np.clip(np.floor((c + (r + pad)[:, None] - lo) / cell), 0, dims - 1).astype(np.intp)
        size = last - first + 1  # (m, dim) cells per axis
        count = np.prod(size, axis=1)
        owner = np.repeat(np.arange(m), count)
        local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        flat = np.zeros(len(owner), dtype=np.intp)
        for ax in range(dim - 1, -1, -1):  # mixed-radix digits of the local index
            sz = size[owner, ax]
            digit = local % sz
            local = local // sz
            stride = int(np.prod(dims[ax + 1 :]))
            flat += (first[owner, ax] + digit) * stride
        order = np.argsort(flat, kind="stable")
        n_cells = int(np.prod(dims))
        start = np.zeros(n_cells + 1, dtype=np.intp)
        np.cumsum(np.bincount(flat, minlength=n_cells), out=start[1:])
        return cls(lo, float(cell), shape, float(pad), start, owner[order].astype(np.intp))

    @staticmethod
    def default_cell(radii: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> float:
        """The larger of the mean obstacle spacing ``(volume / m)^(1/dim)`` and the median
        diameter, raised so that the grid has at most ``4 m + 64`` cells."""
        r = np.asarray(radii, dtype=float)
        side = np.asarray(upper, dtype=float) - np.asarray(lower, dtype=float)
        dim, m = len(side), len(r)
        vol = float(np.prod(side))
        cell = max((vol / max(m, 1)) ** (1.0 / dim), 2.0 * float(np.median(r)) if m else 0.0)
        return max(cell, (vol / (4 * m + 64)) ** (1.0 / dim))

    def cells_of(self, points: ArrayLike) -> NDArray[np.intp]:
        """Multi-index ``(n, dim)`` of the cell of each point (clamped to the grid)."""
        p = np.asarray(points, dtype=float)
        idx = np.floor((p - self.origin) / self.cell)
        return np.clip(idx, 0, np.asarray(self.shape) - 1).astype(np.intp)

    def _flat(self, multi: NDArray[np.intp]) -> NDArray[np.intp]:
        return np.ravel_multi_index(tuple(multi.T), self.shape, mode="clip")

    def listed(self, cells: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """``(owner, obstacle)``: for each flat cell ``cells[owner]``, every obstacle it lists."""
        a, b = self.start[cells], self.start[cells + 1]
        count = b - a
        owner = np.repeat(np.arange(len(cells)), count)
        pos = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        return owner, self.items[np.repeat(a, count) + pos]

    def near_points(self, points: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """``(point, obstacle)`` candidate pairs: every obstacle within ``pad`` of a point."""
        return self.listed(self._flat(self.cells_of(points)))

    def around(self, points: ArrayLike, reach: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Like :meth:`near_points` over the ``(2 reach + 1)^dim`` cells around each point."""
        cells = self.cells_of(points)
        if reach == 0:
            return self.listed(self._flat(cells))
        dim = len(self.shape)
        offs = np.stack(
            np.meshgrid(*[np.arange(-reach, reach + 1)] * dim, indexing="ij"), -1
        ).reshape(-1, dim)
        multi = (cells[:, None, :] + offs[None, :, :]).reshape(-1, dim)
        multi = np.clip(multi, 0, np.asarray(self.shape) - 1)
        owner, obs = self.listed(self._flat(multi))
        return owner // len(offs), obs


def segments_clear(
    a: ArrayLike,
    b: ArrayLike,
    centers: ArrayLike,
    radii: ArrayLike,
    *,
    tol: ArrayLike = 0.0,
    exclude: ArrayLike | None = None,
    grid: ObstacleGrid | None = None,
) -> NDArray[np.bool_]:
    """Whether each closed segment ``a[s] -> b[s]`` clears every obstacle by more than
    ``tol[s]`` (exact: closest-point distance, no sampling).

    Parameters
    ----------
    a, b : array_like, shape (S, dim)
        Segment ends.
    centers, radii : array_like, shapes (m, dim), (m,)
        Obstacles.
    tol : float or array_like, shape (S,)
        Required clearance; a segment is blocked by obstacle ``k`` when its distance to the
        centre is ``<= radii[k] + tol``.
    exclude : array_like of int, shape (S, k), optional
        Obstacles each segment ignores (``-1``: none), e.g. the circles it is tangent to.
    grid : ObstacleGrid, optional
        An index of the same obstacles with ``pad >= max(tol)``. Without it every segment is
        tested against every obstacle (memory ``S * m``, in chunks). With it each segment is
        marched in steps of one cell and tested against the obstacles listed around each step
        (one cell when ``grid.pad >= grid.cell + max(tol)``, else the ``3^dim`` block): every
        obstacle that can come within ``tol`` of the segment is tested, so the result is the
        same.

    Returns
    -------
    ndarray of bool, shape (S,)

    Examples
    --------
    >>> segments_clear([[0, 0], [0, 2]], [[4, 0], [4, 2]], [[2, 0.5]], [1.0]).tolist()
    [False, True]
    """
    c = np.asarray(centers, dtype=float)
    r = np.asarray(radii, dtype=float)
    pa = np.atleast_2d(np.asarray(a, dtype=float))
    pb = np.atleast_2d(np.asarray(b, dtype=float))
    n = len(pa)
    tl = np.broadcast_to(np.asarray(tol, dtype=float), (n,))
    out = np.ones(n, dtype=bool)
    if len(r) == 0 or n == 0:
        return out
    ex = (
        np.full((n, 0), -1, dtype=np.intp)
        if exclude is None
        else np.asarray(exclude, dtype=np.intp).reshape(n, -1)
    )
    if grid is not None and float(tl.max()) > grid.pad:
        raise ValueError(f"grid pad {grid.pad} below the tolerance {float(tl.max())}")
    _clear_in_chunks(out, _Segments(pa, pb - pa, tl, ex), c, r, grid)
    return out


@dataclass(frozen=True)
class _Segments:
    """A batch of segments ``pa[s] -> pa[s] + d[s]``, each with its clearance ``tl[s]`` and
    the obstacles ``ex[s]`` it ignores (``-1``: none); ``segs[lo:hi]`` is a chunk."""

    pa: NDArray[np.float64]
    d: NDArray[np.float64]
    tl: NDArray[np.float64]
    ex: NDArray[np.intp]

    def __getitem__(self, sl: slice) -> _Segments:
        return _Segments(self.pa[sl], self.d[sl], self.tl[sl], self.ex[sl])


def _clear_in_chunks(
    out: NDArray[np.bool_],
    segs: _Segments,
    c: NDArray[np.float64],
    r: NDArray[np.float64],
    grid: ObstacleGrid | None,
) -> None:
    """:func:`segments_clear` over chunks of segments, into ``out`` (brute force without a
    grid: ``S * m`` memory per chunk; marching with one)."""
    step = max(1, _SEGMENT_CHUNK // (len(r) if grid is None else 1))
    for lo in range(0, len(out), step):
        sl = slice(lo, lo + step)
        if grid is None:
            out[sl] = _clear_brute(segs[sl], c, r)
        else:
            out[sl] = _clear_marching(segs[sl], c, r, grid)


def segment_meets(
    pa: Sequence[float], pb: Sequence[float], obstacles: Iterable[tuple[Any, ...]]
) -> bool:
    """Whether the closed segment ``[pa, pb]`` comes within reach of an obstacle: the distance
    from its centre to the segment's closest point is at most its radius.

    The scalar form of the exact segment test, in plain Python floats (cheaper than a NumPy
    call for the few obstacles a state or a grid cell sees): the OMPL motion validator and
    :meth:`ScalarIndex.segment_hit` both use it. Each obstacle is a tuple whose first item is
    its centre and whose last item is its squared radius.

    Examples
    --------
    >>> segment_meets([0.0, 0.0], [4.0, 0.0], [((2.0, 1.0), 1.0)])  # tangent: meets
    True
    >>> segment_meets([0.0, 0.0], [4.0, 0.0], [((2.0, 1.5), 1.0)])
    False
    """
    d = len(pa)
    ab = [pb[i] - pa[i] for i in range(d)]
    ll = 0.0
    for v in ab:
        ll += v * v
    for o in obstacles:
        c, r2 = o[0], o[-1]
        rel = [c[i] - pa[i] for i in range(d)]
        t = 0.0
        for u, v in zip(rel, ab, strict=True):
            t += u * v
        t = 0.0 if (t <= 0.0 or ll == 0.0) else (1.0 if t >= ll else t / ll)
        s = 0.0
        for u, v in zip(rel, ab, strict=True):
            w = u - t * v
            s += w * w
        if s <= r2:
            return True
    return False


def point_meets(p: Sequence[float], obstacles: Iterable[tuple[Any, ...]]) -> bool:
    """Whether the point ``p`` lies in or on an obstacle: its squared distance to the centre is
    at most the squared radius.

    The scalar point test beside :func:`segment_meets` (the same obstacle tuples: centre first,
    squared radius last): the OMPL validity checker and :meth:`ScalarIndex.point_hit` both use
    it.

    Examples
    --------
    >>> point_meets([3.0, 0.0], [((2.0, 0.0), 1.0)])  # on the circle: meets
    True
    >>> point_meets([3.5, 0.0], [((2.0, 0.0), 1.0)])
    False
    """
    for o in obstacles:
        c, r2 = o[0], o[-1]
        s = 0.0
        for v, cv in zip(p, c, strict=True):
            s += (v - cv) * (v - cv)
        if s <= r2:
            return True
    return False


def _clear_brute(
    segs: _Segments, c: NDArray[np.float64], r: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Every (segment, obstacle) pair at once: blocked when the obstacle (not excluded) comes
    within the segment's tol."""
    s, m = len(segs.pa), len(r)
    seg = np.repeat(np.arange(s), m)
    obs = np.tile(np.arange(m), s)
    rel = c[obs] - segs.pa[seg]
    dd = segs.d[seg]
    lls = np.sum(segs.d * segs.d, axis=1)[seg]
    t = np.divide(np.sum(rel * dd, axis=1), lls, out=np.zeros(len(seg)), where=lls > 0)
    t = np.clip(t, 0.0, 1.0)
    dist = np.linalg.norm(rel - t[:, None] * dd, axis=1)
    hit = ~(dist > r[obs] + segs.tl[seg])
    for col in segs.ex.T:
        hit &= col[seg] != obs
    return np.asarray(~hit.reshape(s, m).any(axis=1))


def _clear_marching(
    segs: _Segments, c: NDArray[np.float64], r: NDArray[np.float64], grid: ObstacleGrid
) -> NDArray[np.bool_]:
    from leadfollow.planner.kernels import march_clear  # numba: imported only when needed

    h = grid.cell
    reach = 0 if grid.pad >= h + float(segs.tl.max()) else 1
    out = np.ones(len(segs.pa), dtype=bool)
    march_clear(
        np.ascontiguousarray(segs.pa),
        np.ascontiguousarray(segs.d),
        np.ascontiguousarray(segs.tl),
        np.ascontiguousarray(segs.ex, dtype=np.intp),
        c,
        r,
        grid.origin,
        h,
        np.asarray(grid.shape, dtype=np.intp),
        grid.start,
        grid.items,
        reach,
        out,
    )
    return out


class ScalarIndex:
    """One-at-a-time point and segment tests in plain Python floats through a workspace's
    grid, for callers that test a single state per call (OMPL's validity checker and motion
    validator): a NumPy call costs more than these loops.

    The arithmetic is that of the brute-force loops over every obstacle (a point is inside
    when its squared distance to the centre is ``<= r**2``; a segment hits when the squared
    distance from the centre to its closest point is ``<= r**2``), run over the obstacles
    listed in the grid cells the point or segment meets: the same answers, exactly.

    Examples
    --------
    >>> ws = Workspace((0, 0), (10, 10), centers=[(2, 2), (8, 8)], radii=[1, 1])
    >>> idx = ScalarIndex(ws)
    >>> idx.point_hit([2.5, 2.0]), idx.point_hit([5.0, 5.0])
    (True, False)
    >>> idx.segment_hit([0.0, 5.0], [10.0, 5.0]), idx.segment_hit([0.0, 0.0], [10.0, 10.0])
    (False, True)
    """

    def __init__(self, workspace: Workspace) -> None:
        grid = workspace.grid
        self._grid = grid
        self._dim = workspace.dim
        self._origin = tuple(float(v) for v in grid.origin)
        self._cell = grid.cell
        self._shape = grid.shape
        self._strides = tuple(int(np.prod(grid.shape[k + 1 :])) for k in range(self._dim))
        obs = [
            (tuple(float(v) for v in c), float(r), float(r) * float(r))
            for c, r in zip(workspace.centers, workspace.radii, strict=True)
        ]
        self._obs = obs
        items = grid.items.tolist()
        st = grid.start.tolist()
        self._cells = [tuple(obs[k] for k in items[st[c] : st[c + 1]]) for c in range(len(st) - 1)]

    def _axis(self, v: float, k: int) -> int:
        i = math.floor((v - self._origin[k]) / self._cell)
        n = self._shape[k]
        return 0 if i < 0 else (n - 1 if i >= n else i)

    def point_hit(self, p: list[float]) -> bool:
        """Whether ``p`` lies in or on an obstacle."""
        flat = 0
        for k in range(self._dim):
            flat += self._axis(p[k], k) * self._strides[k]
        return point_meets(p, self._cells[flat])

    def segment_hit(self, pa: list[float], pb: list[float]) -> bool:
        """Whether the closed segment ``[pa, pb]`` meets an obstacle."""
        d = self._dim
        ranges = []
        count = 1
        for k in range(d):
            lo, hi = (pa[k], pb[k]) if pa[k] <= pb[k] else (pb[k], pa[k])
            i0, i1 = self._axis(lo, k), self._axis(hi, k)
            ranges.append(
                range(i0 * self._strides[k], (i1 + 1) * self._strides[k], self._strides[k])
            )
            count *= i1 - i0 + 1
        if count <= 3**d:  # the cells of the segment's bounding box
            cand = [o for cell in _flat_cells(ranges) for o in self._cells[cell]]
        else:  # a long segment: the obstacles listed around steps of one cell along it
            length = math.dist(pa, pb)
            n = max(1, math.ceil(length / self._grid.cell))
            steps = np.arange(n + 1) / n
            pts = np.asarray(pa)[None, :] + steps[:, None] * (np.asarray(pb) - np.asarray(pa))
            cand = [self._obs[k] for k in np.unique(self._grid.around(pts, 1)[1]).tolist()]
        return segment_meets(pa, pb, cand)

    def clearance(self, p: list[float]) -> float:
        """Distance from ``p`` to the nearest obstacle surface (every obstacle is looked at)."""
        best = math.inf
        for c, r, _ in self._obs:
            best = min(best, math.dist(p, c) - r)
        return best


def _flat_cells(ranges: list[range]) -> list[int]:
    cells = [0]
    for rg in ranges:
        cells = [c + o for c in cells for o in rg]
    return cells


@dataclass(frozen=True, eq=False)
class Workspace:
    """A bounded box with circular/spherical obstacles.

    Parameters
    ----------
    lower, upper : sequence of float
        Box corners; their length is the dimension (2 or 3).
    centers : array_like, shape (m, dim)
        Obstacle centres.
    radii : array_like, shape (m,)
        Obstacle radii, all positive.

    Notes
    -----
    A point is *free* when it lies in the closed box and strictly outside every obstacle
    (distance to every centre greater than the radius). A segment is free when both its ends
    are in the box (the box is convex, so the whole segment is) and its distance to every
    centre exceeds that obstacle's radius: an exact test, no sampling along the segment.
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    centers: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    radii: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        lo = tuple(float(v) for v in self.lower)
        hi = tuple(float(v) for v in self.upper)
        if len(lo) not in (2, 3) or len(hi) != len(lo):
            raise PlannerInputError("workspace.bounds", [lo, hi], "two corners of 2 or 3 numbers")
        if not all(np.isfinite(lo + hi)):
            raise PlannerInputError("workspace.bounds", [lo, hi], "finite numbers")
        if not all(h > lo_ for lo_, h in zip(lo, hi, strict=True)):
            raise PlannerInputError("workspace.bounds", [lo, hi], "lower corner below upper")
        dim = len(lo)
        c = (
            np.asarray(self.centers, dtype=float).reshape(-1, dim)
            if np.size(self.centers)
            else np.zeros((0, dim))
        )
        r = np.asarray(self.radii, dtype=float).reshape(-1)
        if len(r) != len(c):
            raise PlannerInputError("workspace.obstacles", len(r), f"{len(c)} radii")
        if not (np.isfinite(c).all() and np.isfinite(r).all()):
            raise PlannerInputError("workspace.obstacles", "non-finite", "finite numbers")
        if (r <= 0).any():
            raise PlannerInputError("workspace.obstacles.radius", float(r[r <= 0][0]), "> 0")
        c.setflags(write=False)
        r.setflags(write=False)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "radii", r)

    @property
    def dim(self) -> int:
        """Number of spatial dimensions (2 or 3)."""
        return len(self.lower)

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles."""
        return len(self.radii)

    def in_bounds(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point lies in the closed box."""
        p = _as_points(points, self.dim)
        return np.all((p >= self.lower) & (p <= self.upper), axis=1)

    def surface_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance from each point to each obstacle surface, shape ``(n, m)``.

        Negative inside an obstacle.
        """
        p = _as_points(points, self.dim)
        return np.linalg.norm(p[:, None, :] - self.centers[None, :, :], axis=2) - self.radii

    @cached_property
    def grid(self) -> ObstacleGrid:
        """The obstacles indexed in an :class:`ObstacleGrid` over the box (built on first use;
        the point and segment tests use it above :data:`GRID_MIN_OBSTACLES` obstacles)."""
        # A hair of padding absorbs rounding in the cell arithmetic (a superset is safe).
        pad = 1e-9 * float(np.linalg.norm(np.subtract(self.upper, self.lower)))
        return ObstacleGrid.build(self.centers, self.radii, self.lower, self.upper, pad=pad)

    @cached_property
    def scalar_index(self) -> ScalarIndex:
        """A :class:`ScalarIndex` over :attr:`grid` (built on first use)."""
        return ScalarIndex(self)

    @property
    def indexed(self) -> bool:
        """Whether point and segment tests go through :attr:`grid`."""
        return self.n_obstacles > GRID_MIN_OBSTACLES

    def clearance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance from each point to the nearest obstacle surface (inf without obstacles)."""
        p = _as_points(points, self.dim)
        if self.n_obstacles == 0:
            return np.full(len(p), np.inf)
        step = max(1, 1_000_000 // self.n_obstacles)  # bounded memory for many obstacles
        return np.concatenate(
            [self.surface_distance(p[i : i + step]).min(axis=1) for i in range(0, len(p), step)]
        )

    def point_free(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point is in the box and strictly outside every obstacle."""
        p = _as_points(points, self.dim)
        if not self.indexed:
            return self.in_bounds(p) & (self.clearance(p) > 0)
        pt, obs = self.grid.near_points(p)
        gap = np.linalg.norm(p[pt] - self.centers[obs], axis=1) - self.radii[obs]
        inside = np.zeros(len(p), dtype=bool)
        inside[pt[~(gap > 0)]] = True
        return self.in_bounds(p) & ~inside

    def segment_free(self, a: ArrayLike, b: ArrayLike) -> bool:
        """Exact test: the closed segment ``[a, b]`` misses every obstacle and stays in the box."""
        ends = np.vstack([_as_points(a, self.dim), _as_points(b, self.dim)])
        if not self.in_bounds(ends).all():
            return False
        if self.n_obstacles == 0:
            return True
        if self.indexed:
            return bool(
                segments_clear(ends[:1], ends[1:], self.centers, self.radii, grid=self.grid)[0]
            )
        return bool((point_segment_distance(self.centers, ends[0], ends[1]) > self.radii).all())

    def segments_free(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.bool_]:
        """Exact test of many segments ``a[s] -> b[s]`` at once (the test of
        :meth:`segment_free`, vectorised over segments and obstacles, in blocks of bounded
        memory).

        Examples
        --------
        >>> ws = Workspace(lower=(0, 0), upper=(10, 10), centers=[(5, 5)], radii=[1])
        >>> ws.segments_free([[0, 5], [0, 0]], [[10, 5], [10, 0]]).tolist()
        [False, True]
        """
        pa, pb = _as_points(a, self.dim), _as_points(b, self.dim)
        free = self.in_bounds(pa) & self.in_bounds(pb)
        m = self.n_obstacles
        if m == 0:
            return free
        block = max(1, 2_000_000 // m)
        for lo in range(0, len(pa), block):
            sl = slice(lo, lo + block)
            d = pb[sl] - pa[sl]
            rel = self.centers[None, :, :] - pa[sl, None, :]
            ll = np.sum(d * d, axis=1)[:, None]
            num = np.sum(rel * d[:, None, :], axis=2)
            t = np.clip(np.divide(num, ll, out=np.zeros_like(num), where=ll > 0), 0.0, 1.0)
            dist = np.linalg.norm(rel - t[..., None] * d[:, None, :], axis=2)
            free[sl] &= (dist > self.radii[None, :]).all(axis=1)
        return free

    def path_free(self, waypoints: ArrayLike) -> bool:
        """Whether every segment of a polyline is free (vectorised over segments and obstacles)."""
        w = _as_points(waypoints, self.dim)
        if not self.in_bounds(w).all():
            return False
        if self.n_obstacles == 0 or len(w) < 2:
            return bool(len(w) >= 1 and (self.clearance(w) > 0).all())
        if self.indexed:
            return bool(
                segments_clear(w[:-1], w[1:], self.centers, self.radii, grid=self.grid).all()
            )
        return bool((self.path_clearance(w) > 0).all())

    def path_clearance(self, waypoints: ArrayLike) -> NDArray[np.float64]:
        """Per-segment minimum distance to obstacle surfaces, shape ``(n_segments,)``."""
        w = _as_points(waypoints, self.dim)
        step = max(1, 1_000_000 // max(self.n_obstacles, 1))  # bounded memory
        return np.concatenate(
            [
                self._segment_clearance(w[i : i + step + 1])
                for i in range(0, max(len(w) - 1, 1), step)
            ]
        )

    def _segment_clearance(self, w: NDArray[np.float64]) -> NDArray[np.float64]:
        a = w[:-1, None, :]
        d = (w[1:] - w[:-1])[:, None, :]
        rel = self.centers[None, :, :] - a
        ll = np.broadcast_to(np.sum(d * d, axis=2), rel.shape[:2])
        num = np.sum(rel * d, axis=2)
        t = np.divide(num, ll, out=np.zeros_like(num), where=ll > 0)
        t = np.clip(t, 0.0, 1.0)
        dist = np.linalg.norm(rel - t[..., None] * d, axis=2) - self.radii[None, :]
        return dist.min(axis=1)
