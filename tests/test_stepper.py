"""The compiled step loop (``simulate(loop="compiled")``) against the Python reference loop:
2-D and 3-D, few followers (NumPy laws in the reference) and ~600 (compiled kernels in both,
where the runs agree bit for bit), RK4 and Euler, recording, progress, the gain guard, the
finite/jump check and bad input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from _scenarios import contracting
from leadfollow.consensus.kernels import rate_constants
from leadfollow.consensus.params import ProtocolParams
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.results import load_results
from leadfollow.sim.scenario import load_scenario, scenario_from_dict, with_overrides
from leadfollow.sim.simulate import Summary, simulate
from leadfollow.sim.stepper import ALL_PAIRS_N, VECTOR_THREADS_MIN, all_pairs, kernel_steps

pytestmark = pytest.mark.xdist_group("ompl")

ARRAYS = ("positions", "controller_states", "min_distance", "min_clearance")
COUNTS = ("t", "targets", "edges", "leader_links", "reachable")
FIGURES = (
    "min_agent_distance",
    "min_obstacle_clearance",
    "leader_min_clearance",
    "final_tracking_error",
    "final_goal_distance",
    "worst_gain_ratio",
    "min_leader_distance",
    "max_excursion",
)
EXACT = ("arrived", "arrival_time", "collisions", "steps", "excursions", "worst_gain_time")


def _both(sc, plan=None, **kw):
    plan = plan_scenario(sc) if plan is None else plan
    return tuple(simulate(sc, plan=plan, loop=loop, **kw) for loop in ("python", "compiled"))


def _assert_same(a, b, rtol: float, skip: tuple[str, ...] = ()) -> None:
    for name in COUNTS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ARRAYS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if rtol == 0:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol, err_msg=name)
    sa, sb = a.summary, b.summary
    for name in EXACT:
        if name not in skip:
            assert getattr(sa, name) == getattr(sb, name), name
    for name in FIGURES:
        if name in skip:
            continue
        va, vb = getattr(sa, name), getattr(sb, name)
        assert va == pytest.approx(vb, rel=rtol, abs=rtol), name


def _three_d(base, n: int, duration: float):
    data = base.to_dict()
    data["workspace"] = {
        "bounds": [[0, 0, 0], [100, 100, 100]],
        "obstacles": [{"center": [60, 60, 60], "radius": 5.0}],
    }
    data["leader"].update(start=[20, 20, 20], goal=[90, 90, 90])
    fol = data["followers"]
    for key in ("formation", "spacing", "offsets"):  # a random spawn, not the swarm's grid
        fol.pop(key, None)
    fol.pop("spawn_density", None)
    small = [[17, 17, 17], [23, 23, 23]]
    fol.update(count=n, spawn_box=small if n <= 100 else [[10, 10, 10], [30, 30, 30]])
    if n > 100:  # a dense random crowd (the old swarm): a small k and step
        data["control"].update(
            k=0.1, controller={"num": [1.0], "den": [0.0025, 0.1, 1.0]}, rho=6.0, mu_c=80.0
        )
        data["sim"]["dt"] = 0.005
    data["planner"].update(iterations=1500)
    data["sim"]["duration"] = duration
    return scenario_from_dict(data)


def test_paper_short_run_matches_the_python_loop(paper):
    sc = with_overrides(paper, {"sim.duration": 3.0, "planner.iterations": 1500})
    a, b = _both(sc)
    _assert_same(a, b, 1e-11)
    assert (
        a.summary.min_leader_distance
        < np.linalg.norm(a.positions[0, 1:] - a.positions[0, 0], axis=1).min() + 1e-12
    )  # over every step, not just the recorded ones
    assert a.summary.excursions == 0 and a.summary.max_excursion == 0.0


@pytest.mark.slow
def test_paper_run_same_arrival_and_minima(paper, paper_plan):
    """The paper run (its own plan) through both loops up to 2 s past its arrival (29.91 s):
    the Python loop costs about 0.4 s of CPU per simulated second, and the 28 s of settling
    at the goal after that add nothing the comparison needs (tests/test_simulate.py checks
    the settling on the full 60 s run)."""
    sc = with_overrides(paper, {"sim.duration": 32.0})
    a, b = _both(sc, paper_plan)
    _assert_same(a, b, 1e-9)
    assert b.summary.arrived and a.summary.arrival_time == b.summary.arrival_time
    assert b.summary.arrival_time < sc.sim.duration - 1.0
    assert b.summary.collisions == 0


def test_euler_and_record_every(paper, tmp_path):
    sc = with_overrides(
        paper,
        {
            "sim.duration": 1.05,
            "sim.dt": 0.005,
            "sim.integrator": "euler",
            "planner.iterations": 1500,
        },
    )
    plan = plan_scenario(sc)
    a = simulate(sc, plan=plan, loop="python", record_every=20)
    b = simulate(sc, plan=plan, loop="compiled", record_every=20, record_dir=tmp_path)
    _assert_same(a, b, 1e-11)
    assert b.t.tolist()[-2:] == [1.0, 1.05]  # the final state is always kept
    assert b.files and all(p.exists() for p in b.files.values())
    np.testing.assert_array_equal(np.load(b.files["positions"]), b.positions)


def test_three_d_few_followers(paper):
    a, b = _both(_three_d(paper, 6, 2.0))
    assert a.positions.shape[2] == 3
    _assert_same(a, b, 1e-11)


@pytest.mark.parametrize("dim", [2, 3])
def test_many_followers_bit_for_bit(dim):
    """Above ``COMPILED_MIN_AGENTS`` the reference uses the same compiled kernel and the same
    Verlet lists (rebuilt at the same steps), so the runs are bitwise equal."""
    base = load_scenario("swarm")
    if dim == 2:
        sc = with_overrides(base, {"followers.count": 600, "sim.duration": 0.4})
    else:
        sc = _three_d(base, 600, 0.4)
    assert sc.followers.count > ALL_PAIRS_N
    a, b = _both(sc)
    _assert_same(a, b, 0.0)
    assert a.summary.worst_gain_ratio == b.summary.worst_gain_ratio > 0


def test_threaded_vector_passes_bit_for_bit():
    """From ``VECTOR_THREADS_MIN`` state entries an RK4 step's stages and its combination run
    over numba's threads in blocks: each entry gets the Python loop's operations, so the two
    loops still agree bit for bit (``swarm10k``'s relay at 5 000 followers: 40 002 entries)."""
    sc = with_overrides(load_scenario("swarm10k"), {"followers.count": 5000, "sim.duration": 0.1})
    a, b = _both(sc)
    x, z = b.positions[-1], b.controller_states[-1]
    assert sc.control.leader_info == "relay"  # the packed state: x, z and the relay's estimates
    assert b.summary.steps == 10 and x.size + z.size + (x.size - 2) >= VECTOR_THREADS_MIN
    _assert_same(a, b, 0.0)


def test_nearest_distance_exact_when_no_pair_is_within_reach(paper):
    """70 followers 9 apart (> rho + skin = 7): no candidate pair at all; the nearest distance
    comes from the exact fall-back."""
    data = paper.to_dict()
    g = np.stack(np.meshgrid(np.arange(10), np.arange(7)), -1).reshape(-1, 2)
    pos = 5.0 + 9.0 * g + np.linspace(0, 0.5, len(g))[:, None] * [1, 0]
    data["workspace"] = {"bounds": [[0, 0], [120, 120]], "obstacles": []}
    data["leader"].update(start=[50.0, 33.0], goal=[60.0, 40.0])
    data["followers"] = {"count": len(pos), "seed": 0, "positions": pos.tolist()}
    data["sim"]["duration"] = 0.2
    sc = scenario_from_dict(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unpinned followers; cvxpy on a certificate
        a, b = _both(sc, allow_unstable_gain=True)
    _assert_same(a, b, 1e-11)
    assert 7.0 < b.summary.min_agent_distance < 9.0  # beyond rho + skin: no candidate
    assert math.isinf(b.summary.min_obstacle_clearance)


def test_followers_cut_off_from_the_leader_are_counted_alike(paper):
    """120 followers (the per-follower rows): 80 around the leader, 40 in a cluster far away
    with no path to it. The compiled loop counts the leader's set by a search over the rows,
    the reference by its own graph code: the same ``reachable`` at every recorded step."""
    data = paper.to_dict()
    near = 10.0 + 3.0 * np.stack(np.meshgrid(np.arange(10), np.arange(8)), -1).reshape(-1, 2)
    far = 120.0 + 3.0 * np.stack(np.meshgrid(np.arange(8), np.arange(5)), -1).reshape(-1, 2)
    pos = np.vstack([near, far])
    data["workspace"] = {"bounds": [[0, 0], [200, 200]], "obstacles": []}
    data["leader"].update(start=[20.5, 20.5], goal=[30.0, 30.0])
    data["followers"] = {"count": len(pos), "seed": 0, "positions": pos.tolist()}
    data["sim"]["duration"] = 0.2
    sc = scenario_from_dict(data)
    assert sc.followers.count > ALL_PAIRS_N
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unpinned followers
        a, b = _both(sc, allow_unstable_gain=True)
    _assert_same(a, b, 1e-11)
    assert (b.reachable == len(near)).all()


def _error(sc, loop: str, **kw) -> str:
    with pytest.raises(SimulationError) as err:
        simulate(sc, loop=loop, **kw)
    return str(err.value)


@pytest.mark.parametrize(
    ("k", "allow", "message"),
    [
        (4.5, False, r"^t = 0\.11 s: .*k\* = GM/lambda_max = 4\.444 <= k = 4\.5"),
        (4.5, True, r"^an agent jumped \d+\.\d+ > 2 in one step at t = 0\.19; "),
    ],
)
def test_guard_and_finite_check_fail_alike(k, allow, message):
    sc = contracting(k, 4.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        texts = [_error(sc, loop, allow_unstable_gain=allow) for loop in ("python", "compiled")]
    assert texts[0] == texts[1]
    assert pytest.importorskip("re").search(message, texts[1])


def test_guard_records_the_worst_graph_alike():
    sc = contracting(4.5, 0.16)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a, b = _both(sc, allow_unstable_gain=True)
    _assert_same(a, b, 1e-11)
    assert b.summary.worst_gain_ratio >= 1
    assert sum("unstable when frozen" in str(w.message) for w in caught) == 2  # once per run


def test_progress_sees_every_step(paper):
    sc = with_overrides(paper, {"sim.duration": 0.5, "planner.iterations": 1500})
    seen: list[tuple[int, int]] = []
    simulate(sc, loop="compiled", progress=lambda s, total: seen.append((s, total)))
    assert seen == [(s, 50) for s in range(1, 51)]


def test_streamed_compiled_run_loads(paper, tmp_path):
    from leadfollow.sim.cli import main

    out = tmp_path / "run"
    args = ["simulate", "paper", "--duration", "0.3", "--no-figures", "--out", str(out)]
    assert main(args) == 0
    run = load_results(out)
    assert run.positions.shape == (31, 5, 2)


def test_bad_loop_is_refused(paper):
    with pytest.raises(ScenarioError, match=r"^loop: got 'fast'; expected 'auto', 'compiled'"):
        simulate(paper, loop="fast")


def test_summary_has_the_loop_figures():
    names = set(Summary.__dataclass_fields__)
    assert {"min_leader_distance", "excursions", "max_excursion"} <= names


def test_kernel_steps_integrates_the_leader_law():
    """One follower far from everything: the leader moves as gamma * gain * (target - x0)."""
    p = ProtocolParams.from_transfer_function(
        [1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.5,
        leader_gain=1.0,
    )  # fmt: skip
    c = rate_constants(p, 2)
    y = np.zeros(2 + 2 * 2)
    y[2:4] = [100.0, 100.0]  # the follower, far away
    kernel_steps(y, 1, *all_pairs(1), np.array([1.0, 0.0]), c, 0.01, steps=100)
    assert y[0] == pytest.approx(1 - math.exp(-0.5), rel=1e-9)  # x0' = 0.5 (1 - x0)
    assert y[1] == 0.0


def test_stale_lists_mid_step_are_rebuilt(monkeypatch):
    """A skin so thin that the Verlet list goes stale within a step (RK4 stages beyond it): the
    compiled loop rebuilds at the step's start and repeats the step, the reference searches
    afresh for that stage; the runs agree to rounding."""
    monkeypatch.setattr("leadfollow.sim.simulate._SKIN", 0.002)
    sc = with_overrides(load_scenario("swarm"), {"followers.count": 600, "sim.duration": 0.03})
    calls: list[int] = []
    from leadfollow.sim import stepper

    real = stepper.advance

    def spy(chunk, **kw):
        status = real(chunk, **kw)
        calls.append(status)
        return status

    monkeypatch.setattr(stepper, "advance", spy)
    a, b = _both(sc)
    assert stepper.Status.STAGE in calls and stepper.Status.REBUILD in calls
    # The guard's ratio is a Gershgorin bound over the neighbour candidates, which depend on
    # when each loop rebuilds its list: both bound the same graphs, not with the same number.
    _assert_same(a, b, 1e-9, skip=("worst_gain_time", "worst_gain_ratio"))
    assert 0 < a.summary.worst_gain_ratio < 1 and 0 < b.summary.worst_gain_ratio < 1
