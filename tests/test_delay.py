"""Tests for ``leadfollow.consensus.delay``: the crossover polynomial against a dense frequency
sweep, the static-gain limit, the monotonicity claims and their counterexample, the guaranteed
bound and K_tau, the "neighbors" model against a time-domain simulation (the reference RK4
integrator of ``tests/_dde.py``, whose order is measured here), and the bad-input table."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _dde import consensus_rhs, is_unstable, simulate_dde
from _strategies import connected_pinned
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.delay import (
    critical_gain_for_delay,
    delay_margin,
    delay_margin_bound,
    graph_independent_margin,
    max_gain_for_delay,
    mode_delay_margin,
    neighbors_delay_independent,
    neighbors_modal_margin,
)
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import gain_margin
from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian
from leadfollow.consensus.sni import sni_test

PAPER = Controller([1.0], [0.0025, 0.1, 1.0])  # sim/scenarios/paper.toml
PATH4 = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
RING4 = adjacency_from_edges(5, [(0, i) for i in range(1, 5)] + [(1, 2), (2, 3), (3, 4), (4, 1)])
# SNI, C(0) = 1, GM = inf, zeros at -7.8 and -7.6 bring the phase back up: tau(K) rises on
# roughly 34 < K < 90 (found by a random search over SNI C of degree <= 3)
NON_MONOTONE = Controller([0.065, 1.0, 3.845], [1.0, 3.82, 3.845])


# -- strategies ----------------------------------------------------------------------------
@st.composite
def sni_controllers(draw: st.DrawFn) -> Controller:
    """Products of lags 1/(T s + 1), optionally a lightly damped pair and a zero (SNI-checked)."""
    den = np.array([1.0])
    for _ in range(draw(st.integers(1, 3))):
        T = draw(st.sampled_from([0.01, 0.02, 0.05, 0.1, 0.3, 1.0]))
        den = np.polymul(den, [T, 1.0])
    if draw(st.booleans()):
        zeta = draw(st.sampled_from([0.1, 0.3, 0.7]))
        wn = draw(st.sampled_from([2.0, 5.0, 20.0]))
        den = np.polymul(den, [1 / wn**2, 2 * zeta / wn, 1.0])
    num = np.array([1.0])
    if draw(st.booleans()) and len(den) > 2:
        num = np.array([draw(st.sampled_from([0.005, 0.02, 0.1])), 1.0])
    c = Controller(tuple(num.tolist()), tuple(den.tolist()))
    assume(sni_test(c).is_sni)
    return c


@st.composite
def lag_controllers(draw: st.DrawFn) -> Controller:
    """``prod 1/(T_i s + 1)``, one or two factors (three lag past -pi: not SNI)."""
    den = np.array([1.0])
    for _ in range(draw(st.integers(1, 2))):
        den = np.polymul(den, [draw(st.sampled_from([0.01, 0.03, 0.05, 0.2, 1.0])), 1.0])
    return Controller((1.0,), tuple(den.tolist()))


def _sweep_margin(c: Controller, K: float, n: int = 400_000) -> tuple[int, float]:
    """Crossovers and margin from a dense log sweep of ``|K C(jw)/(jw)| - 1``."""
    w = np.geomspace(1e-4, 1e5, n)
    L = K * np.asarray(c.evaluate(1j * w)) / (1j * w)
    g = np.abs(L) - 1
    idx = np.where(np.sign(g[:-1]) != np.sign(g[1:]))[0]
    taus = []
    for i in idx:
        wc = w[i] - g[i] * (w[i + 1] - w[i]) / (g[i + 1] - g[i])
        ph = np.angle(K * complex(c.evaluate(1j * wc)) / (1j * wc))
        taus.append(((ph + math.pi) % (2 * math.pi)) / wc)
    return len(idx), min(taus) if taus else math.inf


# -- the crossover polynomial -----------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(c=sni_controllers(), frac=st.sampled_from([0.05, 0.3, 0.7, 0.95]))
def test_crossovers_match_a_dense_sweep(c: Controller, frac: float) -> None:
    gm = gain_margin(c).gm
    # a gain margin of 1e19 (the phase reaches -180 degrees only in the limit) puts the
    # crossover near sqrt(K) ~ 1e10 rad/s, beyond the dense sweep's grid (a draw that found
    # it: num (0.005, 1), den (1e-4, 0.02, 1), frac 0.05); such gains are not a design
    K = frac * (gm if gm < 1e6 else 50.0)
    m = mode_delay_margin(c, K)
    n_sweep, tau_sweep = _sweep_margin(c, K)
    event(f"{len(m.crossovers)} crossover(s)")
    assert m.delay_free_stable
    assert len(m.crossovers) == n_sweep
    assert m.tau == pytest.approx(tau_sweep, rel=1e-4)
    for cr in m.crossovers:  # |L(jw_c)| = 1 to the refinement of the root
        assert abs(K * complex(c.evaluate(1j * cr.frequency))) / cr.frequency == pytest.approx(
            1.0, abs=1e-9
        )


def test_conditionally_stable_loop_has_three_crossovers_and_the_smallest_binds() -> None:
    c = Controller([0.1, 1], [1, 0.2, 1])  # resonant: a second crossover band near w = 1
    K = 0.999 * gain_margin(c).gm
    m = mode_delay_margin(c, K)
    assert len(m.crossovers) == 3
    assert m.tau == min(cr.delay for cr in m.crossovers)
    assert [cr.destabilising for cr in m.crossovers] == [True, False, True]
    assert m.tau == pytest.approx(_sweep_margin(c, K)[1], rel=1e-4)


def test_first_order_lag_by_hand() -> None:
    # 1/(s+1), K = 1: w^2 (1 + w^2) = 1, x = (sqrt 5 - 1)/2; tau = (pi/2 - atan w)/w
    w = math.sqrt((math.sqrt(5) - 1) / 2)
    m = mode_delay_margin(([1], [1, 1]), 1.0)
    assert m.frequency == pytest.approx(w, rel=1e-14)
    assert m.tau == pytest.approx((math.pi / 2 - math.atan(w)) / w, rel=1e-13)


def test_unstable_without_delay_has_zero_margin() -> None:
    m = mode_delay_margin(([1], [1, 2, 1]), 2.5)  # GM = 2
    assert (m.tau, m.delay_free_stable, m.frequency) == (0.0, False, None)


# -- the static limit ------------------------------------------------------------------------
@pytest.mark.parametrize("K", [0.1, 1.0, 7.3, 100.0])
def test_static_gain_is_olfati_saber_murray(K: float) -> None:
    assert mode_delay_margin(([1], [1]), K).tau == pytest.approx(math.pi / (2 * K), rel=1e-14)


@pytest.mark.parametrize("eps", [1e-3, 1e-4])
def test_fast_filter_approaches_pi_over_2_k_lambda_max(eps: float) -> None:
    c = Controller([1.0], [eps * eps, 2 * eps, 1.0])  # 1/(eps s + 1)^2
    H = grounded_laplacian(PATH4)
    r = delay_margin(c, 1.5, H)
    classical = math.pi / (2 * 1.5 * np.linalg.eigvalsh(H).max())
    assert r.tau == pytest.approx(classical, rel=0.01)
    assert r.tau < classical  # the filter only adds phase lag


# -- monotonicity ------------------------------------------------------------------------------
@settings(max_examples=12, deadline=None)
@given(c=lag_controllers())
def test_lag_margin_decreases_strictly_with_k_lambda(c: Controller) -> None:
    gm = gain_margin(c).gm
    Ks = np.geomspace(1e-3, 0.999, 15) * (gm if gm < math.inf else 100.0)
    taus = np.array([mode_delay_margin(c, K).tau for K in Ks])
    assert np.all(np.diff(taus) < 0)
    b = delay_margin_bound(c, 1.0, float(Ks[-3]))
    assert b.monotone
    assert b.tau_bound <= b.tau_at_bound <= b.tau_bound * (1 + 1e-6)


def test_non_monotone_sni_counterexample_and_the_bound() -> None:
    c = NON_MONOTONE
    assert sni_test(c).is_sni
    Ks = np.geomspace(5, 500, 60)
    taus = np.array([mode_delay_margin(c, K).tau for K in Ks])
    rises = np.diff(taus) > 0
    assert rises.any() and not rises.all()  # not monotone, yet it falls overall
    running_min = np.minimum.accumulate(taus)
    for K, lo in zip(Ks[::6], running_min[::6], strict=True):
        b = delay_margin_bound(c, 1.0, float(K))
        assert b.tau_bound <= lo * (1 + 1e-12)  # a lower bound on every tau(K' <= K)
        assert b.tau_bound >= lo * (1 - 2e-3)  # and tight (the grid misses the exact min)
        assert b.tau_bound <= b.tau_upper <= b.tau_at_bound
    at = delay_margin_bound(c, 1.0, 60.0)
    assert not at.monotone and at.tau_bound < at.tau_at_bound * (1 - 1e-3)


def test_non_monotone_graph_margin_uses_every_eigenvalue() -> None:
    lams = [38.0, 60.0]  # k = 1: the smaller eigenvalue's mode has the smaller margin
    r = delay_margin(NON_MONOTONE, 1.0, lams)
    t38, t60 = (mode_delay_margin(NON_MONOTONE, K).tau for K in lams)
    assert t38 < t60
    assert (r.tau, r.lambda_binding, r.monotone, r.exact) == (t38, 38.0, False, True)


def test_monotone_graph_margin_is_the_top_mode() -> None:
    H = grounded_laplacian(PATH4)
    lams = np.linalg.eigvalsh(H)
    r = delay_margin(PAPER, 1.5, H)
    assert r.tau == min(mode_delay_margin(PAPER, 1.5 * lam).tau for lam in lams)
    assert r.lambda_binding == pytest.approx(lams.max(), rel=1e-14)
    assert r.k_star == pytest.approx(40.0 / lams.max(), rel=1e-12)
    assert r.tau_at_k_star == 0.0
    assert mode_delay_margin(PAPER, 40.0 * (1 - 1e-9)).tau < 1e-6  # at k*: marginal already


@pytest.mark.parametrize("lam_max", [3.5, 7.0])
def test_half_k_star_margin_is_graph_independent(lam_max: float) -> None:
    gm = gain_margin(PAPER).gm
    r = delay_margin(PAPER, 0.5 * gm / lam_max, [0.3, lam_max])
    assert r.tau == pytest.approx(graph_independent_margin(PAPER, 0.5).tau_bound, rel=1e-6)
    assert r.tau == pytest.approx(r.tau_at_half_k_star, rel=1e-6)


@pytest.mark.parametrize(
    ("c", "tau"), [(PAPER, 0.063), (NON_MONOTONE, 0.063), (Controller([1], [1, 1]), 0.3)]
)
def test_critical_gain_is_the_first_loss_in_k(c: Controller, tau: float) -> None:
    K = critical_gain_for_delay(c, tau)
    below = np.linspace(0.01, 0.999, 15) * K
    assert all(mode_delay_margin(c, float(x)).tau > tau for x in below)
    above = mode_delay_margin(c, K * (1 + 1e-5)).tau
    bound_above = delay_margin_bound(c, 1.0, K * (1 + 1e-5)).tau_bound
    assert min(above, bound_above) <= tau
    lams = [0.5, 2.0]
    assert max_gain_for_delay(c, tau, lams) == pytest.approx(K / 2.0, rel=1e-14)


# -- the reference integrator ------------------------------------------------------------------
def _exact_two_pieces() -> float:
    """x' = -x(t) - x(t - 1), x = 1 for t <= 0: x(2) by the method of steps."""
    return 1 + (2 - 4 * math.e) * math.exp(-2)


@pytest.mark.parametrize(("interp", "order"), [("hermite", 4), ("linear", 2)])
def test_history_interpolation_order(interp: str, order: int) -> None:
    errs = [
        abs(
            simulate_dde(lambda z, zd: -z - zd, np.array([1.0]), 1.0, dt, 2.0, interp=interp).z[0]
            - _exact_two_pieces()
        )
        for dt in (1 / 8, 1 / 16, 1 / 32)
    ]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert rates == pytest.approx([order, order], abs=0.15)


def test_undelayed_integrator_matches_the_matrix_exponential() -> None:
    from leadfollow.consensus.closed_loop import closed_loop_matrix
    from scipy.linalg import expm

    z0 = np.zeros((4, 3))
    z0[:, 0] = [1.0, -0.5, 0.25, 2.0]
    run = simulate_dde(consensus_rhs(PAPER, 1.5, PATH4), z0, 0.0, 1e-3, 0.5)
    M = closed_loop_matrix(PAPER, grounded_laplacian(PATH4), 1.5)
    assert run.z.ravel() == pytest.approx(expm(0.5 * M) @ z0.ravel(), abs=1e-10)


# -- time domain ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("factor", "unstable"), [(0.95, False), (1.05, True)])
def test_all_model_margin_against_simulation(factor: float, unstable: bool) -> None:
    tau = delay_margin(PAPER, 1.5, grounded_laplacian(PATH4)).tau
    got, rate = is_unstable(PAPER, 1.5, PATH4, factor * tau, t_end=25.0, steps_per_tau=20)
    assert got is unstable, rate


def test_neighbors_ring_modal_formula() -> None:
    r = neighbors_modal_margin(PAPER, 5.0, RING4)
    assert (r.degree, r.pin, r.mus) == (2.0, 1.0, (-2.0, 0.0, 2.0))
    assert r.mu_binding == -2.0 and r.taus[1] == math.inf  # mu = 0: |p| > |q| = 0
    # by hand: mu = -2 is the loop s + k C (3 + 2 e^{-s tau}); |jw + 3 k C| = |2 k C| at w_c
    w = r.frequency
    cj = complex(PAPER.evaluate(1j * w))
    assert abs(1j * w + 15 * cj) == pytest.approx(abs(10 * cj), rel=1e-9)


@pytest.mark.parametrize(("factor", "unstable"), [(0.9, False), (1.1, True)])
def test_neighbors_ring_margin_against_simulation(factor: float, unstable: bool) -> None:
    tau = neighbors_modal_margin(PAPER, 5.0, RING4).tau
    got, rate = is_unstable(
        PAPER, 5.0, RING4, factor * tau, model="neighbors", t_end=12.0, steps_per_tau=20
    )
    assert got is unstable, rate


def test_neighbors_certificate_is_tight_on_the_pinned_ring() -> None:
    ks = np.linspace(0.5, 7.5, 29)
    cert = [neighbors_delay_independent(PAPER, float(k), RING4).certified for k in ks]
    modal = [neighbors_modal_margin(PAPER, float(k), RING4).tau == math.inf for k in ks]
    assert cert == modal
    assert any(cert) and not all(cert)


def test_neighbors_certificate_holds_in_simulation_on_a_non_regular_graph() -> None:
    r = neighbors_delay_independent(PAPER, 1.5, PATH4)  # only follower 1 is pinned
    assert r.certified and r.rho == pytest.approx(math.cos(math.pi / 8), rel=1e-9)
    for tau in (0.3, 2.0):  # beyond the "all" model's 0.217 s: still stable
        got, rate = is_unstable(
            PAPER, 1.5, PATH4, tau, model="neighbors", t_end=40.0, steps_per_tau=10
        )
        assert not got, (tau, rate)


def test_all_model_on_the_same_graph_is_not_delay_independent() -> None:
    got, _ = is_unstable(PAPER, 1.5, PATH4, 0.3, t_end=25.0, steps_per_tau=20)
    assert got  # the contrast with the neighbors model above


# -- bad input ---------------------------------------------------------------------------------
NOT_SNI = ([1, 1], [0.1, 1])  # Im C(jw) > 0
BAD = [
    (lambda: mode_delay_margin(PAPER, 0.0), "gain: got 0.0"),
    (lambda: mode_delay_margin(PAPER, -1.0), "gain: got -1.0"),
    (lambda: mode_delay_margin(PAPER, math.inf), "expected a positive finite gain"),
    (lambda: delay_margin(PAPER, 0, [1.0]), "k: got 0"),
    (lambda: delay_margin(PAPER, True, [1.0]), "k: got True"),
    (lambda: delay_margin(NOT_SNI, 1.0, [1.0]), "expected an SNI C(s) with C(0) > 0"),
    (lambda: delay_margin(([1], [1]), 1.0, [1.0]), "Im C(jw) = 0 for every w"),
    (lambda: delay_margin(PAPER, 1.0, [-1.0, 2.0]), "eigenvalues: got [-1.0, 2.0]"),
    (lambda: delay_margin(PAPER, 1.0, "abc"), "H: got 'abc'"),
    (lambda: delay_margin(PAPER, 1.0, [math.nan]), "H: got [nan]"),
    (lambda: delay_margin(PAPER, 1.0, [0.0, 0.0]), "lambda_max > 0"),
    (lambda: delay_margin(PAPER, 1.0, [[1.0, 2.0], [2.0, 1.0]]), "H"),
    (lambda: delay_margin_bound(PAPER, 1.0, 0.0), "lam_max_bound: got 0.0"),
    (lambda: delay_margin_bound(PAPER, 1.0, 2.0, rtol=0.0), "rtol: got 0.0"),
    (lambda: critical_gain_for_delay(PAPER, -0.1), "tau: got -0.1; expected a finite delay >= 0"),
    (lambda: critical_gain_for_delay(PAPER, math.inf), "tau: got inf"),
    (lambda: max_gain_for_delay(PAPER, "0.1", [1.0]), "tau: got '0.1'"),
    (lambda: graph_independent_margin(PAPER, 1.0), "fraction: got 1.0"),
    (lambda: graph_independent_margin(([1], [1, 1]), 0.5), "a finite gain margin"),
    (lambda: neighbors_modal_margin(PAPER, 1.0, PATH4), "a regular follower graph"),
    (lambda: neighbors_modal_margin(PAPER, 1.0, [[0, 1], [1, 0.5]]), "adjacency"),
    (lambda: neighbors_delay_independent(PAPER, -2.0, PATH4), "k: got -2.0"),
]


@pytest.mark.parametrize(("call", "message"), BAD)
def test_bad_input_is_one_clear_error(call, message: str) -> None:
    with pytest.raises(ConsensusInputError) as info:
        call()
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_unpinned_graph_has_no_margin() -> None:
    A = adjacency_from_edges(4, [(0, 1), (2, 3)])
    r = delay_margin(PAPER, 1.0, grounded_laplacian(A))
    assert r.tau == 0.0 and r.k_star == 0.0
    c = neighbors_delay_independent(PAPER, 1.0, A)
    assert not c.certified and "singular" in c.reason


@settings(max_examples=15, deadline=None)
@given(A=connected_pinned(5), c=sni_controllers(), frac=st.sampled_from([0.2, 0.6, 0.9]))
def test_bound_from_a_lambda_max_bound_is_below_the_graph_margin(A, c, frac) -> None:
    H = grounded_laplacian(A)
    lam_max = float(np.linalg.eigvalsh(H).max())
    gm = gain_margin(c).gm
    k = frac * (gm if gm < math.inf else 50.0) / lam_max
    exact = delay_margin(c, k, H)
    for inflate in (1.0, 1.3):
        b = delay_margin_bound(c, k, inflate * lam_max)
        event(f"monotone: {b.monotone}")
        assert b.tau_bound <= exact.tau * (1 + 1e-12)
    at = delay_margin_bound(c, k, lam_max)
    if at.monotone:  # then the bound is the graph's margin, up to rtol
        assert at.tau_bound >= exact.tau * (1 - 2e-6)


def test_large_sparse_graph_uses_the_extremes() -> None:
    from scipy import sparse

    n = 20 * 20
    idx = np.arange(n).reshape(20, 20) + 1
    edges = list(zip(idx[:-1].ravel(), idx[1:].ravel(), strict=True))
    edges += list(zip(idx[:, :-1].ravel(), idx[:, 1:].ravel(), strict=True))
    edges += [(0, int(b)) for b in idx[0]]
    i, j = np.array(edges).T
    A = sparse.coo_array((np.ones(len(edges)), (i, j)), shape=(n + 1, n + 1))
    A = sparse.csr_array(A + A.T)
    from leadfollow.consensus.graph import grounded_laplacian_sparse

    H = grounded_laplacian_sparse(A)
    r = delay_margin(PAPER, 1.5, H)
    dense = delay_margin(PAPER, 1.5, np.linalg.eigvalsh(H.toarray()))
    assert r.method == "extremes" and dense.method == "given"
    assert r.monotone and r.tau == pytest.approx(dense.tau, rel=1e-8)
