"""The leader-information modes wired into the closed loop and the step loops (issue 18):
``control.leader_info = "observer"`` and ``"relay"`` through :func:`closed_loop`, both step
loops and the analysis (the laws alone: tests/test_leader_info.py)."""

from __future__ import annotations

import numpy as np
import pytest
from leadfollow.consensus import leader_info as LI
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from leadfollow.consensus.params import ProtocolParams
from leadfollow.consensus.protocol import closed_loop
from leadfollow.sim.integrator import rk4_step

GAINS = dict(k=1.0, rho=5.0, d_b=0.5, d_c=0.5, mu_b=0.0, mu_c=0.0, gamma=0.5, leader_gain=1.0)


def _params(mode: str, gamma_v: float = 2.0) -> ProtocolParams:
    return ProtocolParams.from_controller(
        Controller([1.0], [0.01, 0.2, 1.0]), leader_info=mode, observer_gain=gamma_v, **GAINS
    )


def _observer_step(x, x0, z, target, p, w, dt):
    """One RK4 step of the observer block alone through ``closed_loop`` (positions frozen:
    a fixed graph, a constant leader velocity)."""

    def f(v):
        return closed_loop(x, x0, z, target, p, backend="numpy", leader_state=v).leader_state_rate

    return rk4_step(lambda _t, v: f(v), 0.0, w, dt)


@pytest.mark.parametrize("d", [2, 3])
def test_observer_in_the_loop_converges_at_gamma_v_lambda_min(d):
    """A chain of 6 followers 4 apart (rho = 5), the first near the leader: the estimate error
    of the wired observer decays at gamma_v lambda_min(H) (observer_analysis, exact)."""
    n, gamma_v = 6, 2.0
    p = _params("observer", gamma_v)
    x = np.zeros((n, d))
    x[:, 0] = 4.0 * np.arange(1, n + 1)
    x0, target = np.zeros(d), np.full(d, 3.0)
    z = np.zeros((n, d, p.nc))
    u0 = closed_loop(x, x0, z, target, p, leader_state=np.zeros((n, d))).leader_velocity
    pairs = radius_pairs(x, p.rho)
    rep = LI.observer_analysis(n, (pairs.i, pairs.j), leader_links(x, x0, p.rho), gamma_v)
    assert rep.rate_exact and rep.n_unreachable == 0
    w = np.random.default_rng(d).normal(size=(n, d))
    dt, norms = 0.05, []
    for s in range(601):
        if s in (300, 600):
            norms.append(np.linalg.norm(w - u0))
        w = _observer_step(x, x0, z, target, p, w, dt)
    measured = np.log(norms[0] / norms[1]) / (300 * dt)
    assert measured == pytest.approx(rep.rate, rel=0.01)
    assert norms[1] < norms[0]


@pytest.mark.parametrize("d", [2, 3])
def test_observer_error_in_the_loop_never_grows_under_random_switching(d):
    """A new random graph at every step (some unpinned): ||v_hat - u0|| never grows (the common
    Lyapunov function), and shrinks over the run."""
    rng = np.random.default_rng(20 + d)
    n, gamma_v, dt = 20, 1.0, 0.05  # dt gamma_v lambda_max <= 0.05 (2 * 19 + 1) < 2.785
    p = _params("observer", gamma_v)
    x0, target = np.zeros(d), np.full(d, 4.0)
    z = np.zeros((n, d, p.nc))
    w = rng.normal(size=(n, d))
    u0 = closed_loop(rng.uniform(-8, 8, (n, d)), x0, z, target, p, leader_state=w)
    e0 = prev = np.linalg.norm(w - u0.leader_velocity)
    for _ in range(150):
        x = rng.uniform(-8, 8, (n, d))
        w = _observer_step(x, x0, z, target, p, w, dt)
        now = np.linalg.norm(w - u0.leader_velocity)
        assert now <= prev * (1 + 1e-12)
        prev = now
    assert prev < 0.5 * e0


CHAIN = [[1.0, 4.0], [1.0, 9.0], [1.0, 14.0], [1.0, 19.0]]  # 5 apart, rho = 6: hops 1, 2, 3, 4


def _chain(mode: str, **extra):
    from leadfollow.sim.scenario import load_scenario, with_overrides

    return with_overrides(
        load_scenario("paper"),
        {
            "followers.spawn_box": None,
            "followers.positions": CHAIN,
            "sim.duration": 0.1,
            "planner.iterations": 1000,
            "control.leader_info": mode,
            **extra,
        },
    )


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_relay_reaches_every_connected_follower_within_hops_times_period(loop):
    """A chain of 4 followers (hops 1-4 on the initial graph), one relay round every 3 steps:
    after the round at step 3 r the followers within r + 1 hops are pinned, so the farthest is
    pinned at step (4 - 1) 3 <= hops x period; the oldest packet held is (hops - 1) periods plus
    the steps since the last round."""
    from leadfollow.sim.simulate import simulate

    period = 3
    res = simulate(_chain("relay", **{"control.relay_period": period}), record_every=1, loop=loop)
    x = np.asarray(res.positions[0, 1:])
    pairs = radius_pairs(x, 6.0)
    hops = LI.leader_hops(4, (pairs.i, pairs.j), leader_links(x, res.positions[0, 0], 6.0))
    assert hops.tolist() == [1, 2, 3, 4]
    steps = np.arange(len(res.t))
    expected = [int(np.count_nonzero(hops <= s // period + 1)) for s in steps]
    assert res.relay_pinned.tolist() == expected
    first_all = int(np.argmax(res.relay_pinned == 4))
    assert first_all == (hops.max() - 1) * period <= hops.max() * period
    dt = res.summary.dt
    age = [(min(s // period + 1, 4) - 1) * period * dt + (s % period) * dt for s in steps]
    np.testing.assert_allclose(res.relay_age, age, atol=1e-12)
    assert res.summary.final_relay_pinned == 4


@pytest.mark.parametrize("mode", ["observer", "relay"])
def test_compiled_loop_equals_the_reference_loop(mode):
    """Both step loops on the chain, with the mode's state and rounds: positions, controller
    states and the mode's series agree to rounding (the compiled kernel against the NumPy laws
    below COMPILED_MIN_AGENTS followers)."""
    from leadfollow.sim.simulate import simulate

    sc = _chain(mode, **{"control.relay_period": 2})
    a = simulate(sc, record_every=1, loop="python")
    b = simulate(sc, record_every=1, loop="compiled")
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.controller_states, a.controller_states, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.leader_lag, a.leader_lag, rtol=0, atol=1e-12)
    series = "estimate_error" if mode == "observer" else "relay_age"
    np.testing.assert_allclose(getattr(b, series), getattr(a, series), rtol=0, atol=1e-12)
    assert a.summary.leader_info == mode and a.summary.leader_info_guarantee.startswith(mode)
