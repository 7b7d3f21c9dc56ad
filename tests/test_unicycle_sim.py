"""Unicycle followers in the step loops (issue 19): ``followers.model = "unicycle"``.

Both loops integrate the look-ahead points and the headings; the protocol, the gain analysis
and the CBF filter act on the points. Unsaturated, the points follow the single-integrator run
exactly; saturated, the loops agree, the bodies roll without side slip and within their
limits; the filter keeps the bodies apart; bad input is one line naming the field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from leadfollow.consensus.unicycle import body_position
from leadfollow.sim.cli import main
from leadfollow.sim.commands.simulate import write_outputs
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.results import load_results
from leadfollow.sim.scenario import dumps_toml, initial_headings, load_scenario, with_overrides
from leadfollow.sim.simulate import simulate

UNI = {"followers.model": "unicycle"}
LIMITS = {**UNI, "followers.max_speed": 2.0, "followers.max_turn_rate": 2.0}


def _bodies(res):
    """The bodies ``(T, N, 2)`` of a unicycle run's look-ahead points and headings."""
    p, th, d = res.positions[:, 1:], np.asarray(res.headings), res.summary.lookahead
    return np.stack([body_position(p[k], th[k], d) for k in range(len(p))])


def test_unsaturated_lookahead_points_are_the_single_integrator_run(paper, paper_plan):
    """With no limits nothing saturates and the points move with u bit for bit: the paper's
    run, its arrival (29.91 s) and its summary, with headings beside them."""
    sc = with_overrides(paper, {"sim.duration": 31.0})
    single = simulate(sc, plan=paper_plan)
    uni = simulate(with_overrides(sc, UNI), plan=paper_plan)
    assert uni.summary.model == "unicycle" and single.summary.model == "single"
    assert uni.summary.saturated_steps == 0 and uni.summary.saturated_fraction == 0.0
    np.testing.assert_allclose(uni.positions, single.positions, rtol=0, atol=1e-9)
    assert uni.summary.arrival_time == single.summary.arrival_time == pytest.approx(29.91)
    assert single.headings is None and uni.headings.shape == (len(uni.t), 4)
    np.testing.assert_array_equal(uni.headings[0], initial_headings(with_overrides(sc, UNI)))


def test_loops_agree_when_saturated(paper, paper_plan):
    """Limits that bind: both loops give the same points, headings and saturated steps."""
    sc = with_overrides(paper, {**LIMITS, "sim.duration": 6.0})
    a = simulate(sc, plan=paper_plan, loop="compiled", record_every=1)
    b = simulate(sc, plan=paper_plan, loop="python", record_every=1)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.headings, b.headings, rtol=0, atol=1e-9)
    assert a.summary.saturated_steps == b.summary.saturated_steps > 0
    assert 0 < a.summary.saturated_fraction <= 1


def test_bodies_roll_without_side_slip_within_their_limits(paper, paper_plan):
    """The bodies recovered from the points move along their headings (no side slip, to the
    integration error) with |v| <= max_speed and |omega| <= max_turn_rate."""
    sc = with_overrides(paper, {**LIMITS, "sim.duration": 8.0})
    res = simulate(sc, plan=paper_plan, record_every=1)
    x, th, dt = _bodies(res), np.asarray(res.headings), sc.sim.dt
    vel = (x[2:] - x[:-2]) / (2 * dt)  # central differences at the inner rows
    mid = th[1:-1]
    forward = np.cos(mid) * vel[..., 0] + np.sin(mid) * vel[..., 1]
    side = -np.sin(mid) * vel[..., 0] + np.cos(mid) * vel[..., 1]
    omega = (th[2:] - th[:-2]) / (2 * dt)
    assert np.abs(side).max() < 0.02 * np.abs(forward).max()
    assert np.abs(forward).max() <= 2.0 * (1 + 1e-3)
    assert np.abs(omega).max() <= 2.0 * (1 + 1e-3)
    assert np.abs(forward).max() > 1.9  # the limit binds (the test would pass without it)


def test_the_filter_keeps_the_bodies_apart():
    """Under the CBF filter the points keep D_s + 2 d, so the bodies keep D_s (the crowd, 30
    followers, 3 s, every step recorded)."""
    sc = with_overrides(
        load_scenario("crowd"),
        {**UNI, "followers.count": 30, "sim.duration": 3.0, "planner.iterations": 1500,
         "followers.lookahead": 0.3},
    )  # fmt: skip
    res = simulate(sc, record_every=1)
    s = res.summary
    assert s.infeasible_steps == 0
    ds = sc.control.safety_distance
    x = _bodies(res)
    diff = x[:, :, None, :] - x[:, None, :, :]
    dist = np.sqrt((diff**2).sum(-1)) + np.eye(x.shape[1]) * 1e9
    assert dist.min() >= ds - 1e-3
    assert s.min_agent_distance >= ds + 2 * 0.3 - 1e-3  # the points, D_s + 2 d apart


def test_headings_are_written_read_back_and_drawn(paper, paper_plan, tmp_path):
    """headings.npy beside positions.npy, read back by load_results; the CLI's line; Fig. 2
    draws the bodies with arrows."""
    import matplotlib.pyplot as plt
    from leadfollow.sim.figures.run import snapshots_figure

    sc = with_overrides(paper, {**LIMITS, "sim.duration": 2.0})
    res = simulate(sc, plan=paper_plan)
    write_outputs(sc, res, tmp_path, figures=False)
    run = load_results(tmp_path)
    np.testing.assert_array_equal(run.headings, res.headings)
    assert run.summary.saturated_steps == res.summary.saturated_steps
    fig = snapshots_figure(sc, run)
    arrows = [c for ax in fig.axes for c in ax.collections if type(c).__name__ == "Quiver"]
    assert len(arrows) == len(fig.axes)
    plt.close(fig)
    single = simulate(with_overrides(paper, {"sim.duration": 0.2}), plan=paper_plan)
    write_outputs(paper, single, tmp_path, figures=False)  # a point run removes headings.npy
    assert not (tmp_path / "headings.npy").exists() and load_results(tmp_path).headings is None


def test_cli_reports_the_saturation(tmp_path, capsys):
    f = tmp_path / "uni.toml"
    sc = with_overrides(load_scenario("paper"), {**UNI, "followers.max_turn_rate": 1.0})
    f.write_text(dumps_toml(sc.to_dict()))
    argv = ["simulate", str(f), "--out", str(tmp_path / "run"), "--no-figures", "--duration", "2"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("unicycles"))
    assert "look-ahead d = 0.5" in line and "saturated steps" in line
    assert (tmp_path / "run" / "headings.npy").exists()


BAD = [  # the rows scenario check, simulate and sweep refuse alike: tests/test_admission.py
    ({**UNI, "followers.headings": [0, 1, 2, math.inf]}, "followers.headings[3]: got inf"),
    ({"followers.headings": 0.5}, "followers.headings: got 0.5; expected no value with"),
    ({**UNI, "followers.max_turn_rate": "fast"}, "followers.max_turn_rate: got 'fast'"),
]


@pytest.mark.parametrize(("changes", "message"), BAD)
def test_bad_input_is_one_line(paper, changes, message):
    with pytest.raises(ScenarioError) as info:
        with_overrides(paper, changes)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_unicycle_is_refused_in_3d():
    data = load_scenario("paper").to_dict()
    data["workspace"] = {"bounds": [[0, 0, 0], [20, 20, 20]]}
    data["leader"].update(start=[1, 1, 1], goal=[19, 19, 19])
    data["followers"].update(spawn_box=[[0, 0, 0], [4, 4, 4]], model="unicycle")
    from leadfollow.sim.scenario import scenario_from_dict

    with pytest.raises(ScenarioError, match=r"followers.model: got 'unicycle'; expected 'single' "
                       r"in 3-D \(the unicycle is planar\)"):  # fmt: skip
        scenario_from_dict(data)


def test_the_memory_estimates_count_the_headings(paper):
    """The recorded row and the working state of a unicycle run include one heading per
    follower: the estimate's row is the recorder's, and auto recording budgets for it."""
    from leadfollow.sim.budget import check_run
    from leadfollow.sim.recording import Recorder, row_bytes

    uni = with_overrides(paper, UNI)
    est, base = check_run(uni, 1), check_run(paper, 1)
    assert est.headings == 1 and base.headings == 0
    assert est.row_bytes - base.row_bytes == 8 * 4
    assert est.working_bytes > base.working_bytes
    rec = Recorder(2, 4, 2, 2, headings=True)
    per_row = sum(b[0].nbytes for b in rec.buffers.values())
    assert per_row == row_bytes(4, 2, 2, nh=1) == row_bytes(4, 2, 2) + 8 * 4


def test_back_to_points_drops_the_body_keys(paper):
    """Overriding the model to 'single' on a unicycle scenario drops its body keys (a sweep over
    followers.model), and a point scenario with a body key is still refused."""
    uni = with_overrides(paper, {**LIMITS, "followers.headings": 0.5})
    back = with_overrides(uni, {"followers.model": "single"})
    assert back.followers.model == "single" and back.followers.max_speed is None
    assert back.to_dict()["followers"] == paper.to_dict()["followers"]
    arr = with_overrides(paper, {**UNI, "followers.headings": np.zeros(4)})
    assert arr.followers.headings == (0.0, 0.0, 0.0, 0.0)


def test_a_blown_up_stage_is_nan_on_both_backends():
    """Non-finite headings give NaN rates (the integrator's finite check names the time), not
    an input error, on the NumPy path as the compiled one fills NaN; the compiled entry refuses
    a unicycle without headings."""
    from leadfollow.consensus.kernels import closed_loop_into, rate_constants
    from leadfollow.consensus.params import ProtocolParams
    from leadfollow.consensus.protocol import closed_loop

    p = ProtocolParams.from_transfer_function(
        [1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0, d_c=2.0, mu_b=0.0, mu_c=0.0, gamma=0.2,
        leader_gain=1.0, model="unicycle", max_turn_rate=1.0,
    )  # fmt: skip
    x = np.array([[1.0, 0.0], [3.0, 0.0]])  # the headings blew up (the KD-tree refuses NaN x)
    r = closed_loop(x, np.zeros(2), np.zeros((2, 2, 1)), np.ones(2), p, backend="numpy",
                    heading=np.array([0.0, np.nan]))  # fmt: skip
    assert np.isnan(r.velocity).all() and np.isnan(r.heading_rate).all()
    c = rate_constants(p, 2)
    out = (np.empty((2, 2)), np.empty((1, 2, 2)), np.empty(2))
    with pytest.raises(ValueError, match="heading"):
        closed_loop_into(np.zeros((2, 2)), np.zeros(2), np.zeros((1, 2, 2)), np.array([0]),
                         np.array([1]), np.ones(2), c, out)  # fmt: skip
