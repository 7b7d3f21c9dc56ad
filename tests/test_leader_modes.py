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


# -- issue 20: the delay with the observer and the relay ------------------------------------

LINE = [[10.0, 54.0], [10.0, 59.0], [10.0, 64.0], [10.0, 69.0]]  # a chain above the leader


def _moving_chain(tau: float, model: str, duration: float, **control):
    """The 4-follower chain holding its slots behind a leader at about constant velocity
    (0.08 units/s towards a goal 80 away: its velocity changes by 0.1 %/s), no repulsion, no
    obstacles: the graph stays the initial one (a path, H's lambda_max = 3.532)."""
    from leadfollow.sim.scenario import scenario_from_dict

    start = np.array([10.0, 50.0])
    return scenario_from_dict(
        {
            "name": "chain",
            "workspace": {"bounds": [[0.0, 0.0], [100.0, 100.0]]},
            "leader": {"start": start.tolist(), "goal": [90.0, 50.0], "gain": 0.005},
            "planner": {"algorithm": "exact"},
            "followers": {"count": 4, "positions": LINE, "offsets": (LINE - start).tolist()},
            "control": {
                "k": 0.3,
                "controller": {"num": [1.0], "den": [0.0025, 0.1, 1.0]},
                "gamma": 0.2,
                "mu_b": 0.0,
                "mu_c": 0.0,
                "leader_repulsion": False,
                "delay": tau,
                "delay_model": model,
                **control,
            },
            "sim": {"dt": 0.01, "duration": duration},
        }
    )


def _estimate_growth(sc) -> float:
    """max |v_hat - u_0| over the last second against the second from t = 2 s."""
    import warnings

    from leadfollow.sim.simulate import simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(sc, allow_unstable_gain=True, record_every=1)
    t, err = np.asarray(res.t), np.asarray(res.estimate_error)
    assert res.edges.min() == res.edges.max() == 3 and res.leader_links.max() == 1  # a path
    return float(err[t >= t[-1] - 1.0].max() / err[(t >= 2.0) & (t < 3.0)].max())


def test_delayed_observer_all_model_is_stable_below_pi_over_2_gamma_lambda_max():
    """The observer's error e' = -gamma_v H e(t - tau) ("all"): it decays at 0.8 and grows at
    1.2 times pi / (2 gamma_v lambda_max(H)) (the figure the delay report gives)."""
    from leadfollow.sim.admission import scenario_delay

    rep = scenario_delay(_moving_chain(0.1, "all", 6.0, leader_info="observer"))
    lam = 2.0 + 2.0 * np.cos(2.0 * np.pi / 9.0)  # the path's lambda_max(H), pinned at one end
    assert rep.lambda_max == pytest.approx(lam, rel=1e-9)
    assert rep.observer_tau == pytest.approx(np.pi / (2.0 * 2.0 * lam), rel=1e-12)
    assert rep.tau_star > 1.2 * rep.observer_tau  # the position loop keeps both delays
    tau = rep.observer_tau
    below = _estimate_growth(_moving_chain(0.8 * tau, "all", 6.0, leader_info="observer"))
    above = _estimate_growth(_moving_chain(1.2 * tau, "all", 6.0, leader_info="observer"))
    assert below < 0.8 < 1.2 < above, (tau, below, above)


def test_delayed_observer_neighbors_model_is_delay_independent():
    """The "neighbors" model: a positive delay system, stable for every tau when every
    follower has a path to the leader: the error decays above three times the "all" margin."""
    from leadfollow.sim.admission import scenario_delay

    sc = _moving_chain(0.7, "neighbors", 8.0, leader_info="observer")
    rep = scenario_delay(sc)
    assert rep.observer_tau == np.inf and "every tau" in rep.observer_note
    assert 0.7 > 3.0 * np.pi / (2.0 * 2.0 * rep.lambda_max)
    assert _estimate_growth(sc) < 0.9  # (slowly: the delay slows its slowest mode down)


def _constant_velocity_rounds(round_fn, shift: int, rounds: int, period: float):
    """Relay rounds on a chain of 5 (hops 1-5) with a leader at exactly constant velocity and
    the estimates integrated between rounds (d x0_hat/dt = u0, exact here); returns the
    stamps after every round and the worst |x0_hat - x0(t)| of a pinned follower."""
    n, u0 = 5, np.array([0.7, -0.2])
    pairs = (np.arange(n - 1), np.arange(1, n))
    mask = np.zeros(n, bool)
    mask[0] = True
    s = LI.RelayState.empty(n, 2)
    ring: dict = {}
    stamps, worst = [], 0.0
    for r in range(rounds):
        t = r * period
        if r:  # between rounds: the estimate moves with the held u0
            s = LI.RelayState(s.x0 + s.u0 * period, s.u0, s.stamp)
        s = round_fn(s, ring.pop(r - shift, None), t, pairs, mask)
        ring[r] = LI.RelaySent(s, u0 * t + 3.0, u0, t)
        pin = np.isfinite(s.stamp)
        if pin.any():
            worst = max(worst, float(np.abs(s.x0[pin] - (u0 * t + 3.0)).max()))
        stamps.append(s.stamp.copy())
    return np.array(stamps), worst


def _compiled_round(s, sent, t, pairs, mask):
    """:func:`relay_round_delayed` through its compiled twin (positions: a path, 1 apart)."""
    kern = LI.leader_kernels()
    n, d = s.x0.shape
    xt = np.ascontiguousarray(np.stack([np.zeros(n), 1.0 + np.arange(n)]))
    x0 = np.zeros(d)  # rho2 = 1.5: only the first follower is within reach of the leader
    ci, cj = (np.ascontiguousarray(a, dtype=np.intp) for a in pairs)
    heard = sent is not None
    sp = sent.packets if heard else s
    lead = np.concatenate([sent.x0, sent.u0, [sent.time]]) if heard else np.zeros(2 * d + 1)
    out = (np.empty(n), np.empty((d, n)), np.empty((d, n)))
    kern.relay_delayed_into(
        s.stamp, np.ascontiguousarray(s.x0.T), np.ascontiguousarray(s.u0.T), sp.stamp,
        np.ascontiguousarray(sp.x0.T), np.ascontiguousarray(sp.u0.T), lead, heard, xt, x0, t,
        ci, cj, 1.5, *out,
    )  # fmt: skip
    return LI.RelayState(out[1].T.copy(), out[2].T.copy(), out[0])


@pytest.mark.parametrize("round_fn", [LI.relay_round_delayed, _compiled_round])
@pytest.mark.parametrize("tau", [0.03, 0.05])
def test_delayed_relay_pins_within_hops_times_period_plus_tau_and_stays_exact(round_fn, tau):
    """A round every 0.02 s hears what was sent ceil(tau / 0.02) rounds before: hop h is pinned
    at round h x shift, within hops x (period + tau) rounded up to rounds; nothing is heard
    before tau; a constant-velocity leader is estimated exactly (age compensation)."""
    period = 0.02
    shift = LI.relay_sent_round(period, tau)
    assert shift == int(np.ceil(tau / period - 1e-9))
    stamps, worst = _constant_velocity_rounds(round_fn, shift, 30, period)
    first = np.argmax(np.isfinite(stamps), axis=0)  # the round of each follower's first packet
    hops = np.arange(1, 6)
    assert first.tolist() == (hops * shift).tolist()
    bound = np.ceil(hops * (period + tau) / period - 1e-9)
    assert np.all(first <= bound) and np.all(first * period >= tau)
    assert worst < 1e-9
    r = 29  # the newest packet at hop h was sent at round r - h x shift (fixed graph)
    np.testing.assert_allclose(stamps[r], (r - hops * shift) * period, rtol=0, atol=1e-12)
