"""Integrators (measured orders), finiteness checks and the a-priori step bound."""

from __future__ import annotations

import numpy as np
import pytest
from leadfollow.consensus.params import ProtocolParams
from leadfollow.sim.dynamics import State, rhs
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.integrator import (
    check_dt,
    check_finite,
    euler_step,
    max_stable_dt_hint,
    rk4_step,
    stability_limit,
)

BASE = dict(rho=6.0, d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)


def smooth(t, y):
    """Nonlinear, non-autonomous, smooth: a damped pendulum with forcing."""
    return np.array([y[1], -np.sin(y[0]) - 0.1 * y[1] + 0.3 * np.cos(t)])


def integrate(step, f, y0, dt, t_end):
    y, t = y0, 0.0
    for _ in range(round(t_end / dt)):
        y = step(f, t, y, dt)
        t += dt
    return y


def observed_order(step, f, y0, dt, t_end, ref_dt, vec=lambda y: y):
    ref = vec(integrate(rk4_step, f, y0, ref_dt, t_end))
    e1 = np.abs(vec(integrate(step, f, y0, dt, t_end)) - ref).max()
    e2 = np.abs(vec(integrate(step, f, y0, dt / 2, t_end)) - ref).max()
    return np.log2(e1 / e2)


@pytest.mark.parametrize(("step", "order", "dt"), [(rk4_step, 4, 0.1), (euler_step, 1, 0.01)])
def test_measured_order_on_smooth_ode(step, order, dt):
    p = observed_order(step, smooth, np.array([1.0, 0.0]), dt, 2.0, 0.005)
    assert abs(p - order) < 0.15, p


@pytest.mark.parametrize(("step", "order", "dt"), [(rk4_step, 4, 0.025), (euler_step, 1, 0.01)])
def test_measured_order_on_closed_loop_state(step, order, dt):
    # two followers 2.9 apart (they approach to 0.6 > d_b), both pinned: nothing switches
    p = ProtocolParams.from_transfer_function([1.0], [0.1, 1.0], k=0.5, **{**BASE, "d_b": 0.2})
    s0 = State.pack([0.0, 0.0], [[1.0, 0.5], [3.5, 2.0]], nc=p.nc)

    def f(t, y):
        return rhs(t, y, p, np.array([1.0, 1.0]))

    got = observed_order(step, f, s0, dt, 1.0, 0.0025, vec=lambda y: y.flat)
    assert abs(got - order) < 0.25, got
    assert isinstance(step(f, 0.0, s0, dt), State)


def test_check_finite_passes_and_raises_with_time():
    s = State.pack([0.0, 0.0], [[1.0, 2.0]], nc=1)
    check_finite(s, 0.0)
    bad = s.copy()
    bad.z[0, 0, 0] = np.nan
    with pytest.raises(SimulationError, match=r"not finite at t = 3\.25 .*smaller dt"):
        check_finite(bad, 3.25)
    big = s.copy()
    big.x[0, 1] = 2e6
    with pytest.raises(SimulationError, match=r"exploded at t = 1 .*0\.005 instead of 0\.01"):
        check_finite(big, 1.0, dt=0.01)
    moved = s.copy()
    moved.x[0, 0] += 3.0
    check_finite(moved, 0.5, previous=s)  # no bound given: not checked
    with pytest.raises(SimulationError, match=r"jumped 3 > 2 in one step at t = 0\.5"):
        check_finite(moved, 0.5, previous=s, max_step=2.0)
    # per-agent displacement: two agents moving 1.5 each is not one agent moving 2.1
    s3 = State.pack([0.0, 0.0], [[0.0, 0.0], [5.0, 0.0], [9.0, 0.0]], nc=1)
    m3 = s3.copy()
    m3.x[:2, 0] += 1.5
    check_finite(m3, 0.0, previous=s3, max_step=2.0)
    m3.x[2] += [1.5, 1.5]
    with pytest.raises(SimulationError, match=r"jumped 2\.12 > 2"):
        check_finite(m3, 0.0, previous=s3, max_step=2.0)
    lead = s3.copy()
    lead.x0[1] = 2.5
    with pytest.raises(SimulationError, match=r"jumped 2\.5 > 2"):
        check_finite(lead, 0.0, previous=s3, max_step=2.0)
    with pytest.raises(SimulationError, match="not finite at t = 2"):
        check_finite(np.array([1.0, np.inf]), 2.0)


def test_stability_limits():
    assert stability_limit(-1.0, "euler") == pytest.approx(2.0, rel=1e-9)
    assert stability_limit(-10.0, "rk4") == pytest.approx(0.27853, rel=1e-4)
    lam = -1.0 + 10.0j
    assert stability_limit(lam, "euler") == pytest.approx(2 / abs(lam) ** 2, rel=1e-9)
    assert stability_limit(0.5, "rk4") == np.inf
    assert stability_limit(-3.0j, "euler") == np.inf  # not a stiffness limit (marginal mode)


def test_hint_is_sharp_for_a_linear_loop():
    """One pinned follower, no repulsion in play: the linearisation is exact."""
    p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=40.0, **BASE)
    hint = max_stable_dt_hint(p, 1, max_degree=0)
    assert hint.limiting == "consensus/controller"
    x0 = np.zeros(2)

    def f(t, y):
        return rhs(t, y, p, x0)

    def final_error(dt):
        s = State.pack(x0, [[0.5, 0.0]], nc=p.nc)
        for _ in range(400):
            s = rk4_step(f, 0.0, s, dt)
        return np.abs(s.x).max()

    assert final_error(0.97 * hint.dt) < 0.5
    assert final_error(1.03 * hint.dt) > 0.5


def test_hint_components():
    p = ProtocolParams.from_transfer_function([1.0], [0.01, 0.2, 1.0], k=0.5, **BASE)
    h = max_stable_dt_hint(p, 4)
    assert h.rate_pair == pytest.approx(2 * 80 * (2 / 1**3 - 1 / (2 * 1**2)))
    assert h.rate_obstacle == 0.0  # no obstacles
    closer = max_stable_dt_hint(p, 4, min_separation=0.5)
    assert closer.dt < h.dt / 5
    assert max_stable_dt_hint(p, 4, method="euler").dt < h.dt
    crowd = max_stable_dt_hint(p, 4, close_neighbours=3)
    assert crowd.rate_pair == pytest.approx(3 * h.rate_pair)
    po = ProtocolParams.from_transfer_function(
        [1.0], [1.0, 1.0], k=0.1, centers=[[0.0, 0.0]], radii=[1.0], **{**BASE, "mu_b": 1.0}
    )
    ho = max_stable_dt_hint(po, 4)
    assert ho.limiting == "obstacle repulsion" and ho.rate_obstacle > 0


def test_check_dt_accepts_and_rejects():
    p = ProtocolParams.from_transfer_function([1.0], [0.01, 0.2, 1.0], k=0.5, **BASE)
    assert check_dt(0.005, p, 4).dt > 0.005
    with pytest.raises(ScenarioError) as info:
        check_dt(0.05, p, 4, min_separation=1.0)
    msg = str(info.value)
    assert msg.startswith("dt: got 0.05; expected at most 0.0116 for rk4 (pair repulsion")
    assert "separation 1" in msg and "\n" not in msg


def test_the_guard_bounds_the_graphs_the_dt_check_covers():
    """``max_lambda`` caps the modes checked at ``min(N + 1, max_lambda)``: a run whose guard
    stops at ``k lambda >= GM`` needs the step of ``GM/k - 1`` followers, not of N."""
    p = ProtocolParams.from_transfer_function([1.0], [0.0004, 0.04, 1.0], k=1.2, **BASE)
    big = max_stable_dt_hint(p, 10_000)
    guarded = max_stable_dt_hint(p, 10_000, max_lambda=100 / 1.2)
    assert big.limiting == "consensus/controller" and big.dt < 0.01 < guarded.dt
    assert max_stable_dt_hint(p, 83, max_lambda=1e9).dt == max_stable_dt_hint(p, 83).dt
    assert max_stable_dt_hint(p, 10_000, max_lambda=84.0).dt == max_stable_dt_hint(p, 83).dt
    assert max_stable_dt_hint(p, 10, max_lambda=84.0).dt == max_stable_dt_hint(p, 10).dt


BAD = [
    (lambda p: check_dt(0.0, p, 4), ScenarioError, "dt: got 0.0; expected a positive"),
    (lambda p: check_dt(float("nan"), p, 4), ScenarioError, "dt: got nan"),
    (lambda p: max_stable_dt_hint(p, -1), ScenarioError, "n_followers: got -1"),
    (lambda p: max_stable_dt_hint(p, 4, method="rk2"), ScenarioError, "method: got 'rk2'"),
    (lambda p: max_stable_dt_hint(p, 4, min_separation=0.0), ScenarioError, "min_separation"),
    (lambda p: max_stable_dt_hint(p, 4, min_clearance=-1.0), ScenarioError, "min_clearance"),
    (lambda p: max_stable_dt_hint(p, 4, max_lambda=0.0), ScenarioError, "max_lambda: got 0.0"),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call, error, message):
    p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, **BASE)
    with pytest.raises(error) as info:
        call(p)
    assert message in str(info.value)
