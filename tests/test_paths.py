"""Leader path quality: the goal join, hybridization, restarts and the exact planner."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.exact_path import ARC_RTOL, plan_exact
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.hybridization import hybridize
from leadfollow.planner.ompl_backend import (
    PlannerConfig,
    PlanningProblem,
    plan,
    polyline_length,
    resample,
)
from leadfollow.planner.optimal import shortest_path
from leadfollow.planner.restarts import plan_restarts, restart_seeds
from leadfollow.planner.shortcut import shortcut
from leadfollow.sim.cli import main
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.planning import plan_scenario, planning_problem
from leadfollow.sim.scenario import SCHEMA, load_scenario, scenario_from_dict, with_overrides

pytestmark = pytest.mark.xdist_group("ompl")

# --------------------------------------------------------------------------- the goal join


@pytest.mark.parametrize(
    ("rng", "seed", "n"), [(30.0, 9, 5000), (30.0, 1, 1500), (5.0, 9, 1500), (1.0, 3, 1500)]
)
def test_goal_join_without_obstacles_is_the_straight_line(rng, seed, n):
    # Issue 11's case (range 30, seed 9) was [0,0] -> [6.39,9.77] -> [6,10]: +3.97 %.
    ws = Workspace((0, 0), (10, 10))
    cfg = PlannerConfig(range=rng, seed=seed, iterations=n)
    res = plan(PlanningProblem(ws, (0, 0), (6, 10)), cfg)
    assert res.gap is not None and -1e-12 <= res.gap <= 1e-3
    assert res.length == pytest.approx(np.hypot(6, 10), rel=1e-3)
    np.testing.assert_array_equal(res.waypoints[-1], [6, 10])


def test_goal_join_is_never_longer_than_joining_the_solution(paper):
    import time

    from leadfollow.planner.ompl_backend import (
        build_planner,
        join_goal,
        path_states,
        termination_condition,
    )
    from leadfollow.planner.registry import planner_info

    problem = planning_problem(paper)
    for seed in (1, 2, 3):
        cfg = PlannerConfig(iterations=1500, seed=seed)
        res = plan(problem, cfg)
        # The plain join of OMPL's own solution, from the same (deterministic) run.
        _space, _si, pdef, planner, keep = build_planner(problem, cfg)
        ptc, _used = termination_condition(
            planner, planner_info("rrtstar"), cfg, [time.perf_counter()]
        )
        planner.solve(ptc)
        solution = path_states(pdef.getSolutionPath(), 2)
        plain = join_goal(problem.workspace, solution, np.array(problem.goal))
        planner.clear()
        del keep
        assert plain is not None
        assert res.raw_length <= polyline_length(plain) + 1e-9
        assert problem.workspace.path_free(res.waypoints)


def test_waypoints_are_at_most_range_apart(paper):
    res = plan_scenario(paper, iterations=1500, seed=2, simplify=True)
    steps = np.linalg.norm(np.diff(res.waypoints, axis=0), axis=1)
    assert steps.max() <= paper.planner.range + 1e-9
    assert res.length == pytest.approx(polyline_length(res.waypoints))


def test_resample_keeps_the_polyline():
    p = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.5], [10.0, 4.5]])
    q = resample(p, 1.0)
    assert polyline_length(q) == pytest.approx(polyline_length(p))
    assert np.linalg.norm(np.diff(q, axis=0), axis=1).max() <= 1.0 + 1e-12
    assert all(any(np.array_equal(v, w) for w in q) for v in p)


# --------------------------------------------------------------------------- hybridization


@st.composite
def layouts_and_paths(draw):
    """A few disks in [0, 20]^2 and 2-5 random free polylines from (0.5, 0.5) to (19.5, 19.5)."""
    m = draw(st.integers(0, 5))
    centers = draw(st.lists(st.tuples(st.floats(3, 17), st.floats(3, 17)), min_size=m, max_size=m))
    radii = draw(st.lists(st.floats(0.5, 3.0), min_size=m, max_size=m))
    ws = Workspace((0, 0), (20, 20), centers=centers, radii=radii)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    start, goal = np.array([0.5, 0.5]), np.array([19.5, 19.5])
    paths = []
    for _ in range(200):
        k = int(rng.integers(1, 5))
        p = np.vstack([start, rng.uniform(0, 20, size=(k, 2)), goal])
        if ws.path_free(p):
            paths.append(p)
        if len(paths) == draw(st.integers(2, 5)):
            break
    return ws, paths


@settings(max_examples=60)
@given(data=layouts_and_paths())
def test_hybrid_is_free_and_never_longer_than_its_best_input(data):
    ws, paths = data
    assume(len(paths) >= 2)
    h = hybridize(ws, paths, radius=6.0)
    assert ws.path_free(h.waypoints)  # exact segment-circle check
    assert h.length <= min(polyline_length(p) for p in paths)
    assert h.length == pytest.approx(polyline_length(h.waypoints))
    np.testing.assert_array_equal(h.waypoints[0], paths[0][0])
    np.testing.assert_array_equal(h.waypoints[-1], paths[0][-1])
    s = shortcut(ws, h.waypoints)
    assert ws.path_free(s) and polyline_length(s) <= h.length + 1e-12


@settings(max_examples=6)
@given(seed=st.integers(0, 10_000), n=st.integers(5, 8), layout=st.integers(0, 10_000))
def test_hybrid_of_rrtstar_runs_is_never_longer_than_the_best_run(seed, n, layout):
    rng = np.random.default_rng(layout)
    ws = Workspace(
        (0, 0), (30, 30), centers=rng.uniform(5, 25, (n, 2)), radii=rng.uniform(1, 2.5, n)
    )
    start, goal = (0.5, 0.5), (29.5, 29.5)
    assume(ws.point_free([start, goal]).all())
    problem = PlanningProblem(ws, start, goal)
    try:
        res = plan_restarts(problem, PlannerConfig(iterations=600, seed=seed), restarts=3)
    except Exception as exc:  # a blocked map: a failure is a result, never a colliding path
        assert "found no path" in str(exc) or "no collision-free" in str(exc)
        return
    assert ws.path_free(res.waypoints)
    assert res.hybrid_length <= min(r.length for r in res.restarts) + 1e-9
    assert res.length <= res.hybrid_length + 1e-9


def test_hybrid_splices_two_classes():
    ws = Workspace((0, 0), (12, 4), centers=[(3, 2), (9, 2)], radii=[1, 1])
    a = [[0, 2], [3, 3.5], [6, 2], [9, 3.95], [12, 2]]
    b = [[0, 2], [3, 0.05], [6, 2], [9, 0.5], [12, 2]]
    h = hybridize(ws, [a, b], radius=2.0)
    assert h.length < min(h.input_lengths) - 0.4
    assert h.connections > 0


HYBRID_ERRORS = [
    ({"paths": []}, "hybridize.paths"),
    ({"paths": [[[0, 0], [1, 1]], [[0, 0], [2, 2]]]}, "hybridize.paths[1]"),
    ({"paths": [[[0, 0], [9, 9]]]}, "hybridize.paths[0]: got 'a colliding path'"),
    ({"radius": 0.0}, "hybridize.radius"),
    ({"radius": float("nan")}, "hybridize.radius"),
]


@pytest.mark.parametrize(("kwargs", "message"), HYBRID_ERRORS)
def test_hybridize_bad_input(kwargs, message):
    ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1])
    args = {"paths": [[[0, 0], [1, 1]]], "radius": 1.0} | kwargs
    with pytest.raises(PlannerInputError, match=message.replace("[", r"\[")):
        hybridize(ws, args["paths"], radius=args["radius"])


# --------------------------------------------------------------------------- restarts


def test_restarts_are_deterministic_and_prefix_stable(paper):
    problem = planning_problem(paper)
    cfg = PlannerConfig(iterations=1500, seed=5)
    a = plan_restarts(problem, cfg, 3)
    other = plan_restarts(problem, PlannerConfig(iterations=1500, seed=6), 2)  # interleaved
    b = plan_restarts(problem, cfg, 3)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert [r.seed for r in a.restarts] == list(restart_seeds(5, 3))
    assert [r.length for r in a.restarts] == [r.length for r in b.restarts]
    assert not np.array_equal(a.waypoints, other.waypoints)
    # Restart 0 is the plain single run with the seed itself.
    single = plan(problem, cfg)
    np.testing.assert_array_equal(a.restarts[0].waypoints, single.waypoints)
    assert a.iterations == 3 * 1500 and a.failed_seeds == ()
    assert restart_seeds(5, 7)[:3] == restart_seeds(5, 3)


def test_failed_restarts_are_reported(paper):
    problem = planning_problem(paper)
    seeds = restart_seeds(2, 6)
    res = plan_restarts(problem, PlannerConfig(iterations=700, seed=2), 6)
    assert [r.seed for r in res.restarts] + list(res.failed_seeds) == sorted(
        seeds, key=lambda s: (s in res.failed_seeds, seeds.index(s))
    )
    assert problem.workspace.path_free(res.waypoints)


@pytest.mark.parametrize(
    ("iterations", "time_limit", "share"), [(0, 0.6, 0.2), (1500, 0.0, 0.0), (1500, 0.3, 0.1)]
)
def test_restarts_budget(paper, monkeypatch, iterations, time_limit, share):
    # Iterations are per restart; a time limit is shared (checked on the configs each run gets).
    import leadfollow.planner.restarts as restarts_mod

    seen = []
    real = restarts_mod.plan

    def spy(problem, config):
        seen.append(config)
        return real(problem, config)

    monkeypatch.setattr(restarts_mod, "plan", spy)
    cfg = PlannerConfig(iterations=iterations, time_limit=time_limit, seed=1)
    with contextlib.suppress(PlanningError):  # a loaded machine may leave a short run unsolved
        plan_restarts(planning_problem(paper), cfg, 3)
    assert [c.seed for c in seen] == list(restart_seeds(1, 3))
    assert all(c.iterations == iterations for c in seen)
    assert all(c.time_limit == pytest.approx(share) for c in seen)


def test_paper_with_default_restarts_within_one_percent(paper):
    default = SCHEMA["planner"]["restarts"][0]
    res = plan_scenario(paper, simplify=True, restarts=default, seed=6)  # +1.4 % in one run
    assert len(res.restarts) == default
    assert 0 <= res.gap <= 0.01
    assert paper.workspace.path_free(res.waypoints)


def test_restarts_one_is_the_plain_run(paper):
    a = plan_scenario(paper, iterations=1500, seed=3, restarts=1)
    b = plan(planning_problem(paper), PlannerConfig(iterations=1500, seed=3))
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert a.restarts == () and a.hybrid_length is None


# --------------------------------------------------------------------------- exact


def test_exact_matches_the_tangent_graph_optimum(paper):
    problem = planning_problem(paper)
    opt = shortest_path(problem.workspace, problem.start, problem.goal)
    res = plan_scenario(paper, algorithm="exact")
    assert res.planner == "exact" and res.optimal_exact
    assert res.optimal_length == opt.length
    assert opt.length <= res.length <= opt.length * (1 + 2 * ARC_RTOL)
    assert problem.workspace.path_free(res.waypoints)
    steps = np.linalg.norm(np.diff(res.waypoints, axis=0), axis=1)
    assert steps.max() <= paper.planner.range + 1e-9
    np.testing.assert_array_equal(res.waypoints[[0, -1]], [paper.leader.start, paper.leader.goal])


@settings(max_examples=25)
@given(layout=st.integers(0, 100_000), n=st.integers(1, 8), step=st.sampled_from([0.5, 1.0, 3.0]))
def test_exact_on_random_layouts(layout, n, step):
    rng = np.random.default_rng(layout)
    ws = Workspace(
        (0, 0), (20, 20), centers=rng.uniform(2, 18, (n, 2)), radii=rng.uniform(0.5, 3, n)
    )
    start, goal = (0.5, 0.5), (19.5, 19.5)
    assume(ws.point_free([start, goal]).all())
    try:
        opt = shortest_path(ws, start, goal)
    except Exception:
        assume(False)
    res = plan_exact(PlanningProblem(ws, start, goal), step=step)
    assert ws.path_free(res.waypoints)
    assert opt.length - 1e-9 <= res.length <= opt.length * (1 + 2 * ARC_RTOL) + 1e-6
    assert np.linalg.norm(np.diff(res.waypoints, axis=0), axis=1).max() <= step + 1e-9


# --------------------------------------------------------------------------- bad input


def _paper_with(**planner):
    data = load_scenario("paper").to_dict()
    data["planner"].update(planner)
    return data


BAD_PLANNER = [
    ({"restarts": 0}, "planner.restarts", "an integer >= 1"),
    ({"restarts": -1}, "planner.restarts", "an integer >= 1"),
    ({"restarts": 2.5}, "planner.restarts", "an integer >= 1"),
    ({"restarts": "4"}, "planner.restarts", "an integer >= 1"),
    ({"restarts": True}, "planner.restarts", "an integer >= 1"),
    ({"restarts": 10_000}, "planner.restarts", "an integer in 1..256"),
    ({"algorithm": "optimal"}, "planner.algorithm", "'exact'"),
]


@pytest.mark.parametrize(("planner", "field", "expected"), BAD_PLANNER)
def test_bad_planner_keys(planner, field, expected):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(_paper_with(**planner))
    msg = str(info.value)
    assert msg.startswith(field + ":") and expected in msg and "\n" not in msg


def _scene_3d(**planner):
    return {
        "workspace": {
            "bounds": [[0, 0, 0], [10, 10, 10]],
            "obstacles": [{"center": [5, 5, 5], "radius": 2}],
        },
        "leader": {"start": [0, 0, 0], "goal": [9, 9, 9]},
        "planner": planner,
        "followers": {"count": 2, "spawn_box": [[0, 0, 0], [2, 2, 2]]},
        "control": {"k": 1.0, "controller": {"num": [1.0], "den": [0.0025, 0.1, 1.0]}},
    }


def test_exact_is_refused_in_3d():
    with pytest.raises(ScenarioError, match=r"^planner\.algorithm: got 'exact'; expected an OMPL"):
        scenario_from_dict(_scene_3d(algorithm="exact"))
    sc = scenario_from_dict(_scene_3d())
    with pytest.raises(ScenarioError, match=r"^planner\.algorithm: got 'exact'"):
        plan_scenario(sc, algorithm="exact")
    ws = Workspace((0, 0, 0), (10, 10, 10))
    with pytest.raises(PlannerInputError, match=r"^planner\.algorithm: got 'exact'"):
        plan_exact(PlanningProblem(ws, (0, 0, 0), (9, 9, 9)), step=1.0)


RESTART_ERRORS = [0, -1, 2.0, True, 257, "3"]


@pytest.mark.parametrize("value", RESTART_ERRORS)
def test_plan_restarts_bad_count(paper, value):
    with pytest.raises(PlannerInputError, match=r"^planner\.restarts: got .*; expected an integer"):
        plan_restarts(planning_problem(paper), PlannerConfig(iterations=100), value)


CLI_ERRORS = [
    (["plan", "paper", "--restarts", "0"], "--restarts: got '0'; expected a positive integer"),
    (["plan", "paper", "--restarts", "-1"], "--restarts: got '-1'; expected a positive integer"),
    (["plan", "paper", "--restarts", "two"], "--restarts: got 'two'; expected a positive integer"),
    (["plan", "paper", "--restarts", "1000"], "planner.restarts: got 1000; expected an integer in"),
    (["plan", "paper", "--planner", "astar"], "planner: got 'astar'; expected one of"),
]


@pytest.mark.parametrize(("argv", "message"), CLI_ERRORS)
def test_plan_cli_bad_input(capsys, argv, message):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1, err


def test_plan_cli_exact_in_3d_is_one_line(capsys, tmp_path):
    from leadfollow.sim.scenario import dumps_toml

    f = tmp_path / "s3.toml"
    f.write_text(dumps_toml(scenario_from_dict(_scene_3d()).to_dict()))
    code = main(["plan", str(f), "--planner", "exact"])
    err = capsys.readouterr().err
    assert code == 2 and "planner.algorithm: got 'exact'" in err and err.count("\n") == 1


# --------------------------------------------------------------------------- CLI output


def test_plan_json_reports_each_restart(capsys):
    code = main(["plan", "paper", "--iterations", "1500", "--restarts", "3", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [r["seed"] for r in data["restarts"]] == list(restart_seeds(4, 3))
    assert data["hybrid_length"] <= min(r["length"] for r in data["restarts"]) + 1e-9
    assert data["length"] <= data["hybrid_length"] + 1e-9
    assert data["optimal_exact"] is True
    assert data["iterations"] == 4500 and data["failed_restarts"] == []


def test_plan_human_reports_restarts_and_exact(capsys):
    assert main(["plan", "paper", "--iterations", "1500", "--restarts", "2"]) == 0
    out = capsys.readouterr().out
    assert "restarts     2 (seeds 4, " in out and "hybrid" in out
    assert main(["plan", "paper", "--planner", "exact"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("planner      exact") and "gap +0.00 %" in out


def test_3d_gap_is_flagged_as_a_bound():
    sc = scenario_from_dict(_scene_3d(iterations=1500))
    res = plan_scenario(with_overrides(sc, {"planner.restarts": 1}))
    assert res.optimal_exact is False and res.gap is not None and res.gap > 0


def test_restarts_and_exact_leave_stderr_clean():
    """No OMPL log line and no nanobind 'leaked' report (the simplifier's objects too)."""
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).with_name("leadfollow")
    for extra in (["--restarts", "2", "--simplify"], ["--planner", "exact"]):
        proc = subprocess.run(
            [str(exe), "plan", "paper", "--iterations", "1500", "--json", *extra],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr
        json.loads(proc.stdout)
