"""Indexed geometry (ObstacleGrid, segments_clear, Workspace above GRID_MIN_OBSTACLES) gives
exactly the brute-force answers, in 2-D and 3-D, including tangent and boundary cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.planner.geometry import (
    GRID_MIN_OBSTACLES,
    ObstacleGrid,
    ScalarIndex,
    Workspace,
    segments_clear,
)


def random_layout(rng: np.random.Generator, dim: int, m: int, side: float = 30.0):
    centers = rng.uniform(-1.0, side + 1.0, (m, dim))  # some stick out of the box
    radii = rng.uniform(0.05, 2.5, m)
    return Workspace((0.0,) * dim, (side,) * dim, centers, radii)


def tangent_segments(rng, ws: Workspace, n: int):
    """Segments through a point exactly on an obstacle surface, along the tangent plane."""
    k = rng.integers(0, ws.n_obstacles, n)
    u = rng.normal(size=(n, ws.dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    touch = ws.centers[k] + ws.radii[k, None] * u
    t = rng.normal(size=(n, ws.dim))
    t -= np.sum(t * u, axis=1, keepdims=True) * u  # tangent direction
    t *= rng.uniform(0.1, 5.0, (n, 1)) / np.linalg.norm(t, axis=1, keepdims=True)
    return touch - t, touch + t, touch


def brute_point_free(ws: Workspace, p: np.ndarray) -> np.ndarray:
    gap = np.linalg.norm(p[:, None, :] - ws.centers[None], axis=2) - ws.radii
    return ws.in_bounds(p) & ~(~(gap > 0)).any(axis=1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segments_clear_grid_equals_brute_force(dim, seed):
    rng = np.random.default_rng(seed)
    ws = random_layout(rng, dim, 300)
    c, r = ws.centers, ws.radii
    a = rng.uniform(0, 30, (3000, dim))
    b = np.clip(a + rng.normal(0, rng.choice([0.5, 3.0, 20.0]), a.shape), 0, 30)
    ta, tb, _ = tangent_segments(rng, ws, 1000)
    a, b = np.vstack([a, ta, a[:50]]), np.vstack([b, tb, a[:50]])  # + zero-length segments
    tol = rng.choice([0.0, 1e-9, 0.3], len(a))
    exclude = rng.integers(-1, len(r), (len(a), 2))
    for grid, t in [
        (ws.grid, np.zeros(len(a))),  # the workspace's (pad ~0: 3^dim cells per step)
        (ObstacleGrid.build(c, r, ws.lower, ws.upper, pad=0.3), tol),
        (ObstacleGrid.build(c, r, ws.lower, ws.upper, pad=4.0, cell=3.0), tol),  # one cell
        (ObstacleGrid.build(c, r, ws.lower, ws.upper, pad=0.3, cell=100.0), tol),  # 1 cell
    ]:
        brute = segments_clear(a, b, c, r, tol=t, exclude=exclude)
        indexed = segments_clear(a, b, c, r, tol=t, exclude=exclude, grid=grid)
        np.testing.assert_array_equal(indexed, brute)
    # Tangent segments touch their obstacle up to rounding: either answer is possible, and
    # the index must give the brute-force one (checked above); both occur.
    tangent = segments_clear(ta, tb, c, r, grid=ws.grid)
    np.testing.assert_array_equal(tangent, segments_clear(ta, tb, c, r))


def test_segments_clear_refuses_a_grid_padded_below_the_tolerance():
    g = ObstacleGrid.build([[1.0, 1.0]], [0.5], (0, 0), (4, 4), pad=0.0)
    with pytest.raises(ValueError, match="pad"):
        segments_clear([[0, 0]], [[4, 4]], [[1.0, 1.0]], [0.5], tol=0.1, grid=g)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [3, 4])
def test_indexed_workspace_equals_brute_force(dim, seed):
    rng = np.random.default_rng(seed)
    ws = random_layout(rng, dim, 400)
    assert ws.indexed and ws.n_obstacles > GRID_MIN_OBSTACLES
    small = Workspace(
        ws.lower, ws.upper, ws.centers[:GRID_MIN_OBSTACLES], ws.radii[:GRID_MIN_OBSTACLES]
    )
    assert not small.indexed
    _, _, touch = tangent_segments(rng, ws, 500)
    pts = np.vstack([rng.uniform(-1, 31, (4000, dim)), touch, ws.centers[:20]])
    np.testing.assert_array_equal(ws.point_free(pts), brute_point_free(ws, pts))
    np.testing.assert_array_equal(ws.clearance(pts), ws.surface_distance(pts).min(axis=1))
    a = rng.uniform(0, 30, (600, dim))
    b = np.clip(a + rng.normal(0, 4.0, a.shape), 0, 30)
    ta, tb, _ = tangent_segments(rng, ws, 200)
    inside = ws.in_bounds(ta) & ws.in_bounds(tb)
    a, b = np.vstack([a, ta[inside]]), np.vstack([b, tb[inside]])
    brute = segments_clear(a, b, ws.centers, ws.radii)
    got = np.array([ws.segment_free(x, y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_array_equal(got, brute)
    for k in range(0, 600, 50):  # polylines: free iff every segment is
        w = np.vstack([a[k], b[k], b[k + 1]])
        expect = bool((ws.path_clearance(w) > 0).all())
        assert ws.path_free(w) == expect


@given(
    dim=st.sampled_from([2, 3]),
    seed=st.integers(0, 2**32 - 1),
    pad=st.floats(0.0, 3.0),
    cell=st.one_of(st.none(), st.floats(0.3, 40.0)),
)
@settings(max_examples=40, deadline=None)
def test_grid_lists_every_obstacle_within_pad(dim, seed, pad, cell):
    rng = np.random.default_rng(seed)
    ws = random_layout(rng, dim, 60, side=20.0)
    g = ObstacleGrid.build(ws.centers, ws.radii, ws.lower, ws.upper, pad=pad, cell=cell)
    p = rng.uniform(0, 20, (500, dim))
    near = np.linalg.norm(p[:, None] - ws.centers[None], axis=2) <= ws.radii + pad
    listed = np.zeros_like(near)
    pt, obs = g.near_points(p)
    listed[pt, obs] = True
    assert not (near & ~listed).any()


def python_point_hit(ws: Workspace, p) -> bool:
    for c, r in zip(ws.centers.tolist(), ws.radii.tolist(), strict=True):
        s = 0.0
        for v, cv in zip(p, c, strict=True):
            s += (v - cv) * (v - cv)
        if s <= r * r:
            return True
    return False


def python_segment_hit(ws: Workspace, pa, pb) -> bool:
    d = ws.dim
    ab = [pb[i] - pa[i] for i in range(d)]
    ll = sum(v * v for v in ab)
    for c, r in zip(ws.centers.tolist(), ws.radii.tolist(), strict=True):
        rel = [c[i] - pa[i] for i in range(d)]
        t = 0.0
        for u, v in zip(rel, ab, strict=True):
            t += u * v
        t = 0.0 if (t <= 0.0 or ll == 0.0) else (1.0 if t >= ll else t / ll)
        s = 0.0
        for u, v in zip(rel, ab, strict=True):
            w = u - t * v
            s += w * w
        if s <= r * r:
            return True
    return False


@pytest.mark.parametrize("dim", [2, 3])
def test_scalar_index_equals_the_brute_force_loops(dim):
    rng = np.random.default_rng(10 + dim)
    ws = random_layout(rng, dim, 200)
    idx = ScalarIndex(ws)
    _, _, touch = tangent_segments(rng, ws, 300)
    for p in np.vstack([rng.uniform(0, 30, (1500, dim)), touch]).tolist():
        assert idx.point_hit(p) == python_point_hit(ws, p)
    a = rng.uniform(0, 30, (1500, dim))
    b = np.clip(a + rng.normal(0, 1.0, a.shape) * rng.choice([1.0, 15.0], (1500, 1)), 0, 30)
    ta, tb, _ = tangent_segments(rng, ws, 300)
    for x, y in zip(np.vstack([a, ta]).tolist(), np.vstack([b, tb]).tolist(), strict=True):
        assert idx.segment_hit(x, y) == python_segment_hit(ws, x, y)
