"""The CBF safety filter in the step loops (issue 19): ``control.safety``.

Both loops filter every follower's velocity at every RK4 stage, or once per step and held over
it (``control.cbf_update``), by the compiled kernel's ``_safety_pass`` or the NumPy reference's
``cbf_filter``; the steps with a relaxed QP and the steps with two agents closer than ``D_s``
are counted alike; the ``crowd`` scenario keeps its distance and arrives; ``"apf"`` (the
paper) is untouched.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from leadfollow.consensus.cbf import separation_bound
from leadfollow.sim.cli import main
from leadfollow.sim.dynamics import State, make_params, rhs
from leadfollow.sim.scenario import load_scenario, scenario_from_dict, with_overrides
from leadfollow.sim.simulate import simulate


def _crowd(**changes):
    """The crowd, small and short: 30 followers for 3 s (the filter busy at the start)."""
    base = {"followers.count": 30, "sim.duration": 3.0, "planner.iterations": 1500}
    return with_overrides(load_scenario("crowd"), {**base, **changes})


@pytest.mark.parametrize("update", ["stage", "step"])
@pytest.mark.parametrize("mode", ["cbf", "apf+cbf"])
def test_compiled_loop_equals_the_reference_loop_with_the_filter(mode, update):
    """Positions and the filter's counts of both loops agree (the compiled kernel against the
    NumPy laws below COMPILED_MIN_AGENTS followers: rounding, through the QPs' projections),
    with the filter at every stage and held over the step."""
    changes = {"control.safety": mode, "followers.spacing": 1.6, "control.cbf_update": update}
    sc = _crowd(**changes)  # slots near D_s
    a = simulate(sc, record_every=1, loop="compiled")
    b = simulate(sc, record_every=1, loop="python", plan=a.plan)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-8)
    sa, sb = a.summary, b.summary
    assert sa.safety == sb.safety == mode
    assert (sa.unsafe_steps, sa.infeasible_steps) == (sb.unsafe_steps, sb.infeasible_steps)
    assert sa.min_agent_distance == pytest.approx(sb.min_agent_distance, abs=1e-8)


def _squeeze(safety: str) -> object:
    """16 followers 1.5 apart told to close up to slots 0.6 apart, beside a leader at rest."""
    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0)), axis=-1).reshape(-1, 2) - 1.5
    data = {
        "name": "squeeze",
        "workspace": {"bounds": [[-20.0, -20.0], [20.0, 20.0]]},
        "leader": {"start": [0.0, -5.0], "goal": [0.0, 15.0], "gain": 1e-12},
        "planner": {"algorithm": "exact"},
        "followers": {"count": 16, "positions": (1.5 * g).tolist(),
                      "offsets": (0.6 * g + [0.0, 5.0]).tolist()},
        "control": {"k": 0.5, "controller": {"num": [1.0], "den": [0.1, 1.0]}, "mu_b": 0.0,
                    "mu_c": 0.0, "leader_repulsion": False, "safety": safety,
                    "max_speed": 3.0},
        "sim": {"dt": 0.01, "duration": 15.0},
    }  # fmt: skip
    return scenario_from_dict(data)


def test_the_filter_acts_and_keeps_the_distance():
    """Slots closer than D_s: the filter holds the followers D_s apart (the run's minimum stays
    above the RK4 bound) where the consensus alone brings them to 0.6."""
    s = simulate(_squeeze("cbf")).summary
    bound = separation_bound(1.0, 2.0, 0.01, 2 * 3.0 * math.sqrt(2)).min_distance
    assert s.cbf_separation_bound == pytest.approx(bound)
    assert s.infeasible_steps == 0
    assert s.min_agent_distance >= bound
    assert s.min_agent_distance > 0.99  # RK4's error is far below its bound here
    assert s.unsafe_steps == 0
    off = simulate(_squeeze("apf")).summary
    assert off.min_agent_distance < 0.61  # the slots themselves, without the filter


def test_the_held_filter_moves_each_follower_by_its_first_stage_output():
    """``cbf_update = "step"``: every step is ``x(t + dt) = x(t) + dt u_f``, ``u_f`` the
    filter's output at the step's start (the rate of the recorded state), to rounding; with the
    filter at every RK4 stage (``"stage"``) a step combines four filtered velocities."""
    worst = {}
    for update in ("step", "stage"):
        sc = with_overrides(_squeeze("cbf"), {"sim.duration": 1.0, "control.cbf_update": update})
        r = simulate(sc, record_every=1)
        params, dt = make_params(sc), sc.sim.dt
        gap = 0.0
        for k in range(len(r.t) - 1):
            s = State.pack(r.positions[k, 0], r.positions[k, 1:], r.controller_states[k])
            u_f = rhs(r.t[k], s, params, r.waypoints[r.targets[k]]).x
            moved = (r.positions[k + 1, 1:] - r.positions[k, 1:]) / dt
            gap = max(gap, float(np.abs(moved - u_f).max()))
        worst[update] = gap
    assert worst["step"] < 1e-10
    assert worst["stage"] > 1e-4


def test_the_held_filter_keeps_d_s_exactly():
    """Held over the step the barrier has no integration error: the squeezed followers never
    come closer than ``D_s`` (to rounding) and the summary's bound is ``D_s`` itself."""
    s = simulate(with_overrides(_squeeze("cbf"), {"control.cbf_update": "step"})).summary
    assert s.infeasible_steps == 0 and s.unsafe_steps == 0
    assert s.cbf_separation_bound == 1.0
    assert 1.0 - 1e-12 <= s.min_agent_distance < 1.01  # held at D_s, not far from it


def test_with_euler_the_held_and_the_staged_filter_are_one_run():
    """Euler has one stage: ``cbf_update = "step"`` and ``"stage"`` give the same bits."""
    base = with_overrides(_squeeze("cbf"), {"sim.duration": 2.0, "sim.integrator": "euler"})
    a = simulate(base, record_every=1)
    b = simulate(with_overrides(base, {"control.cbf_update": "step"}), record_every=1)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.summary.cbf_separation_bound == b.summary.cbf_separation_bound == 1.0


def test_the_held_filter_over_the_threaded_rows_equals_the_reference_loop():
    """Above 64 followers the compiled loop filters over the per-follower rows (threaded); the
    reference loop calls the compiled kernel through ``closed_loop``: with the hold both give
    the same run (the crowd's 100 followers, 1 s)."""
    sc = with_overrides(
        load_scenario("crowd"),
        {"sim.duration": 1.0, "planner.iterations": 1500, "control.cbf_update": "step"},
    )
    a = simulate(sc, record_every=1, loop="compiled")
    b = simulate(sc, record_every=1, loop="python", plan=a.plan)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    assert a.summary.infeasible_steps == b.summary.infeasible_steps


def test_held_unsaturated_unicycles_are_the_single_integrator_run():
    """The hold is of the filter's output, before the look-ahead map: unsaturated unicycles'
    points move by it exactly, as single integrators kept ``D_s + 2 d`` apart."""
    base = with_overrides(_squeeze("cbf"), {"sim.duration": 3.0, "control.cbf_update": "step"})
    uni = simulate(
        with_overrides(base, {"followers.model": "unicycle", "followers.lookahead": 0.2})
    )
    single = simulate(with_overrides(base, {"control.safety_distance": 1.4}))
    assert uni.summary.saturated_steps == 0 and uni.summary.unsafe_steps == 0
    np.testing.assert_allclose(uni.positions, single.positions, rtol=0, atol=1e-9)
    assert single.summary.min_agent_distance < 1.45  # the filter held them at 1.4


@pytest.mark.slow
def test_crowd_keeps_its_distance_and_arrives():
    """The built-in crowd (100 followers at one per 6.25 area) arrives; followers stay above
    the bound, every follower D_s / 2 off the obstacles, and the infeasible steps are counted."""
    s = simulate(load_scenario("crowd")).summary
    assert s.arrived and s.collisions == 0
    assert s.cbf_separation_bound is not None
    assert s.min_agent_distance >= s.cbf_separation_bound
    assert s.min_obstacle_clearance >= 0.5 - 1e-4
    assert s.infeasible_steps is not None and s.unsafe_steps is not None
    assert s.max_cbf_violation is not None and s.max_cbf_violation >= 0


def test_apf_summary_has_no_filter_figures():
    s = simulate(
        with_overrides(load_scenario("paper"), {"sim.duration": 0.5, "planner.iterations": 1000})
    ).summary
    assert s.safety == "apf"
    assert s.unsafe_steps is None and s.infeasible_steps is None
    assert "unsafe_steps" in s.to_dict()


def test_simulate_prints_the_filter_line(tmp_path, capsys):
    path = tmp_path / "c.toml"
    from leadfollow.sim.scenario import dumps_toml

    path.write_text(dumps_toml(_crowd(**{"sim.duration": 0.5}).to_dict()))
    assert main(["simulate", str(path), "--no-figures", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("cbf filter"))
    assert "D_s = 1:" in line and "infeasible steps" in line and "guaranteed >= 0.7435" in line
