"""The leader-follower simulation: the paper's run, safety properties, the gain boundary,
determinism, 3-D, outputs and every bad-input case."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.gain import gain_margin
from leadfollow.sim.analysis import analyse_scenario
from leadfollow.sim.cli import main
from leadfollow.sim.dynamics import Params, State, rhs
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.integrator import rk4_step
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.results import load_results
from leadfollow.sim.scenario import load_scenario, scenario_from_dict, with_overrides
from leadfollow.sim.simulate import simulate

pytestmark = pytest.mark.xdist_group("ompl")


@pytest.fixture(scope="module")
def paper_run(paper, paper_plan):
    return simulate(paper, plan=paper_plan)


@pytest.fixture(scope="module")
def short_plan(paper):
    return plan_scenario(paper, iterations=2000)


@pytest.mark.slow
def test_paper_run_reaches_goal_safely(paper_run, paper):
    s = paper_run.summary
    assert s.arrived, s
    assert s.reference == paper.reference and paper.reference is not None
    reference = paper.reference.arrival_time  # the paper's 35 s
    assert 0.5 * reference < s.arrival_time < 1.5 * reference
    assert s.collisions == 0
    assert s.min_agent_distance > 0.5
    assert s.min_obstacle_clearance > 0.5
    assert s.gain_ok and s.k < s.k_certified_switching < s.k_star_all_graphs
    # tracking error settles: the last 10 s vary by less than 1 %
    d = np.linalg.norm(paper_run.positions[:, 1:] - paper_run.positions[:, :1], axis=2)
    tail = d[paper_run.t >= paper_run.t[-1] - 10.0]
    assert np.ptp(tail, axis=0).max() < 0.01 * tail.max()
    assert s.final_goal_distance <= paper_run.summary.final_tracking_error + 1e-9 + 0.5


@pytest.mark.slow
def test_time_series_shapes(paper_run, paper):
    r = paper_run
    n, d = paper.followers.count, paper.dim
    assert r.positions.shape == (len(r.t), n + 1, d)
    assert r.controller_states.shape[:3] == (len(r.t), n, d)
    np.testing.assert_allclose(np.diff(r.t), paper.sim.dt, rtol=1e-9)
    np.testing.assert_array_equal(r.positions[0, 0], paper.leader.start)
    assert (r.reachable <= n).all() and (r.leader_links <= n).all()
    assert (np.diff(r.targets) >= 0).all()  # waypoints are visited in order


@pytest.mark.slow
@settings(max_examples=4)
@given(seed=st.integers(0, 10_000))
def test_apf_keeps_agents_apart_and_off_obstacles(paper, short_plan, seed):
    """12 s covers the start and the passage past the first obstacle."""
    sc = with_overrides(paper, {"followers.seed": seed, "sim.duration": 12.0})
    # A spawn whose initial graph leaves a follower unpinned is refused before the run.
    assume(not analyse_scenario(sc, switching=False).report.unpinned)
    res = simulate(sc, plan=short_plan, record_every=10)
    assert res.summary.min_agent_distance > 0
    assert res.summary.min_obstacle_clearance > 0
    assert res.summary.collisions == 0


def _fixed_graph_error(k_factor: float, t_end: float = 15.0) -> tuple[float, float]:
    """Complete graph (rho huge, all pinned), static leader, no repulsion: error at two times."""
    ctrl = Controller([1.0], [0.0025, 0.1, 1.0])
    n = 4
    k_star = gain_margin(ctrl).gm / (n + 1)  # lambda_max(H) = N + 1 on the complete graph
    params = Params(
        A=ctrl.A,
        B=ctrl.B,
        C=ctrl.C,
        D=ctrl.D,
        k=k_factor * k_star,
        rho=1e6,
        d_b=1e-6,
        d_c=1.0,
        mu_b=1e-9,
        mu_c=1e-9,
        gamma=0.5,
        leader_gain=1.0,
    )
    rng = np.random.default_rng(0)
    state = State.pack(np.zeros(2), rng.normal(size=(n, 2)), nc=ctrl.order)
    target = np.zeros(2)
    dt = 0.01  # the paper's step: RK4 error ~(dt w)^4 on the 20 rad/s modes, far below the rates
    steps = round(t_end / dt)
    norms = np.empty(steps)
    for step in range(steps):
        state = rk4_step(lambda t, s: rhs(t, s, params, target), 0.0, state, dt)
        norms[step] = np.linalg.norm(state.x)
    window = round(2.0 / dt)  # max over 2 s: longer than the 0.31 s oscillation period
    half = steps // 2
    return float(norms[half - window : half].max()), float(norms[-window:].max())


@pytest.mark.slow
def test_gain_boundary_on_a_fixed_graph():
    """Just below k* the consensus error decays, just above it grows, at the rate the
    closed-loop eigenvalues predict (about -0.12/s and +0.12/s at 0.97 and 1.03 k*)."""
    t_half = 7.5
    for factor, sign in ((0.97, -1), (1.03, 1)):
        first, second = _fixed_graph_error(factor, 2 * t_half)
        rate = np.log(second / first) / t_half
        assert sign * rate > 0.06, (factor, rate)
        assert abs(rate) < 0.25, (factor, rate)


@pytest.mark.slow
def test_same_seed_same_results(tmp_path, capsys):
    argv = ["simulate", "paper", "--duration", "3", "--no-figures", "--json"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    a = load_results(tmp_path / "a").arrays
    b = load_results(tmp_path / "b").arrays
    assert set(a) >= {"t", "positions", "waypoints", "controller_states"}
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert main([*argv, "--out", str(tmp_path / "c"), "--seed", "11"]) == 0
    c = load_results(tmp_path / "c").arrays
    assert not np.array_equal(a["positions"], c["positions"])
    capsys.readouterr()


@pytest.mark.slow
def test_cli_outputs_and_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "paper", "--duration", "4", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in (
        "arrived",
        "arrival_time",
        "min_agent_distance",
        "min_obstacle_clearance",
        "collisions",
        "final_tracking_error",
        "k",
        "k_star",
        "steps",
        "wall_seconds",
    ):
        assert key in summary
    assert summary["steps"] == 400 and summary["arrived"] is False
    assert json.loads((out / "summary.json").read_text()) == summary
    for name in ("snapshots.png", "tracking_error.png", "graph.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert not list(out.glob(".*"))  # no temporary files left behind
    again = load_scenario(str(out / "scenario.toml"))
    assert again.sim.duration == 4.0


_QUICK = {  # no obstacles, one follower next to a close goal: arrives within a few seconds
    "name": "quick",
    "workspace": {"bounds": [[0, 0], [20, 20]]},
    "leader": {"start": [0, 0], "goal": [6, 6]},
    "followers": {"count": 1, "positions": [[1.5, 0.5]]},
    "control": {"k": 1.5, "controller": {"num": [1.0], "den": [0.0025, 0.1, 1.0]}},
    "planner": {"iterations": 200},
    "sim": {"duration": 6.0},
}


@pytest.mark.parametrize(
    ("reference", "shown"),
    [
        (None, None),
        ({"arrival_time": 35.0, "label": "paper"}, "(paper: 35 s)"),
        ({"arrival_time": 4.5}, "(reference: 4.5 s)"),
    ],
)
def test_reference_printed_and_stored_only_when_the_scenario_has_one(
    tmp_path, capsys, reference, shown
):
    from leadfollow.sim.scenario import dumps_toml

    data = dict(_QUICK, **({"reference": reference} if reference else {}))
    f = tmp_path / "quick.toml"
    f.write_text(dumps_toml(data))
    out = tmp_path / "out"
    assert main(["simulate", str(f), "--no-figures", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    (arrival,) = [line for line in stdout.splitlines() if line.startswith("arrival")]
    assert re.fullmatch(
        r"arrival +\d+\.\d\d s" + (re.escape(f" {shown}") if shown else ""), arrival
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["arrived"] is True
    if reference is None:
        assert "reference" not in summary and "paper" not in stdout
    else:
        assert summary["reference"]["arrival_time"] == reference["arrival_time"]
    assert not any("paper" in key for key in summary)


@pytest.mark.slow
def test_3d_run(paper):
    data = paper.to_dict()
    data["workspace"] = {
        "bounds": [[0, 0, 0], [20, 20, 20]],
        "obstacles": [{"center": [10, 10, 10], "radius": 2.5}],
    }
    data["leader"].update(start=[1, 1, 1], goal=[19, 19, 19])
    data["followers"]["spawn_box"] = [[0, 0, 0], [4, 4, 4]]
    data["planner"].update(iterations=2000, clearance=1.0)
    data["sim"]["duration"] = 25.0
    sc = scenario_from_dict(data)
    res = simulate(sc, record_every=5)
    assert res.positions.shape[2] == 3
    assert res.summary.collisions == 0 and res.summary.min_obstacle_clearance > 0
    assert res.summary.arrived


def test_gain_outside_bound_refused_then_allowed(paper, short_plan):
    sc = with_overrides(paper, {"control.k": 9.0, "sim.duration": 0.5})
    with pytest.raises(ScenarioError, match=r"control\.k: got 9\.0.*GM/\(N\+1\)"):
        simulate(sc, plan=short_plan)
    with pytest.warns(RuntimeWarning) as caught:
        res = simulate(sc, plan=short_plan, allow_unstable_gain=True)
    messages = [str(w.message) for w in caught]
    assert any("unstable gain" in m for m in messages), messages
    # ... and the runtime guard records the (same, unstable) initial graph
    assert any("running on: t = 0 s" in m for m in messages), messages
    assert not res.summary.gain_ok and res.summary.worst_gain_ratio >= 1


BAD = [
    (["simulate", "paper", "--dt", "0"], "expected a positive number"),
    (["simulate", "paper", "--dt", "-0.01"], "expected a positive number"),
    (["simulate", "paper", "--duration", "0"], "expected a positive number"),
    (["simulate", "paper", "--followers", "0"], "expected a positive integer"),
    (["simulate", "paper", "--dt", "0.05"], "sim.dt: got 0.05; expected at most"),
    (["simulate", "nosuch"], "scenario: got 'nosuch'"),
]


@pytest.mark.parametrize(("argv", "message"), BAD)
def test_bad_input_one_line_exit_2(tmp_path, capsys, argv, message):
    argv = [*argv, "--out", str(tmp_path)]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse type errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_gain_outside_bound_cli(tmp_path, capsys):
    text = load_scenario("paper").to_dict()
    text["control"]["k"] = 9.0
    f = tmp_path / "hot.toml"
    from leadfollow.sim.scenario import dumps_toml

    f.write_text(dumps_toml(text))
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "control.k: got 9.0" in err and "--allow-unstable-gain" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("box", "message"),
    [
        ([[14.0, 10.5], [16.0, 12.5]], "not inside an obstacle"),
        ([[45.0, 45.0], [55.0, 55.0]], "inside the workspace bounds"),
    ],
)
def test_bad_spawn_regions(paper, box, message):
    with pytest.raises(ScenarioError, match=message):
        with_overrides(paper, {"followers.spawn_box": box})


def test_unwritable_output(paper, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["simulate", "paper", "--duration", "1", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.slow
def test_summary_is_finite_json(paper_run):
    d = paper_run.summary.to_dict()
    json.dumps(d, allow_nan=False)
    assert all(not (isinstance(v, float) and math.isnan(v)) for v in d.values())
