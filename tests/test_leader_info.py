"""Leader information (issue 18): the velocity observer, the multi-hop relay, their compiled
twins and their analysis (leadfollow.consensus.leader_info)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from leadfollow.consensus import leader_info as LI
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import k_star
from leadfollow.consensus.graph import DENSE_LIMIT, grounded_from_pairs
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from leadfollow.sim.integrator import rk4_step

SWARM_C = Controller([1.0], [0.0004, 0.04, 1.0])


def _geometric(rng, n, d, side, rho):
    """Random positions in a box, their rho-pairs and the leader links of a leader at 0."""
    x = rng.uniform(-side, side, size=(n, d))
    i, j = radius_pairs(x, rho, method="tree")
    return x, (i, j), leader_links(x, np.zeros(d), rho)


def _rk4(f, y, dt):
    """One RK4 step of the autonomous ``y' = f(y)`` (the integrator's own step)."""
    return rk4_step(lambda _t, v: f(v), 0.0, y, dt)


# -- the observer law --------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_observer_rate_is_minus_gamma_h_times_the_error(d):
    rng = np.random.default_rng(d)
    n = 25
    _, pairs, mask = _geometric(rng, n, d, 6.0, 4.0)
    v = rng.normal(size=(n, d))
    u0 = rng.normal(size=d)
    h = grounded_from_pairs(n, *pairs, mask, dense=True)
    got = LI.observer_rate(v, u0, pairs, mask, 0.7)
    # with u0 constant: -gamma_v (H kron I)(v - 1 u0), the error equation of the docstring
    np.testing.assert_allclose(got, -0.7 * h @ (v - u0), rtol=0, atol=1e-12)
    # at consensus on u0 the estimates stay there, whatever the graph
    assert np.array_equal(LI.observer_rate(np.tile(u0, (n, 1)), u0, pairs, mask, 0.7), 0 * v)


@pytest.mark.parametrize("d", [2, 3])
def test_observer_converges_at_the_predicted_rate_on_a_fixed_graph(d):
    rng = np.random.default_rng(10 + d)
    n = 30
    _, pairs, mask = _geometric(rng, n, d, 8.0 if d == 2 else 4.5, 5.0)
    rep = LI.observer_analysis(n, pairs, mask, 3.0)
    assert rep.n_unreachable == 0 and rep.lambda_method == "dense" and rep.rate_exact
    h = grounded_from_pairs(n, *pairs, mask, dense=True)
    lam = np.linalg.eigvalsh(h)
    assert math.isclose(rep.rate, 3.0 * lam[0], rel_tol=1e-12)
    assert math.isclose(rep.stiffness, 3.0 * lam[-1], rel_tol=1e-12)
    assert rep.rate_switching_bound <= rep.rate  # the bound over all connected pinned graphs
    u0 = rng.normal(size=d)
    v = rng.normal(size=(n, d))
    dt = 0.2 * rep.dt_max_rk4
    gap = 3.0 * (lam[1] - lam[0])  # the second mode has died out after ~8 / gap
    t_fit = 8.0 / gap
    steps = math.ceil(2 * t_fit / dt)
    norms, e0 = [], np.linalg.norm(v - u0)
    for s in range(steps + 1):
        t = s * dt
        e = np.linalg.norm(v - u0)
        # the Lyapunov bound holds at every instant
        assert e <= e0 * math.exp(-rep.rate * t) * (1 + 1e-9)
        norms.append(e)
        v = _rk4(lambda w: LI.observer_rate(w, u0, pairs, mask, 3.0), v, dt)
    t = np.arange(steps + 1) * dt
    late = t >= t_fit
    slope = np.polyfit(t[late], np.log(np.asarray(norms)[late]), 1)[0]
    assert math.isclose(-slope, rep.rate, rel_tol=0.02), (slope, rep.rate)


@pytest.mark.parametrize("d", [2, 3])
def test_observer_error_never_grows_under_random_switching(d):
    rng = np.random.default_rng(20 + d)
    n, gamma = 20, 2.0
    # RK4 is contractive for every graph when dt gamma lambda_max <= RK4_REAL_LIMIT, and
    # lambda_max(H) <= 2 (n - 1) + 1 (Gershgorin) for any 0/1 graph
    dt = 0.99 * LI.RK4_REAL_LIMIT / (gamma * (2 * (n - 1) + 1))
    u0 = rng.normal(size=d)
    v = rng.normal(size=(n, d)) * 3
    prev = np.linalg.norm(v - u0)
    start, unpinned_steps, pinned_drop = prev, 0, 0.0
    for _ in range(400):
        rho = rng.uniform(1.0, 6.0)
        x = rng.uniform(-8, 8, size=(n, d))
        pairs = radius_pairs(x, rho, method="tree")
        mask = leader_links(x, rng.uniform(-8, 8, size=d), rho)
        if rng.random() < 0.3:
            mask[:] = False  # nobody hears the leader: e may stay, but never grows
        reach = LI.leader_hops(n, pairs, mask) > 0
        prev_sum = (v - u0).sum(0)
        v = _rk4(lambda w, p=pairs, m=mask: LI.observer_rate(w, u0, p, m, gamma), v, dt)
        now = np.linalg.norm(v - u0)
        assert now <= prev * (1 + 1e-12), (now, prev)
        if not reach.any():
            unpinned_steps += 1
            # no leader information: pure averaging, the sum of the errors is conserved
            np.testing.assert_allclose((v - u0).sum(0), prev_sum, rtol=0, atol=1e-9)
        else:
            pinned_drop += prev - now
        prev = now
    assert unpinned_steps > 0 and pinned_drop > 0 and prev < 0.5 * start


# -- the relay ---------------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_relay_reaches_every_connected_follower_within_hops_times_period(d):
    rng = np.random.default_rng(30 + d)
    n, period = 120, 0.05
    _, pairs, mask = _geometric(rng, n, d, 14.0, 3.5)
    hops = LI.leader_hops(n, pairs, mask)
    assert (hops > 1).any() and (hops == -1).any()  # multi-hop, and some cut off
    u0 = rng.normal(size=d)
    x0 = rng.normal(size=d)
    s = LI.RelayState.empty(n, d)
    for r in range(hops.max() + 3):
        t = r * period
        s = LI.relay_round(s, x0 + u0 * t, u0, t, pairs, mask)
        est = LI.relay_estimate(s, t + 0.3 * period)
        reached = (hops > 0) & (hops <= r + 1)
        assert np.array_equal(est.pinned, reached)  # pinned exactly (h - 1) periods after
        # the packet of a follower h hops away is h - 1 rounds old
        np.testing.assert_allclose(s.stamp[reached], (r - hops[reached] + 1) * period, atol=1e-12)
        # x0 + u0 age is the leader's position for a leader at constant velocity
        np.testing.assert_allclose(
            est.x0_hat[reached],
            np.tile(x0 + u0 * (t + 0.3 * period), (reached.sum(), 1)),
            atol=1e-12,
        )
        np.testing.assert_array_equal(est.u0[reached], np.tile(u0, (reached.sum(), 1)))
    assert np.all(np.isneginf(s.stamp[hops == -1]))  # no path: never pinned
    assert np.all(np.isinf(LI.relay_estimate(s, t).age[hops == -1]))
    rep = LI.relay_analysis(SWARM_C, n, pairs, mask, relay_period=period)
    assert rep.n_pinned == int((hops > 0).sum()) and rep.max_hops == hops.max()
    assert math.isclose(rep.max_delay, (hops.max() - 1) * period)
    assert rep.max_delay <= rep.arrival_bound


@pytest.mark.parametrize("side, everyone", [(9.0, False), (5.0, True)])
def test_relay_analysis_k_star_is_theorem_1_with_every_connected_follower_pinned(side, everyone):
    rng = np.random.default_rng(40)
    n = 60
    _, pairs, mask = _geometric(rng, n, 2, side, 3.0)
    pinned = LI.leader_hops(n, pairs, mask) > 0
    assert 0 < mask.sum() < pinned.sum() and pinned.all() == everyone
    rep = LI.relay_analysis(SWARM_C, n, pairs, mask)
    h_relay = grounded_from_pairs(n, *pairs, pinned, dense=True)
    h_direct = grounded_from_pairs(n, *pairs, mask, dense=True)
    lam = np.linalg.eigvalsh(h_relay)[-1]
    assert math.isclose(rep.lambda_max, lam, rel_tol=1e-12) and rep.k_star_exact
    assert math.isclose(rep.k_star, 100.0 / lam, rel_tol=1e-12)
    # Weyl: lambda_max(H) <= lambda_max(H_relay) <= lambda_max(H) + 1
    lam_d = np.linalg.eigvalsh(h_direct)[-1]
    assert lam_d - 1e-12 <= lam <= lam_d + 1 + 1e-12
    eig = np.linalg.eigvalsh(h_relay)
    # lambda_min without a solve: 1 exactly with every follower pinned (L + I), else 0
    assert rep.lambda_min == (1.0 if pinned.all() else 0.0)
    assert math.isclose(rep.lambda_min, max(eig[0], 0.0), abs_tol=1e-12)
    if pinned.all():
        assert math.isclose(rep.k_star, k_star(SWARM_C, h_relay), rel_tol=1e-12)
    sparse_rep = LI.relay_analysis(SWARM_C, n, pairs, mask, dense_limit=10)
    assert sparse_rep.lambda_method == "lanczos"
    assert math.isclose(sparse_rep.k_star, rep.k_star, rel_tol=1e-8)


def test_relay_ties_and_synchrony():
    # a path 0-1-2-3 with follower 0 hearing the leader: one hop per round, never two
    pairs = (np.array([0, 1, 2]), np.array([1, 2, 3]))
    mask = np.array([True, False, False, False])
    s = LI.RelayState.empty(4, 2)
    s = LI.relay_round(s, [0.0, 0.0], [1.0, 1.0], 0.0, pairs, mask)
    assert s.stamp.tolist() == [0.0, -np.inf, -np.inf, -np.inf]
    s2 = LI.relay_round(s, [1.0, 1.0], [1.0, 1.0], 1.0, pairs, mask)
    assert s2.stamp.tolist() == [1.0, 0.0, -np.inf, -np.inf]
    assert s.stamp.tolist() == [0.0, -np.inf, -np.inf, -np.inf]  # the input is not modified
    # a stale packet never replaces a fresher one
    s3 = LI.relay_round(s2, [2.0, 2.0], [1.0, 1.0], 2.0, pairs, np.zeros(4, bool))
    assert s3.stamp.tolist() == [1.0, 1.0, 0.0, -np.inf]


# -- compiled twins ----------------------------------------------------------------------------


def _filtered(x, x0, ci, cj, rho):
    keep = np.einsum("md,md->m", x[ci] - x[cj], x[ci] - x[cj]) <= rho * rho
    return (ci[keep], cj[keep]), leader_links(x, x0, rho)


@pytest.mark.xdist_group("numba")
@pytest.mark.parametrize("d", [2, 3])
def test_compiled_twins_match_numpy(d):
    kern = LI.leader_kernels()
    assert kern is not None
    rng = np.random.default_rng(50 + d)
    for _ in range(4):
        n, rho = int(rng.integers(5, 200)), float(rng.uniform(1.0, 4.0))
        x = rng.uniform(-10, 10, size=(n, d))
        x0 = rng.uniform(-5, 5, size=d)
        ci, cj = radius_pairs(x, 1.5 * rho, method="tree")  # candidates: a superset
        pairs, mask = _filtered(x, x0, ci, cj, rho)
        xt = np.ascontiguousarray(x.T)
        v = rng.normal(size=(n, d))
        u0 = rng.normal(size=d)
        out = np.empty((d, n))
        kern.observer_rate_into(np.ascontiguousarray(v.T), u0, xt, x0, ci, cj, rho * rho, 1.7, out)
        ref = LI.observer_rate(v, u0, pairs, mask, 1.7)
        np.testing.assert_allclose(out.T, ref, rtol=0, atol=1e-12)
        stamp = np.where(rng.random(n) < 0.3, -np.inf, rng.integers(0, 5, n) * 0.1)
        # equal stamps carry equal packets (one leader sample): one random sample per stamp
        key = np.unique(stamp, return_inverse=True)[1]
        samples_x = rng.normal(size=(key.max() + 1, d))
        samples_u = rng.normal(size=(key.max() + 1, d))
        st = LI.RelayState(samples_x[key], samples_u[key], stamp)
        out_s, out_x, out_u = np.empty(n), np.empty((d, n)), np.empty((d, n))
        kern.relay_round_into(
            st.stamp, np.ascontiguousarray(st.x0.T), np.ascontiguousarray(st.u0.T), xt, x0, u0,
            1.0, ci, cj, rho * rho, out_s, out_x, out_u,
        )  # fmt: skip
        ref_s = LI.relay_round(st, x0, u0, 1.0, pairs, mask)
        assert np.array_equal(out_s, ref_s.stamp)
        np.testing.assert_array_equal(out_x.T, ref_s.x0)
        np.testing.assert_array_equal(out_u.T, ref_s.u0)
        for max_age in (math.inf, 0.25):
            ex, eu, ea = np.empty((d, n)), np.empty((d, n)), np.empty(n)
            ep = np.empty(n, dtype=np.bool_)
            kern.relay_estimate_into(
                ref_s.stamp, np.ascontiguousarray(ref_s.x0.T), np.ascontiguousarray(ref_s.u0.T),
                1.05, max_age, ex, eu, ea, ep,
            )  # fmt: skip
            est = LI.relay_estimate(ref_s, 1.05, max_age=max_age)
            assert np.array_equal(ep, est.pinned) and np.array_equal(ea, est.age)
            np.testing.assert_allclose(ex.T, est.x0_hat, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(eu.T, est.u0)


# -- analysis ----------------------------------------------------------------------------------


def test_rk4_real_limit_is_where_the_stability_polynomial_returns_to_one():
    def r(x):
        return 1 - x + x**2 / 2 - x**3 / 6 + x**4 / 24

    c = LI.RK4_REAL_LIMIT
    assert math.isclose(r(c), 1.0, abs_tol=1e-12) and 2.78 < c < 2.79
    xs = np.linspace(1e-6, c, 1000)
    assert np.all(np.abs(r(xs)) <= 1 + 1e-12) and abs(r(c * 1.001)) > 1


def test_direct_lag_matches_the_inverse_of_h():
    rng = np.random.default_rng(60)
    n = 50
    _, pairs, mask = _geometric(rng, n, 2, 7.0, 3.5)
    assert (LI.leader_hops(n, pairs, mask) > 0).all()
    c = Controller([2.0], [0.0025, 0.1, 1.0])  # C(0) = 2
    p = LI.direct_lag(c, 0.8, 0.5, n, pairs, mask)
    w = np.linalg.solve(grounded_from_pairs(n, *pairs, mask, dense=True), np.ones(n))
    assert w.min() > 0  # H^-1 >= 0: every slot trails
    assert math.isclose(p.lag_max, 0.5 * w.max() / (0.8 * 2.0), rel_tol=1e-10)
    assert math.isclose(p.lag_centroid, 0.5 * w.mean() / (0.8 * 2.0), rel_tol=1e-10)
    assert math.isclose(w[p.farthest], w.max(), rel_tol=1e-10) and p.lag_centroid < p.lag_max


def test_observer_analysis_sparse_agrees_with_dense_and_flags_unreachable():
    rng = np.random.default_rng(70)
    n = 80
    _, pairs, mask = _geometric(rng, n, 2, 8.0, 3.5)
    reach = LI.leader_hops(n, pairs, mask) > 0
    dense = LI.observer_analysis(n, pairs, mask, 2.0)
    sparse = LI.observer_analysis(n, pairs, mask, 2.0, dense_limit=10)
    assert sparse.lambda_method == "lanczos"
    assert math.isclose(sparse.stiffness, dense.stiffness, rel_tol=1e-8)
    assert sparse.stiffness <= sparse.stiffness_bound
    if reach.all():
        assert math.isclose(sparse.rate, dense.rate, rel_tol=1e-6)
    none = LI.observer_analysis(n, pairs, np.zeros(n, bool), 2.0)
    assert none.n_unreachable == n and none.rate == 0.0


@pytest.mark.parametrize("n, side", [(40, 7.0), (400, 14.0)])
def test_observer_analysis_takes_the_gain_analysis_spectrum(n, side, monkeypatch):
    """Admission hands the gain analysis's extreme eigenvalues of H to the observer's: the same
    report as its own solve (dense at 40 followers, sparse at 400), no second solve; a spectrum
    whose Gershgorin bound is not this graph's is not taken."""
    from leadfollow.consensus.gain import analyse
    from leadfollow.consensus.graph import sparse_adjacency

    rng = np.random.default_rng(n)
    _, pairs, mask = _geometric(rng, n, 2, side, 3.0)
    rep = analyse(SWARM_C, sparse_adjacency(n, *pairs, mask), 1.0, switching=False)
    own = LI.observer_analysis(n, pairs, mask, 2.0)
    assert own.lambda_method == ("dense" if n <= DENSE_LIMIT else "lanczos")
    solves = []
    real = LI.extreme_eigenvalues
    monkeypatch.setattr(
        LI, "extreme_eigenvalues", lambda *a, **k: solves.append(1) or real(*a, **k)
    )
    taken = LI.observer_analysis(n, pairs, mask, 2.0, spectrum=rep.spectrum)
    assert solves == [] and taken == own  # every field, bit for bit
    other = dataclasses.replace(rep.spectrum, gershgorin=rep.spectrum.gershgorin + 1.0)
    again = LI.observer_analysis(n, pairs, mask, 2.0, spectrum=other)
    assert solves == [1] and again == own


def test_admission_solves_the_observer_spectrum_once(monkeypatch):
    """An observer-mode admission computes H's extreme eigenvalues in the gain analysis only."""
    from leadfollow.consensus import gain, graph
    from leadfollow.sim import analysis
    from leadfollow.sim.admission import admit
    from leadfollow.sim.scenario import load_scenario, with_overrides

    sc = with_overrides(load_scenario("swarm"), {"control.leader_info": "observer"})
    calls = []
    for mod in (graph, gain, analysis, LI):
        real = mod.extreme_eigenvalues
        monkeypatch.setattr(
            mod, "extreme_eigenvalues", lambda *a, _r=real, **k: calls.append(1) or _r(*a, **k)
        )
    admitted = admit(sc, switching=False)
    assert admitted.leader_info.observer is not None and len(calls) == 1


# -- bad input ---------------------------------------------------------------------------------

_P = (np.array([0]), np.array([1]))
_M = np.array([True, False])
_V = np.zeros((2, 2))
_S = LI.RelayState.empty(2, 2)

BAD = [
    (lambda: LI.observer_rate(_V, [0, 0], _P, _M, 0.0), "gamma_v: got 0.0"),
    (lambda: LI.observer_rate(_V, [0, 0], _P, _M, -1.0), "gamma_v: got -1.0"),
    (lambda: LI.observer_rate(_V, [0, 0], _P, _M, "fast"), "gamma_v: got 'fast'"),
    (lambda: LI.observer_rate(_V, [0, 0], _P, _M, math.nan), "gamma_v: got nan"),
    (lambda: LI.observer_rate(np.zeros((2, 4)), [0, 0], _P, _M, 1.0), "v_hat: got (2, 4)"),
    (lambda: LI.observer_rate([[0, math.inf], [0, 0]], [0, 0], _P, _M, 1.0), "v_hat: got"),
    (lambda: LI.observer_rate(_V, [0, 0, 0], _P, _M, 1.0), "u0: got (3,)"),
    (lambda: LI.observer_rate(_V, [0, math.nan], _P, _M, 1.0), "u0: got [0.0, nan]"),
    (lambda: LI.observer_rate(_V, [0, 0], _P, [True], 1.0), "leader_mask: got (1,)"),
    (lambda: LI.observer_rate(_V, [0, 0], ([0], [5]), _M, 1.0), "pairs: got"),
    (lambda: LI.relay_round(_S, [0, 0], [0, 0], math.inf, _P, _M), "t: got inf"),
    (lambda: LI.relay_round(_S, [0, 0, 0], [0, 0], 0.0, _P, _M), "x0: got (3,)"),
    (lambda: LI.relay_round(_S, [0, 0], [0, 0], 0.0, _P, [1, 2]), "leader_mask: got"),
    (lambda: LI.relay_round("state", [0, 0], [0, 0], 0.0, _P, _M), "state: got 'str'"),
    (
        lambda: LI.relay_round(
            LI.RelayState(_V, _V, np.array([5.0, -np.inf])), [0, 0], [0, 0], 1.0, _P, _M
        ),
        "t: got 1.0; expected at least the newest stamp held, 5.0",
    ),
    (lambda: LI.RelayState(_V, np.zeros((3, 2)), np.zeros(2)), "state.u0: got (3, 2)"),
    (lambda: LI.RelayState(_V, _V, np.zeros(3)), "state.stamp: got (3,)"),
    (lambda: LI.RelayState(_V, _V, np.array([math.nan, 0])), "state.stamp: got 'NaN or +inf'"),
    (lambda: LI.relay_estimate(_S, 0.0, max_age=-1.0), "max_age: got -1.0"),
    (lambda: LI.observer_analysis(0, _P, _M, 1.0), "n_followers: got 0"),
    (lambda: LI.observer_analysis(2, ([0], [0]), _M, 1.0), "pairs: got 'a self loop'"),
    (lambda: LI.relay_analysis(SWARM_C, 2, _P, _M, relay_period=0), "relay_period: got 0"),
    (lambda: LI.direct_lag(SWARM_C, 0.0, 1.0, 2, _P, _M), "k: got 0.0"),
    (lambda: LI.direct_lag(SWARM_C, 1.0, -1.0, 2, _P, _M), "speed: got -1.0"),
    (lambda: LI.direct_lag(SWARM_C, 1.0, 1.0, 3, _P, [1, 0, 0]), "leader_mask: got '1 followers"),
]


@pytest.mark.parametrize(("call", "message"), BAD)
def test_bad_input(call, message):
    with pytest.raises(ConsensusInputError) as info:
        call()
    assert message in str(info.value)
    assert "\n" not in str(info.value)
