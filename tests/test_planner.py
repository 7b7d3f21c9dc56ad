"""The leader's planner on OMPL: exact validity, collision-free paths, determinism, budgets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import (
    SEED_MAX,
    PlannerConfig,
    PlanningProblem,
    build_space_information,
    plan,
    polyline_length,
)
from leadfollow.planner.registry import planner_info, planner_names
from leadfollow.sim.planning import plan_scenario

pytestmark = pytest.mark.xdist_group("ompl")


def _checkers(ws):
    space, si, keep = build_space_information(ws)
    return space, si, keep


def test_motion_validator_is_exact_at_a_corner():
    # A segment that grazes a circle by 1e-6: resolution sampling would miss the cut.
    ws = Workspace((0, 0), (10, 10), centers=[(5.0, 5.0)], radii=[1.0])
    space, _si, keep = _checkers(ws)
    validator = keep[1]
    a, b = space.allocState(), space.allocState()
    a[0], a[1], b[0], b[1] = 0.0, 5.0 + 1.0 - 1e-6, 10.0, 5.0 + 1.0 - 1e-6
    assert not validator.checkMotion(a, b)
    a[1] = b[1] = 5.0 + 1.0 + 1e-6
    assert validator.checkMotion(a, b)
    assert not ws.segment_free((0, 6 - 1e-6), (10, 6 - 1e-6))


def test_validity_checker_and_clearance():
    ws = Workspace((0, 0), (10, 10), centers=[(5.0, 5.0)], radii=[1.0])
    space, _si, keep = _checkers(ws)
    checker = keep[0]
    s = space.allocState()
    s[0], s[1] = 5.0, 8.0
    assert checker.isValid(s)
    assert checker.clearance(s) == pytest.approx(2.0)
    s[1] = 5.5
    assert not checker.isValid(s)


def test_paper_path_collision_free_and_gap(paper):
    res = plan_scenario(paper)
    assert res.iterations == 5000
    np.testing.assert_array_equal(res.waypoints[0], paper.leader.start)
    np.testing.assert_array_equal(res.waypoints[-1], paper.leader.goal)
    assert paper.workspace.path_free(res.waypoints)
    assert (paper.workspace.path_clearance(res.waypoints) > 0).all()
    assert res.optimal_length is not None and res.length >= res.optimal_length
    assert res.gap == pytest.approx((res.length - res.optimal_length) / res.optimal_length)
    assert res.length == pytest.approx(polyline_length(res.waypoints))


def test_paper_simplified_within_one_percent(paper):
    res = plan_scenario(paper, simplify=True)
    assert res.simplified
    assert paper.workspace.path_free(res.waypoints)
    assert 0 <= res.gap <= 0.01, res.gap
    assert res.length <= res.raw_length


def test_same_seed_same_waypoints_interleaved(paper):
    a = plan_scenario(paper, iterations=1500, seed=11)
    b = plan_scenario(paper, iterations=1500, seed=12)
    c = plan_scenario(paper, iterations=1500, seed=11, algorithm="bitstar")
    d = plan_scenario(paper, iterations=1500, seed=11)
    np.testing.assert_array_equal(a.waypoints, d.waypoints)
    assert not np.array_equal(a.waypoints, b.waypoints)
    e = plan_scenario(paper, iterations=1500, seed=11, algorithm="bitstar")
    np.testing.assert_array_equal(c.waypoints, e.waypoints)


@st.composite
def layouts(draw):
    n = draw(st.integers(1, 5))
    centers = draw(st.lists(st.tuples(st.floats(3, 17), st.floats(3, 17)), min_size=n, max_size=n))
    radii = draw(st.lists(st.floats(0.5, 2.5), min_size=n, max_size=n))
    return Workspace((0, 0), (20, 20), centers=centers, radii=radii)


@pytest.mark.slow
@settings(max_examples=8)
@given(ws=layouts(), seed=st.integers(0, 10_000))
def test_random_layouts_give_collision_free_paths(ws, seed):
    start, goal = (0.5, 0.5), (19.5, 19.5)
    assume(ws.point_free([start, goal]).all())
    try:
        res = plan(PlanningProblem(ws, start, goal), PlannerConfig(iterations=1500, seed=seed))
    except PlanningError as exc:
        # a blocked map (or too small a budget): failure is a result, never a colliding path
        event("no path within the budget")
        assert "no path" in str(exc)
        return
    event("path found")
    assert ws.path_free(res.waypoints)
    np.testing.assert_array_equal(res.waypoints[-1], goal)
    if res.optimal_length is not None:
        assert res.length >= res.optimal_length - 1e-9


def test_3d_planning():
    ws = Workspace((0, 0, 0), (10, 10, 10), centers=[(5, 5, 5), (2, 7, 4)], radii=[2.5, 1.0])
    res = plan(
        PlanningProblem(ws, (0.5, 0.5, 0.5), (9.5, 9.5, 9.5)),
        PlannerConfig(iterations=2000, seed=2, range=1.0),
    )
    assert res.waypoints.shape[1] == 3
    assert ws.path_free(res.waypoints)
    # 3-D: the straight line is a lower bound, so the gap is an upper bound, flagged as such.
    assert res.optimal_exact is False
    assert res.optimal_length == pytest.approx(np.sqrt(3) * 9.0)
    assert res.gap == pytest.approx(res.length / res.optimal_length - 1)


def test_iteration_budget_is_exact(paper):
    for n in (1000, 2000):
        assert plan_scenario(paper, iterations=n).iterations == n


def test_time_limit_only(paper):
    res = plan_scenario(paper, iterations=0, time_limit=1.0)  # timed: benchmarks/suite_timings.py
    assert res.seconds > 0 and res.iterations > 0
    assert paper.workspace.path_free(res.waypoints)


@pytest.mark.parametrize("name", planner_names())
def test_every_registered_planner_runs(paper, name):
    info = planner_info(name)
    budget = {"milestones": 400, "samples": 1500, "checks": 20000}.get(info.budget, 1500)
    res = plan_scenario(paper, algorithm=name, iterations=budget, time_limit=5.0)
    assert paper.workspace.path_free(res.waypoints)


def test_no_solution_is_planning_error():
    ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1.0])
    with pytest.raises(PlanningError, match="no path .* 20 iterations"):
        plan(PlanningProblem(ws, (0, 0), (10, 10)), PlannerConfig(iterations=20))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"algorithm": "dijkstra"}, "planner"),
        ({"range": 0.0}, "planner.range"),
        ({"iterations": -1}, "planner.iterations"),
        ({"iterations": 0, "time_limit": 0.0}, "planner.iterations"),
        ({"goal_tolerance": 0.0}, "planner.goal_tolerance"),
        ({"neighbors": "all"}, "planner.neighbors"),
        ({"seed": -3}, "planner.seed"),
        ({"seed": -1}, "planner.seed"),
        ({"seed": 2**64 - 1}, "planner.seed"),  # SEED_MAX + 1: OMPL would get 2**64
        ({"seed": 2**64}, "planner.seed"),  # aliased seed 0 before (% (2**32 - 1))
        ({"seed": 18446744073709551616}, "planner.seed"),
        ({"seed": 10**30}, "planner.seed"),
        ({"seed": 1.0}, "planner.seed"),
        ({"seed": True}, "planner.seed"),
        ({"seed": "1"}, "planner.seed"),
    ],
)
def test_bad_config(kwargs, field):
    with pytest.raises(PlannerInputError) as info:
        PlannerConfig(**kwargs)
    assert str(info.value).startswith(field + ":")


def test_bad_seed_message_names_the_range():
    with pytest.raises(PlannerInputError) as info:
        PlannerConfig(seed=2**64)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("planner.seed:") and f"[0, {SEED_MAX}]" in msg


def test_seeds_do_not_alias():
    # Seeds that collided under the old ``seed % (2**32 - 1) + 1`` map now give distinct
    # streams; the edges of the accepted range are accepted.
    ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[2])
    problem = PlanningProblem(ws, (1, 1), (9, 9))
    paths = {
        seed: plan(problem, PlannerConfig(iterations=300, seed=seed)).waypoints
        for seed in (0, 1, 2**32 - 1, 2**32, SEED_MAX)
    }
    assert not np.array_equal(paths[0], paths[2**32 - 1])
    assert not np.array_equal(paths[1], paths[2**32])
    assert len({p.tobytes() for p in paths.values()}) == len(paths)
    again = plan(problem, PlannerConfig(iterations=300, seed=SEED_MAX)).waypoints
    np.testing.assert_array_equal(again, paths[SEED_MAX])


def test_bad_problem():
    ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1.0])
    with pytest.raises(PlannerInputError, match="leader.start"):
        PlanningProblem(ws, (5, 5), (9, 9))
    with pytest.raises(PlannerInputError, match="leader.goal"):
        PlanningProblem(ws, (1, 1), (11, 9))


@pytest.mark.parametrize("dim", [2, 3])
def test_indexed_checker_and_validator_equal_the_brute_force_ones(dim):
    # Above GRID_MIN_OBSTACLES the checker and validator look at nearby obstacles only; they
    # must answer exactly as the all-obstacle loops, also on surface points and tangents.
    from leadfollow.planner.geometry import GRID_MIN_OBSTACLES
    from leadfollow.planner.ompl_backend import _checker_classes

    rng = np.random.default_rng(dim)
    m = 250
    side = 30.0
    ws = Workspace(
        (0.0,) * dim, (side,) * dim, rng.uniform(0, side, (m, dim)), rng.uniform(0.1, 2.0, m)
    )
    assert ws.n_obstacles > GRID_MIN_OBSTACLES
    space, si, keep = build_space_information(ws)
    checker, validator = keep
    assert type(checker).__name__ == "IndexedValidityChecker"
    assert type(validator).__name__ == "IndexedMotionValidator"
    brute_checker_cls, brute_validator_cls = _checker_classes(False)
    brute_checker, brute_validator = brute_checker_cls(si, ws), brute_validator_cls(si, ws)
    k = rng.integers(0, m, 400)
    u = rng.normal(size=(400, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    touch = ws.centers[k] + ws.radii[k, None] * u  # on a surface (up to rounding)
    tang = rng.normal(size=(400, dim))
    tang -= np.sum(tang * u, axis=1, keepdims=True) * u
    a_pts = np.vstack([rng.uniform(0, side, (1500, dim)), touch - tang])
    b_pts = np.vstack(
        [
            a_pts[:1500] + rng.normal(0, 1.0, (1500, dim)) * rng.choice([1, 12], (1500, 1)),
            touch + tang,
        ]
    )
    a, b = space.allocState(), space.allocState()
    for p, q in zip(a_pts.tolist(), np.clip(b_pts, 0, side).tolist(), strict=True):
        for i in range(dim):
            a[i], b[i] = p[i], q[i]
        assert checker.isValid(a) == brute_checker.isValid(a)
        assert validator.checkMotion(a, b) == brute_validator.checkMotion(a, b)
    del keep, checker, validator, brute_checker, brute_validator


def test_plan_among_many_circles_is_collision_free():
    rng = np.random.default_rng(5)
    ws = Workspace((0, 0), (40, 40), rng.uniform(2, 38, (300, 2)), rng.uniform(0.3, 0.8, 300))
    res = plan(PlanningProblem(ws, (0, 0), (40, 40)), PlannerConfig(iterations=3000, seed=4))
    assert ws.path_free(res.waypoints)
    assert res.gap is not None and res.gap >= -1e-9
