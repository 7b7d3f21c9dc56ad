"""Tests for leadfollow.planner.optimal: closed forms, a visibility-graph baseline, properties, bad
input."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.optimal import (
    EXACT_MAX_OBSTACLES,
    EXACT_MAX_PAIRS,
    OptimalPath,
    OptimumSkipped,
    optimality_gap,
    shortest_path,
)
from scipy.sparse.csgraph import dijkstra

TOL = 1e-9
BOX = 10.0


# ----------------------------------------------------------------------------- helpers


def one_circle_length(s, g, c, r, through_ccw_from_start: bool) -> float:
    """Closed form for one circle: tangent from s, arc, tangent to g.

    The arc goes counter-clockwise (seen from the centre) from the start's side to the goal's
    side when ``through_ccw_from_start``, else clockwise. With ``d = |p - c|`` each tangent has
    length ``sqrt(d^2 - r^2)`` and its tangent point is ``arccos(r / d)`` away (at the centre)
    from the direction of ``p``; the arc is the angle between the directions of ``s`` and ``g``
    (on the chosen side) minus those two offsets.
    """
    s, g, c = (np.asarray(v, dtype=float) for v in (s, g, c))
    ds, dg = np.linalg.norm(s - c), np.linalg.norm(g - c)
    phs = math.atan2(*(s - c)[::-1])
    phg = math.atan2(*(g - c)[::-1])
    sep = (phg - phs) % (2 * math.pi)
    if not through_ccw_from_start:
        sep = 2 * math.pi - sep
    arc = sep - math.acos(r / ds) - math.acos(r / dg)
    assert arc >= 0
    return math.sqrt(ds**2 - r**2) + math.sqrt(dg**2 - r**2) + r * arc


def visibility_baseline(ws: Workspace, s, g, n: int = 13) -> float:
    """Shortest polyline through a lattice of free points (+ start, goal): a feasible upper bound.

    Edges are exact free segments (``Workspace.segment_free`` semantics, vectorised), so every
    path it finds is collision-free and at least as long as the optimum.
    """
    lo, hi = np.asarray(ws.lower), np.asarray(ws.upper)
    axes = [np.linspace(lo[k], hi[k], n + 2)[1:-1] for k in range(2)]
    grid = np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)
    pts = np.vstack([s, g, grid[ws.point_free(grid)]])
    i, j = np.triu_indices(len(pts), k=1)
    a, d = pts[i], pts[j] - pts[i]
    rel = ws.centers[None, :, :] - a[:, None, :]
    ll = np.sum(d * d, axis=1)[:, None]
    dot = np.sum(rel * d[:, None, :], axis=2)
    t = np.clip(np.divide(dot, ll, out=np.zeros_like(dot), where=ll > 0), 0.0, 1.0)
    dist = np.linalg.norm(rel - t[..., None] * d[:, None, :], axis=2)
    free = (dist > ws.radii).all(axis=1) if ws.n_obstacles else np.ones(len(i), dtype=bool)
    w = np.full((len(pts), len(pts)), np.inf)
    w[i[free], j[free]] = np.linalg.norm(d[free], axis=1)
    w[j[free], i[free]] = w[i[free], j[free]]
    return float(dijkstra(w, indices=0)[1])


def polyline_length(w: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())


def check_path(ws: Workspace, s, g, p: OptimalPath) -> None:
    """The polyline is a faithful picture of a collision-free path of length ``p.length``."""
    w = p.waypoints
    assert w.shape[1] == 2 and len(w) >= 2
    np.testing.assert_array_equal(w[0], s)
    np.testing.assert_array_equal(w[-1], g)
    assert p.exact
    assert ws.in_bounds(w).all()
    if ws.n_obstacles:
        # Every vertex is outside every obstacle (arc points lie on their circle: distance 0).
        assert (ws.clearance(w) >= -TOL).all()
    # Chords of 0.25-rad arcs are >= sin(0.125)/0.125 of the arc; tangent segments are exact.
    plen = polyline_length(w)
    assert plen <= p.length + TOL
    assert plen >= p.length * math.sin(0.125) / 0.125 - TOL
    for a, b in itertools.pairwise(w):
        if ws.n_obstacles:
            on_a = np.abs(np.linalg.norm(a - ws.centers, axis=1) - ws.radii) < 1e-7
            on_b = np.abs(np.linalg.norm(b - ws.centers, axis=1) - ws.radii) < 1e-7
            same = np.flatnonzero(on_a & on_b)
        else:
            same = np.zeros(0, dtype=int)
        if len(same):  # an arc chord: short, and the arc midpoint is clear of the others
            k = same[0]
            r, c = ws.radii[k], ws.centers[k]
            assert np.linalg.norm(b - a) <= 2 * r * math.sin(0.125) + TOL
            mid = (a + b) / 2 - c
            mid = c + r * mid / np.linalg.norm(mid)
            assert ws.in_bounds(mid)[0]
            assert ws.clearance(mid)[0] >= -TOL
        else:  # a tangent segment (or the straight line): collision-free up to rounding
            assert ws.path_clearance(np.vstack([a, b]))[0] >= -TOL if ws.n_obstacles else True


def length_or_inf(ws: Workspace, s, g) -> float:
    try:
        return shortest_path(ws, s, g).length
    except PlanningError:
        return math.inf


# ----------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize(
    ("start", "goal"),
    [((0, 0), (3, 4)), ((1, 1), (1, 1)), ((0, 10), (10, 0)), ((2.5, 7.25), (9.5, 0.5))],
)
def test_no_obstacles_is_straight_line(start, goal):
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX))
    p = shortest_path(ws, start, goal)
    assert p.length == pytest.approx(math.dist(start, goal), abs=TOL)
    assert p.exact
    np.testing.assert_array_equal(p.waypoints, [start, goal])


def centred_circle_formula(dd: float, r: float) -> float:
    """Start and goal ``dd`` apart, a circle of radius ``r`` centred on their midpoint.

    With ``h = dd / 2``: each tangent has length ``sqrt(h^2 - r^2)``; at the centre, each tangent
    point is ``arccos(r / h)`` from the direction of its end point, and start and goal are
    ``pi`` apart, so the arc is ``pi - 2 arccos(r / h)``.
    """
    h = dd / 2
    return 2 * math.sqrt(h**2 - r**2) + r * (math.pi - 2 * math.acos(r / h))


@pytest.mark.parametrize(("dd", "r"), [(8.0, 1.0), (8.0, 3.9), (6.0, 0.5), (9.9, 2.0), (4.0, 1.99)])
def test_centred_circle_closed_form(dd, r):
    c = np.array([5.0, 5.0])
    half = np.array([dd / 2, 0.0])
    s, g = c - half, c + half
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[c], radii=[r])
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(centred_circle_formula(dd, r), rel=1e-12)
    assert p.length == pytest.approx(one_circle_length(s, g, c, r, True), rel=1e-12)
    check_path(ws, s, g, p)


@given(
    dd=st.floats(0.5, 9.0),
    frac=st.floats(0.01, 0.99),
    angle=st.floats(-math.pi, math.pi),
)
@settings(max_examples=60, deadline=None)
def test_centred_circle_closed_form_any_orientation(dd, frac, angle):
    r = frac * dd / 2
    c = np.array([5.0, 5.0])
    u = np.array([math.cos(angle), math.sin(angle)])
    s, g = c - dd / 2 * u, c + dd / 2 * u
    ws = Workspace(lower=(-1, -1), upper=(11, 11), centers=[c], radii=[r])
    assert shortest_path(ws, s, g).length == pytest.approx(centred_circle_formula(dd, r), rel=1e-9)


def test_formula_limits():
    # r -> 0: straight line; r -> D/2: half the circumference (start and goal on the circle).
    assert centred_circle_formula(8.0, 1e-12) == pytest.approx(8.0)
    assert centred_circle_formula(8.0, 4.0) == pytest.approx(4.0 * math.pi)


@pytest.mark.parametrize(
    ("center", "radius"), [((5, 7), 1.5), ((5, 3.5), 1.49), ((2, 8), 2.9), ((9.5, 5), 0.4)]
)
def test_circle_off_the_line_is_straight(center, radius):
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[center], radii=[radius])
    s, g = (1.0, 5.0), (9.0, 5.0)
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(8.0, abs=TOL)
    assert len(p.waypoints) == 2


def test_grazing_circle_costs_nothing():
    # The straight line touches the circle (distance == radius), so it is not free; the
    # tangent-graph path has the same length (split at the grazing point).
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[(5, 6)], radii=[1])
    p = shortest_path(ws, (0, 5), (10, 5))
    assert not ws.segment_free((0, 5), (10, 5))
    assert p.length == pytest.approx(10.0, abs=1e-9)


def two_circles_formula(a: float, r: float, span: float) -> float:
    """Equal circles centred at ``a`` and ``span - a`` on the line from 0 to ``span``.

    Path: tangent from the start (length ``sqrt(a^2 - r^2)``), arc ``arcsin(r / a)`` up to the
    top of circle 1, the outer bitangent along ``y = r`` (length ``span - 2a``), then the mirror
    image. Valid whether the circles are apart or overlap.
    """
    return 2 * math.sqrt(a**2 - r**2) + 2 * r * math.asin(r / a) + (span - 2 * a)


@pytest.mark.parametrize(
    ("a", "r", "span"),
    [
        (3.0, 1.0, 10.0),  # apart (gap 2)
        (3.0, 1.9, 10.0),  # apart (gap 0.2)
        (4.0, 1.5, 10.0),  # overlapping
        (4.5, 1.2, 10.0),  # heavily overlapping
    ],
)
def test_two_circles_closed_form(a, r, span):
    y = 5.0
    s, g = (0.0, y), (span, y)
    ws = Workspace(lower=(0, 0), upper=(span, BOX), centers=[(a, y), (span - a, y)], radii=[r, r])
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(two_circles_formula(a, r, span), rel=1e-12)
    check_path(ws, s, g, p)


def test_two_circles_inner_bitangent():
    # Circles on opposite sides of the line: the path weaves between them on an inner
    # bitangent. Compare to the two one-circle pieces meeting at the symmetry centre.
    r = 1.5
    c1, c2 = np.array([3.0, 4.0]), np.array([7.0, 6.0])
    s, g = np.array([0.0, 5.0]), np.array([10.0, 5.0])
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[c1, c2], radii=[r, r])
    m = (c1 + c2) / 2  # the inner bitangents cross at the midpoint (equal radii)
    assert not ws.segment_free(s, g)
    best = math.inf
    for ccw in (True, False):
        # By symmetry through m, the half path s -> m equals the half path m -> g.
        half = one_circle_length(s, m, c1, r, ccw)
        best = min(best, 2 * half)
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(best, rel=1e-12)
    check_path(ws, s, g, p)


def test_box_blocks_tangent_point_forces_long_way():
    # The short way over the top has its tangent points above the box: go under.
    c, r = (5.0, 4.5), 2.0
    s, g = (0.0, 5.0), (10.0, 5.0)
    ws = Workspace(lower=(0, 0), upper=(10, 6), centers=[c], radii=[r])
    over, under = one_circle_length(s, g, c, r, False), one_circle_length(s, g, c, r, True)
    assert over < under
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(under, rel=1e-12)
    assert (p.waypoints[1:-1, 1] < c[1]).all()
    check_path(ws, s, g, p)


def test_box_blocks_arc_apex_forces_long_way():
    # Tangent points over the top are inside the box, but the arc between them is not.
    c, r = (10.0, 4.0), 2.0
    s, g = (7.5, 4.2), (12.5, 4.2)
    ws = Workspace(lower=(0, 0), upper=(20, 5.9), centers=[c], radii=[r])
    over, under = one_circle_length(s, g, c, r, False), one_circle_length(s, g, c, r, True)
    assert over < under
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(under, rel=1e-12)
    check_path(ws, s, g, p)
    # With room above the apex, the short way is taken again.
    ws_tall = Workspace(lower=(0, 0), upper=(20, 6.1), centers=[c], radii=[r])
    assert shortest_path(ws_tall, s, g).length == pytest.approx(over, rel=1e-12)


@pytest.mark.slow
def test_overlap_blocks_arc():
    # A second disc overlapping the top of the first makes the top arc inadmissible: the
    # result must wrap the union (longer than the single-circle optimum).
    c, r = (5.0, 5.0), 2.0
    s, g = (1.0, 5.0), (9.0, 5.0)
    single = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[c], radii=[r])
    both = Workspace(
        lower=(0, 0), upper=(BOX, BOX), centers=[c, (5.0, 7.0), (5.0, 3.0)], radii=[r, 1, 1]
    )
    p1, p2 = shortest_path(single, s, g), shortest_path(both, s, g)
    assert p2.length > p1.length + 0.1
    check_path(both, s, g, p2)
    assert p2.length <= visibility_baseline(both, np.array(s), np.array(g), n=40) + TOL


# ----------------------------------------------------------------------------- properties


@st.composite
def layouts(draw, disjoint: bool = True, max_n: int = 6):
    n = draw(st.integers(0, max_n))
    centers, radii = [], []
    for _ in range(n):
        c = np.array([draw(st.floats(0.5, BOX - 0.5)), draw(st.floats(0.5, BOX - 0.5))])
        r = draw(st.floats(0.2, 2.0))
        if disjoint and any(
            np.linalg.norm(c - c2) <= r + r2 + 1e-3 for c2, r2 in zip(centers, radii, strict=True)
        ):
            continue
        centers.append(c)
        radii.append(r)
    ws = Workspace(
        lower=(0, 0), upper=(BOX, BOX), centers=np.reshape(centers, (-1, 2)), radii=radii
    )
    pt = st.tuples(st.floats(0, BOX), st.floats(0, BOX)).map(np.array)
    s, g = draw(pt), draw(pt)
    assume(ws.point_free(np.vstack([s, g])).all())
    return ws, s, g


PROPERTY = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.slow
@pytest.mark.parametrize("disjoint", [True, False])
@given(data=st.data())
@PROPERTY
def test_bounds_against_straight_line_and_feasible_baseline(disjoint, data):
    ws, s, g = data.draw(layouts(disjoint=disjoint))
    baseline = visibility_baseline(ws, s, g)
    try:
        p = shortest_path(ws, s, g)
    except PlanningError:
        # Unreachable: then no feasible polyline exists either.
        event("unreachable")
        assert baseline == math.inf
        return
    event("reachable")
    assert p.length >= math.dist(s, g) - TOL
    assert p.length <= baseline + TOL
    check_path(ws, s, g, p)
    # Reversal symmetry.
    assert shortest_path(ws, g, s).length == pytest.approx(p.length, rel=1e-9, abs=TOL)


@given(data=st.data())
@PROPERTY
def test_adding_an_obstacle_never_shortens(data):
    ws, s, g = data.draw(layouts(disjoint=True, max_n=5))
    c = np.array([data.draw(st.floats(0.5, BOX - 0.5)), data.draw(st.floats(0.5, BOX - 0.5))])
    r = data.draw(st.floats(0.2, 2.5))
    more = Workspace(
        lower=ws.lower, upper=ws.upper, centers=np.vstack([ws.centers, c]), radii=[*ws.radii, r]
    )
    assume(more.point_free(np.vstack([s, g])).all())
    assert length_or_inf(more, s, g) >= length_or_inf(ws, s, g) - TOL


# ----------------------------------------------------------------------------- bad input

WS = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[(5, 5)], radii=[1])


@pytest.mark.parametrize(
    ("start", "goal", "error", "message"),
    [
        ((5.0, 5.5), (9, 9), PlannerInputError, "leader.start"),  # inside the obstacle
        ((4.0, 5.0), (9, 9), PlannerInputError, "leader.start"),  # on its surface
        ((1, 1), (10.5, 5), PlannerInputError, "leader.goal"),  # outside the box
        ((1, 1), (5, -0.1), PlannerInputError, "leader.goal"),  # outside the box
        ((1, 1, 1), (9, 9), PlannerInputError, "leader.start"),  # wrong dimension
        ((1, float("nan")), (9, 9), PlannerInputError, "leader.start"),
        ((1, 1), (float("inf"), 9), PlannerInputError, "leader.goal"),
        ((1, 1), "north", PlannerInputError, "leader.goal"),
    ],
)
def test_bad_endpoints(start, goal, error, message):
    with pytest.raises(error, match=re.escape(message)):
        shortest_path(WS, start, goal)


def test_bad_workspace():
    with pytest.raises(PlannerInputError, match="workspace"):
        shortest_path({"lower": (0, 0)}, (1, 1), (2, 2))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("length", "optimal", "error", "message"),
    [
        (5.0, 0.0, PlannerInputError, "optimality_gap.optimal_length"),
        (5.0, -1.0, PlannerInputError, "optimality_gap.optimal_length"),
        (5.0, math.inf, PlannerInputError, "optimality_gap.optimal_length"),
        (5.0, math.nan, PlannerInputError, "optimality_gap.optimal_length"),
        (math.nan, 1.0, PlannerInputError, "optimality_gap.length"),
        (-1.0, 1.0, PlannerInputError, "optimality_gap.length"),
    ],
)
def test_bad_gap_input(length, optimal, error, message):
    with pytest.raises(error, match=re.escape(message)):
        optimality_gap(length, optimal)


def test_optimality_gap_values():
    assert optimality_gap(12.0, 10.0) == pytest.approx(0.2)
    assert optimality_gap(10.0, 10.0) == 0.0
    assert optimality_gap(math.inf, 10.0) == math.inf


# ----------------------------------------------------------------------------- unreachable


def ring(center, radius, n, r):
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.asarray(center) + radius * np.column_stack([np.cos(ang), np.sin(ang)]), [r] * n


@pytest.mark.parametrize("which", ["goal", "start"])
def test_enclosed_by_overlapping_circles(which):
    centers, radii = ring((7, 7), 2.0, 10, 0.8)  # neighbours 1.24 apart, radii sum 1.6
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=centers, radii=radii)
    inside, outside = (7.0, 7.0), (1.0, 1.0)
    s, g = (outside, inside) if which == "goal" else (inside, outside)
    with pytest.raises(PlanningError, match="no collision-free path"):
        shortest_path(ws, s, g)


@pytest.mark.parametrize("n", [3, 8, 17])
def test_enclosed_by_touching_circles(n):
    # Neighbours exactly touching (up to rounding): zero-width gaps must not leak.
    big = 3.0
    centers, radii = ring((5, 5), big, n, big * math.sin(math.pi / n))
    ws = Workspace(lower=(-5, -5), upper=(15, 15), centers=centers, radii=radii)
    with pytest.raises(PlanningError):
        shortest_path(ws, (5, 5), (-4, -4))


def test_start_right_next_to_an_obstacle():
    # The start clears disc B by 1e-12, less than the gap tolerance: its tangents survive.
    a, b = (5.0, 5.0), (2.0, 5.0)
    s, g = (3.0 + 1e-12, 5.0), (9.0, 5.0)
    ws = Workspace(lower=(0, 0), upper=(BOX, BOX), centers=[a, b], radii=[1, 1])
    p = shortest_path(ws, s, g)
    assert p.length == pytest.approx(one_circle_length(s, g, a, 1.0, True), rel=1e-9)


@pytest.mark.parametrize(
    ("centers", "radii"),
    [
        ([(5, 2)], [3]),  # one disc across the whole box height
        ([(5, 1), (5, 3)], [1, 1]),  # two discs touching each other and both walls
        ([(5, 1)], [1.5]),  # sticks out of the bottom wall...
    ],
)
def test_wall_to_wall_barrier(centers, radii):
    ws = Workspace(lower=(0, 0), upper=(10, 4), centers=centers, radii=radii)
    if len(radii) == 1 and radii[0] == 1.5:
        # ...but leaves a gap of 1.5 above: reachable, and the path goes over the top.
        p = shortest_path(ws, (1, 0), (9, 0))
        check_path(ws, np.array([1.0, 0.0]), np.array([9.0, 0.0]), p)
        return
    with pytest.raises(PlanningError):
        shortest_path(ws, (1, 2), (9, 2))
    with pytest.raises(PlanningError):
        shortest_path(ws, (1, 0), (9, 0))  # along the wall, through the touching point


def test_disc_touching_wall_blocks_the_wall_route():
    # The disc touches the bottom wall at (5, 0): there is no way along the wall, so the
    # path must go over the top.
    ws = Workspace(lower=(0, 0), upper=(10, 10), centers=[(5, 1)], radii=[1])
    p = shortest_path(ws, (1, 0), (9, 0))
    assert p.length > 8.5
    assert p.length == pytest.approx(one_circle_length((1, 0), (9, 0), (5, 1), 1, False))


# ----------------------------------------------------------------------------- 3-D


def test_three_d_straight_line_free_is_exact():
    ws = Workspace(lower=(0, 0, 0), upper=(BOX, BOX, BOX), centers=[(5, 5, 9)], radii=[1])
    p = shortest_path(ws, (1, 1, 1), (9, 9, 1))
    assert p.exact
    assert p.length == pytest.approx(math.dist((1, 1, 1), (9, 9, 1)))


def test_three_d_blocked_returns_lower_bound():
    ws = Workspace(lower=(0, 0, 0), upper=(BOX, BOX, BOX), centers=[(5, 5, 5)], radii=[2])
    p = shortest_path(ws, (1, 1, 1), (9, 9, 9))
    assert not p.exact
    assert p.length == pytest.approx(math.dist((1, 1, 1), (9, 9, 9)))
    assert p.waypoints.shape == (2, 3)
    with pytest.raises(PlannerInputError, match=re.escape("leader.goal")):
        shortest_path(ws, (1, 1, 1), (5, 5, 6))


# ----------------------------------------------------------------------------- scenario


PAPER_CENTERS = [(12, 15), (30, 22), (22, 36), (40, 40)]
PAPER_RADII = [5, 6, 4, 4]


def test_paper_scenario_smoke():
    ws = Workspace(lower=(0, 0), upper=(50, 50), centers=PAPER_CENTERS, radii=PAPER_RADII)
    s, g = np.array([0.0, 0.0]), np.array([49.0, 49.0])
    p = shortest_path(ws, s, g)  # timed by benchmarks/suite_timings.py
    assert math.dist(s, g) <= p.length <= visibility_baseline(ws, s, g, n=25) + TOL
    check_path(ws, s, g, p)


def test_many_obstacles():
    rng = np.random.default_rng(7)
    centers = rng.uniform(2, 48, size=(50, 2))
    radii = rng.uniform(0.5, 2.5, size=50)
    ws = Workspace(lower=(0, 0), upper=(50, 50), centers=centers, radii=radii)
    s, g = np.array([0.0, 0.0]), np.array([50.0, 50.0])
    p = shortest_path(ws, s, g)
    assert math.dist(s, g) <= p.length <= visibility_baseline(ws, s, g, n=15) + TOL
    check_path(ws, s, g, p)


# ----------------------------------------------------------------------------- pruned == full


def reference_length(ws: Workspace, s, g) -> float:
    """The optimum of the unpruned tangent graph (the implementation before the pruning, kept
    in tests/_optimal_reference.py)."""
    from _optimal_reference import reference_shortest_path

    try:
        return reference_shortest_path(ws, s, g).length
    except PlanningError:
        return math.inf


@pytest.mark.parametrize("disjoint", [True, False])
@given(data=st.data())
@PROPERTY
def test_same_optimum_as_the_unpruned_graph(disjoint, data):
    ws, s, g = data.draw(layouts(disjoint=disjoint, max_n=10))
    ref, got = reference_length(ws, s, g), length_or_inf(ws, s, g)
    assert got == ref or got == pytest.approx(ref, rel=1e-9, abs=TOL)


def random_field(rng, m: int, side: float, r_lo: float, r_hi: float):
    centers = rng.uniform(0, side, (m, 2))
    radii = rng.uniform(r_lo, r_hi, m)
    ws = Workspace(lower=(0, 0), upper=(side, side), centers=centers, radii=radii)
    pts = rng.uniform(0, side, (200, 2))
    pts = pts[ws.point_free(pts)]
    return ws, pts[0], pts[1]


@pytest.mark.parametrize(
    ("seed", "m", "side", "r_lo", "r_hi"),
    [
        (0, 80, 30.0, 0.3, 1.5),  # above the one-pass size: both passes, compiled kernel
        (1, 100, 40.0, 0.5, 2.0),
        (2, 100, 25.0, 0.2, 1.0),
        (3, 90, 20.0, 0.5, 2.5),  # dense, overlapping: often unreachable
        (4, 100, 60.0, 0.1, 0.6),  # sparse: long free bitangents
        (5, 70, 30.0, 1.0, 4.0),
    ],
)
def test_many_circles_same_optimum_as_the_unpruned_graph(seed, m, side, r_lo, r_hi):
    ws, s, g = random_field(np.random.default_rng(seed), m, side, r_lo, r_hi)
    ref = reference_length(ws, s, g)
    got = length_or_inf(ws, s, g)
    assert got == ref or got == pytest.approx(ref, rel=1e-9, abs=TOL)
    if math.isfinite(got):
        check_path(ws, s, g, shortest_path(ws, s, g))


def test_grazing_and_touching_many_circles():
    # A row of 80 discs touching their neighbours (a wall with zero-width gaps) and a start
    # and goal on either side: the path must go round the end of the row, as the unpruned
    # graph says; with one disc removed the gap opens.
    n = 80
    centers = np.column_stack([np.full(n, 50.0), np.linspace(1.0, 1.0 + 1.0 * (n - 1), n)])
    ws = Workspace(lower=(0, 0), upper=(100, 100), centers=centers, radii=np.full(n, 0.5))
    s, g = np.array([40.0, 30.0]), np.array([60.0, 30.0])
    assert length_or_inf(ws, s, g) == pytest.approx(reference_length(ws, s, g), rel=1e-9)
    assert length_or_inf(ws, s, g) > 20.0 + 40.0
    gap = np.delete(np.arange(n), 29)
    ws2 = Workspace((0, 0), (100, 100), centers[gap], np.full(n - 1, 0.5))
    assert length_or_inf(ws2, s, g) == pytest.approx(reference_length(ws2, s, g), rel=1e-9)
    assert length_or_inf(ws2, s, g) < 21.0


def test_size_caps_skip_with_a_reason():
    ws, s, g = random_field(np.random.default_rng(7), 100, 40.0, 0.5, 1.5)
    assert ws.n_obstacles == 100
    with pytest.raises(OptimumSkipped, match=r"100 obstacles exceed .*EXACT_MAX_OBSTACLES = 50"):
        shortest_path(ws, s, g, max_obstacles=50)
    with pytest.raises(OptimumSkipped, match=r"candidate circle pairs exceed .*EXACT_MAX_PAIRS"):
        shortest_path(ws, s, g, max_pairs=10)
    assert issubclass(OptimumSkipped, PlanningError)
    # Below the caps nothing is skipped, and the defaults are the documented constants.
    assert EXACT_MAX_OBSTACLES >= 10_000 and EXACT_MAX_PAIRS >= 1_000_000
    shortest_path(ws, s, g)


def test_planner_reports_the_skip(monkeypatch):
    import leadfollow.planner.optimal as optimal
    from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, plan

    ws, s, g = random_field(np.random.default_rng(8), 40, 40.0, 0.5, 1.5)
    problem = PlanningProblem(ws, tuple(s), tuple(g))
    cfg = PlannerConfig(iterations=1500, seed=1)
    full = plan(problem, cfg)
    assert full.gap is not None and full.optimum_note is None
    monkeypatch.setattr(optimal, "EXACT_MAX_OBSTACLES", 10)
    skipped = plan(problem, cfg)
    assert skipped.gap is None and skipped.optimal_length is None
    assert "EXACT_MAX_OBSTACLES = 10" in skipped.optimum_note
    np.testing.assert_array_equal(skipped.waypoints, full.waypoints)


def test_any_pair_cap_gives_the_optimum_or_a_skip(monkeypatch):
    # Under a pair cap the search first tightens its bound with intermediate passes; whatever
    # the cap, the answer is the exact optimum (as without a cap: that one is checked against
    # the unpruned graph above) or OptimumSkipped, never something in between.
    import leadfollow.planner.optimal as optimal

    rng = np.random.default_rng(2)
    m = 400
    side = math.sqrt(13.6 * m)  # the layout of benchmarks/obstacle_scaling.py
    c, r = rng.uniform(0, side, (m, 2)), rng.uniform(0.5, 1.5, m)
    s, g = np.array([1.0, 1.0]), np.array([side - 1, side - 1])
    keep = (np.linalg.norm(c - s, axis=1) > r + 0.5) & (np.linalg.norm(c - g, axis=1) > r + 0.5)
    ws = Workspace((0, 0), (side, side), c[keep], r[keep])
    exact = shortest_path(ws, s, g).length
    passes: list[int] = []
    solve = optimal._solve
    monkeypatch.setattr(optimal, "_solve", lambda *a, **k: passes.append(1) or solve(*a, **k))
    most, outcomes = 0, set()
    for cap in np.unique(np.geomspace(100, 200_000, 24).astype(int)).tolist():
        passes.clear()
        try:
            got = shortest_path(ws, s, g, max_pairs=int(cap)).length
        except OptimumSkipped:
            outcomes.add("skipped")
            continue
        outcomes.add("exact")
        assert got == pytest.approx(exact, rel=1e-9)
        most = max(most, len(passes))
    assert outcomes == {"skipped", "exact"}
    assert most >= 3  # some cap went through an intermediate pass


# ---- the plan keeps the optimum's path -------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["rrtstar", "exact"])
def test_plan_keeps_the_optimum_it_measured_the_gap_against(paper, algorithm):
    from leadfollow.sim.planning import plan_scenario, planning_workspace

    res = plan_scenario(paper, algorithm=algorithm, iterations=1500)
    opt = shortest_path(planning_workspace(paper), paper.leader.start, paper.leader.goal)
    np.testing.assert_array_equal(res.optimal_path, opt.waypoints)
    assert res.optimal_exact and res.optimal_length == opt.length
    # the polyline has the optimum's length to the arc sampling, and runs start to goal
    seg = np.linalg.norm(np.diff(res.optimal_path, axis=0), axis=1).sum()
    assert seg == pytest.approx(res.optimal_length, rel=1e-3) and seg <= res.optimal_length
    np.testing.assert_array_equal(
        res.optimal_path[[0, -1]], [paper.leader.start, paper.leader.goal]
    )


def test_plan_in_3d_keeps_the_straight_line_bound():
    from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, plan

    ws = Workspace((0, 0, 0), (10, 10, 10), centers=[(5, 5, 5)], radii=[2])
    res = plan(PlanningProblem(ws, (1, 1, 1), (9, 9, 9)), PlannerConfig(iterations=300, seed=2))
    assert res.optimal_exact is False
    np.testing.assert_array_equal(res.optimal_path, [[1, 1, 1], [9, 9, 9]])
    assert np.linalg.norm(res.optimal_path[1] - res.optimal_path[0]) == res.optimal_length


def test_a_skipped_optimum_has_no_path(monkeypatch):
    import leadfollow.planner.optimal as optimal
    from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, plan

    monkeypatch.setattr(optimal, "EXACT_MAX_OBSTACLES", 1)
    ws = Workspace((0, 0), (10, 10), centers=[(5, 5), (2, 8)], radii=[2, 1])
    res = plan(PlanningProblem(ws, (1, 1), (9, 9)), PlannerConfig(iterations=300, seed=2))
    assert res.optimal_length is None and res.optimal_path is None
    assert "EXACT_MAX_OBSTACLES" in res.optimum_note
