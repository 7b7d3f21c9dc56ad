"""The CBF safety filter in the step loops (issue 19): ``control.safety``.

Both loops filter every follower's velocity at every RK4 stage (the compiled kernel's
``_safety_pass``, the NumPy reference's ``cbf_filter``); the steps with a relaxed QP and the
steps with two agents closer than ``D_s`` are counted alike; the ``crowd`` scenario keeps its
distance and arrives; ``"apf"`` (the paper) is untouched.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from leadfollow.consensus.cbf import separation_bound
from leadfollow.sim.cli import main
from leadfollow.sim.scenario import load_scenario, scenario_from_dict, with_overrides
from leadfollow.sim.simulate import simulate


def _crowd(**changes):
    """The crowd, small and short: 30 followers for 3 s (the filter busy at the start)."""
    base = {"followers.count": 30, "sim.duration": 3.0, "planner.iterations": 1500}
    return with_overrides(load_scenario("crowd"), {**base, **changes})


@pytest.mark.parametrize("mode", ["cbf", "apf+cbf"])
def test_compiled_loop_equals_the_reference_loop_with_the_filter(mode):
    """Positions and the filter's counts of both loops agree (the compiled kernel against the
    NumPy laws below COMPILED_MIN_AGENTS followers: rounding, through the QPs' projections)."""
    sc = _crowd(**{"control.safety": mode, "followers.spacing": 1.6})  # slots near D_s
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
