"""Workspace geometry: an axis-aligned box with disjoint-or-not circular (2-D) or spherical
(3-D) obstacles, and exact, vectorised point and segment tests against them.

All arrays are shaped ``(n, dim)`` for points and ``(m, dim)`` / ``(m,)`` for obstacle centres
and radii; nothing here loops over points in Python.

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

from dataclasses import dataclass, field

import numpy as np
from leadfollow.planner.errors import PlannerInputError
from numpy.typing import ArrayLike, NDArray

__all__ = ["Workspace", "point_segment_distance"]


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

    def clearance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance from each point to the nearest obstacle surface (inf without obstacles)."""
        p = _as_points(points, self.dim)
        if self.n_obstacles == 0:
            return np.full(len(p), np.inf)
        return self.surface_distance(p).min(axis=1)

    def point_free(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point is in the box and strictly outside every obstacle."""
        p = _as_points(points, self.dim)
        return self.in_bounds(p) & (self.clearance(p) > 0)

    def segment_free(self, a: ArrayLike, b: ArrayLike) -> bool:
        """Exact test: the closed segment ``[a, b]`` misses every obstacle and stays in the box."""
        ends = np.vstack([_as_points(a, self.dim), _as_points(b, self.dim)])
        if not self.in_bounds(ends).all():
            return False
        if self.n_obstacles == 0:
            return True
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
        return bool((self.path_clearance(w) > 0).all())

    def path_clearance(self, waypoints: ArrayLike) -> NDArray[np.float64]:
        """Per-segment minimum distance to obstacle surfaces, shape ``(n_segments,)``."""
        w = _as_points(waypoints, self.dim)
        a = w[:-1, None, :]
        d = (w[1:] - w[:-1])[:, None, :]
        rel = self.centers[None, :, :] - a
        ll = np.broadcast_to(np.sum(d * d, axis=2), rel.shape[:2])
        num = np.sum(rel * d, axis=2)
        t = np.divide(num, ll, out=np.zeros_like(num), where=ll > 0)
        t = np.clip(t, 0.0, 1.0)
        dist = np.linalg.norm(rel - t[..., None] * d, axis=2) - self.radii[None, :]
        return dist.min(axis=1)
