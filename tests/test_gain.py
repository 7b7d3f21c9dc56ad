"""Tests for leadfollow.consensus.gain: exact gain margins, k*, the network closed loop,
analyse()."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _strategies import connected_pinned
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import analyse, closed_loop_matrix, gain_margin, k_star
from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian
from scipy.optimize import linear_sum_assignment

PATH4 = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])  # leader-1-2-3-4
C2 = Controller([1], [1, 2, 1])  # 1/(s+1)^2


def _max_re(M: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(M).real))


# -- gain margins against hand Routh computations -------------------------------------
def test_path_of_four_with_double_lag() -> None:
    """1/(s+1)^2: s^3 + 2s^2 + s + K, stable iff K < 2; lambda_max = 2 + 2cos(2 pi/9)."""
    gm = gain_margin(C2)
    assert gm.gm == pytest.approx(2.0, rel=1e-14)
    assert gm.crossover_frequency == pytest.approx(1.0, rel=1e-14)
    r = analyse(C2, PATH4, 0.5, switching=False)
    assert r.lambda_max == pytest.approx(3.53209, abs=5e-6)
    assert r.k_star == pytest.approx(0.566237, abs=5e-7)
    assert r.k_star == pytest.approx(2 / (2 + 2 * math.cos(2 * math.pi / 9)), rel=1e-13)
    assert r.k_ok and r.closed_loop_stable and r.sni
    assert r.k_star_all_graphs == pytest.approx(2 / 5)
    assert not r.k_ok_all_graphs
    assert r.n_followers == 4 and r.unpinned == ()


def test_second_order_on_stars() -> None:
    """wn^2/(s^2 + 2 zeta wn s + wn^2): s^3 + 2 zeta wn s^2 + wn^2 s + K wn^2, K < 2 zeta wn.

    4/(s^2 + 2s + 4): wn = 2, zeta = 1/2, GM = 2. Leader as hub (pins everyone): H = I,
    k* = 2. Follower 1 as hub, pinned, with N - 1 leaves: H has eigenvalues 1 (N - 2 times)
    and the roots of l^2 - (N + 1) l + 1, so lambda_max = (N + 1 + sqrt((N + 1)^2 - 4))/2.
    """
    c = Controller([4], [1, 2, 4])
    assert gain_margin(c).gm == pytest.approx(2.0, rel=1e-14)
    assert gain_margin(c).crossover_frequency == pytest.approx(2.0, rel=1e-14)
    n = 4
    hub_leader = adjacency_from_edges(n + 1, [(0, i) for i in range(1, n + 1)])
    assert k_star(c, grounded_laplacian(hub_leader)) == pytest.approx(2.0, rel=1e-14)
    hub_follower = adjacency_from_edges(n + 1, [(0, 1)] + [(1, i) for i in range(2, n + 1)])
    lam = (n + 1 + math.sqrt((n + 1) ** 2 - 4)) / 2
    r = analyse(c, hub_follower, 0.4, switching=False)
    assert r.lambda_max == pytest.approx(lam, rel=1e-13)
    assert r.k_star == pytest.approx(2 / lam, rel=1e-13)  # 0.417424
    assert r.k_star == pytest.approx(0.417424, abs=1e-6)
    assert r.k_ok and not analyse(c, hub_follower, 0.42, switching=False).k_ok


def test_lightly_damped_with_zero() -> None:
    """(0.1s + 1)/(s^2 + 0.2s + 1): s^3 + 0.2 s^2 + (1 + 0.1K) s + K; 0.2(1 + 0.1K) > K."""
    gm = gain_margin(([0.1, 1], [1, 0.2, 1]))
    assert gm.gm == pytest.approx(10 / 49, rel=1e-13)
    # at K = 10/49 the axis roots are s^2 = -(1 + 0.1K): w^2 = 50/49
    assert gm.crossover_frequency == pytest.approx(math.sqrt(50 / 49), rel=1e-13)
    assert gm.gm_control == pytest.approx(gm.gm, rel=1e-9)


def test_infinite_k_star() -> None:
    c = Controller([1], [1, 1])
    gm = gain_margin(c)
    assert gm.gm == math.inf and gm.crossover_frequency is None
    assert gm.stable_intervals == ((0.0, math.inf),)
    r = analyse(c, PATH4, 1e6, switching=False)
    assert r.k_star == math.inf and r.k_star_all_graphs == math.inf
    assert r.k_ok and r.k_ok_all_graphs and r.closed_loop_stable
    assert "never loses stability" in r.reason
    assert _max_re(closed_loop_matrix(c, grounded_laplacian(PATH4), 1e4)) < 0
    d = r.to_dict()
    assert d["k_star"] is None and d["k_star_all_graphs"] is None
    json.dumps(d)


def test_disconnected_follower_named() -> None:
    A = adjacency_from_edges(6, [(0, 1), (1, 2), (3, 4)])  # 3-4 and 5 cannot hear the leader
    r = analyse(C2, A, 0.1, switching=False)
    assert r.unpinned == (3, 4, 5)
    assert r.k_star == 0.0 and not r.k_ok and not r.closed_loop_stable
    assert "consensus impossible for every k" in r.reason
    assert "followers 3, 4, 5 have no path to the leader" in r.reason
    one = analyse(C2, adjacency_from_edges(3, [(0, 1)]), 0.1, switching=False)
    assert "follower 2 has no path" in one.reason
    # a pole stays at s = 0 for every k
    eig = np.linalg.eigvals(closed_loop_matrix(C2, grounded_laplacian(A), 0.1))
    assert np.min(np.abs(eig)) < 1e-12
    assert k_star(C2, grounded_laplacian(A)) == 0.0


@settings(max_examples=40, deadline=None)
@given(
    a=st.integers(1, 20).map(lambda v: v / 4),
    b=st.integers(1, 20).map(lambda v: v / 4),
)
def test_two_real_poles(a: float, b: float) -> None:
    """1/((s + a)(s + b)): s^3 + (a + b) s^2 + ab s + K, GM = ab(a + b)."""
    gm = gain_margin(([1], [1, a + b, a * b]))
    assert gm.gm == pytest.approx(a * b * (a + b), rel=1e-12)
    assert gm.gm_control == pytest.approx(gm.gm, rel=1e-8)


@settings(max_examples=40, deadline=None)
@given(zeta=st.integers(1, 30).map(lambda v: v / 16), wn=st.integers(1, 40).map(lambda v: v / 8))
def test_second_order_formula(zeta: float, wn: float) -> None:
    gm = gain_margin(([wn * wn], [1, 2 * zeta * wn, wn * wn]))
    assert gm.gm == pytest.approx(2 * zeta * wn, rel=1e-12)
    assert gm.crossover_frequency == pytest.approx(wn, rel=1e-12)


CONTROLLERS = [
    Controller([1], [1, 2, 1]),
    Controller([4], [1, 2, 4]),
    Controller([0.1, 1], [1, 0.2, 1]),
    Controller([1], [0.01, 0.2, 1]),
    Controller([1], [1, 6, 11, 6]),
    Controller([1, 3], [1, 3, 3, 1]),  # (s + 3)/(s + 1)^3
]


@settings(max_examples=50, deadline=None)
@given(A=connected_pinned(), idx=st.integers(0, len(CONTROLLERS) - 1))
def test_k_star_is_the_network_stability_boundary(A: np.ndarray, idx: int) -> None:
    """All closed-loop eigenvalues have Re < 0 at 0.999 k* and not at 1.001 k*."""
    c = CONTROLLERS[idx]
    H = grounded_laplacian(A)
    ks = k_star(c, H)
    assert 0 < ks < math.inf
    assert _max_re(closed_loop_matrix(c, H, 0.999 * ks)) < 0
    assert _max_re(closed_loop_matrix(c, H, 1.001 * ks)) > 0
    gm = gain_margin(c)
    assert gm.gm_control == pytest.approx(gm.gm, rel=1e-8)


@settings(max_examples=30, deadline=None)
@given(A=connected_pinned(4), idx=st.integers(0, len(CONTROLLERS) - 1), k=st.floats(0.01, 3))
def test_closed_loop_eigenvalues_are_the_loop_roots(A: np.ndarray, idx: int, k: float) -> None:
    """eig(I (x) A_g - k H (x) B_g C_g) = roots of s d(s) + k lambda_m n(s) over lambda_m."""
    c = CONTROLLERS[idx]
    H = grounded_laplacian(A)
    eig = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(c, H, k)))
    roots = []
    for lam in np.linalg.eigvalsh(H):
        poly = np.polyadd(np.polymul([1, 0], c.den), k * lam * np.asarray(c.num))
        roots.extend(np.roots(poly))
    roots_arr = np.array(roots)
    assert eig.shape == roots_arr.shape
    rows, cols = linear_sum_assignment(np.abs(eig[:, None] - roots_arr[None, :]))
    assert np.max(np.abs(eig[rows] - roots_arr[cols])) < 1e-6


def test_paper_sign_is_unstable_for_every_k() -> None:
    """With the printed '+' the loop is s d(s) - k lambda n(s): a positive real root."""
    H = grounded_laplacian(PATH4)
    for c in CONTROLLERS[:4]:
        ag, bg, cg = c.loop_state_space()
        for k in (1e-4, 0.1, 10.0):
            plus = np.kron(np.eye(4), ag) + k * np.kron(H, bg @ cg)
            assert _max_re(plus) > 0


def test_conditionally_stable_sni_controller() -> None:
    """C = (s+1)^2/((s+0.1)^2 (s+2)) is SNI, but the loop is stable for K in (0, K1) and
    K > K2, with K1, K2 the roots of 0.4 K^2 - 3.072 K + 0.01764 (Routh): "stable iff
    0 < k < k*" fails for it; large k stabilises the network again."""
    c = Controller([1, 2, 1], [1, 2.2, 0.41, 0.02])
    disc = math.sqrt(3.072**2 - 4 * 0.4 * 0.01764)
    k1, k2 = (3.072 - disc) / 0.8, (3.072 + disc) / 0.8
    gm = gain_margin(c)
    (a0, a1), (b0, b1) = gm.stable_intervals
    assert (a0, b1) == (0.0, math.inf)
    assert a1 == pytest.approx(k1, rel=1e-9) and b0 == pytest.approx(k2, rel=1e-9)
    assert gm.gm == pytest.approx(k1, rel=1e-9)
    hub = adjacency_from_edges(4, [(0, 1), (0, 2), (0, 3)])  # H = I
    high = analyse(c, hub, 2 * k2, switching=False)
    assert high.sni and not high.k_ok and high.closed_loop_stable
    assert "conditionally stable" in high.reason
    assert _max_re(closed_loop_matrix(c, grounded_laplacian(hub), 2 * k2)) < 0
    mid = analyse(c, hub, (k1 + k2) / 2, switching=False)
    assert not mid.closed_loop_stable
    assert _max_re(closed_loop_matrix(c, grounded_laplacian(hub), (k1 + k2) / 2)) > 0


def test_not_small_gain_stable() -> None:
    # C(0) < 0: the root leaving s = 0 goes right
    r = analyse(([-2, -1], [1, 1]), PATH4, 0.1, switching=False)
    assert r.k_star == 0.0 and r.gain_margin == 0.0 and not r.k_ok
    assert "not stable for small gains" in r.reason and "C(0) = -1 <= 0" in r.reason
    # (s+1)^2/s^2: s^3 + K s^2 + 2K s + K, stable iff K > 1/2 (unstable small gains)
    gm = gain_margin(([1, 2, 1], [1, 0, 0]))
    assert not gm.small_gain_stable and gm.gm == 0.0
    ((lo, hi),) = gm.stable_intervals
    assert lo == pytest.approx(0.5, rel=1e-12) and hi == math.inf
    # PI controller (s+1)/s is not SNI (pole at 0) yet stable for every K: s^2 + K s + K
    assert gain_margin(([1, 1], [1, 0])).stable_intervals == ((0.0, math.inf),)


def test_grounded_input_and_weights() -> None:
    H = grounded_laplacian(PATH4)
    a = analyse(C2, PATH4, 0.3, switching=False)
    b = analyse(C2, H, 0.3, grounded=True, switching=False)
    assert a == b
    w = adjacency_from_edges(3, [(0, 1), (1, 2)], weights=[2.0, 0.5])
    r = analyse(C2, w, 0.1, switching=False)
    assert r.k_star_all_graphs == pytest.approx(2.0 / (3 * 2.0))


def test_analyse_with_switching_and_to_dict() -> None:
    r = analyse(C2, PATH4, 0.1)
    assert r.k_certified_switching == pytest.approx(0.1249, abs=1e-3)
    assert r.k_ok_switching is True
    r2 = analyse(C2, PATH4, 0.2)
    assert r2.k_ok and r2.k_ok_switching is False
    d = r2.to_dict()
    assert set(d) == {
        "sni",
        "sni_reason",
        "lambda_max",
        "gain_margin",
        "crossover_frequency",
        "k_star",
        "k_star_all_graphs",
        "k_certified_switching",
        "k",
        "k_ok",
        "k_ok_all_graphs",
        "k_ok_switching",
        "unpinned",
        "n_followers",
        "closed_loop_stable",
        "reason",
        "lambda_min",
        "lambda_method",
        "lambda_gershgorin",
        "lambda_residual",
        "lambda_min_exact",
        "switching_search",
        "switching_solves",
    }
    assert json.loads(json.dumps(d)) == d
    assert d["unpinned"] == []


BAD = [
    (lambda: analyse(C2, PATH4, 0.0), ConsensusInputError, "k: got 0.0; expected a positive"),
    (lambda: analyse(C2, PATH4, -1), ConsensusInputError, "k: got -1; expected a positive"),
    (lambda: analyse(C2, PATH4, math.nan), ConsensusInputError, "k: got nan"),
    (lambda: analyse(C2, PATH4, math.inf), ConsensusInputError, "k: got inf"),
    (lambda: analyse(C2, PATH4, "1"), ConsensusInputError, "k: got '1'"),
    (lambda: analyse(C2, PATH4, True), ConsensusInputError, "k: got True"),
    (lambda: closed_loop_matrix(C2, [[1.0]], 0), ConsensusInputError, "k: got 0"),
    (lambda: analyse("1/(s+1)", PATH4, 1), ConsensusInputError, "controller: got '1/(s+1)'"),
    (lambda: analyse(([1], [0, 1]), PATH4, 1), ConsensusInputError, "controller.den"),
    (lambda: analyse(([1, 0, 0], [1, 1]), PATH4, 1), ConsensusInputError, "proper"),
    (lambda: analyse(C2, [[0, 1], [0, 0]], 1), ConsensusInputError, "symmetric"),
    (lambda: analyse(C2, [[0]], 1), ConsensusInputError, "at least one follower"),
    (lambda: k_star(C2, [[1, 1], [1, 1]]), ConsensusInputError, "a grounded Laplacian"),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call: object, error: type[Exception], message: str) -> None:
    with pytest.raises(error) as info:
        call()  # type: ignore[operator]
    assert message in str(info.value)
