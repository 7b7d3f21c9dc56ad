"""Tests for leadfollow.consensus.switching: the common-Lyapunov certificate and the
counterexample."""

from __future__ import annotations

import doctest
import math

import leadfollow.consensus.switching as switching_mod
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import closed_loop_matrix, gain_margin, k_star
from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian, spectrum_bounds
from leadfollow.consensus.switching import (
    certify,
    max_certified_k,
    monodromy,
    periodic_growth,
    switched_error_norms,
    switching_counterexample,
)

C1 = Controller([1], [1, 1])  # 1/(s+1)
C2 = Controller([1], [1, 2, 1])  # 1/(s+1)^2
CP = Controller([1], [0.01, 0.2, 1])  # 1/(0.1 s + 1)^2, a candidate paper controller


def test_doctests() -> None:
    assert doctest.testmod(switching_mod).failed == 0


@st.composite
def connected_pinned(draw: st.DrawFn, n: int) -> np.ndarray:
    edges = {(draw(st.integers(0, i - 1)), i) for i in range(1, n + 1)}
    for i in range(n + 1):
        for j in range(i + 1, n + 1):
            if draw(st.booleans()):
                edges.add((i, j))
    return adjacency_from_edges(n + 1, sorted(edges))


def test_certificate_is_a_lyapunov_function_on_the_whole_interval() -> None:
    cert = certify(C2, 0.1, 4)
    assert cert.feasible and cert.margin > 0 and cert.max_eig < 0
    lo, hi = spectrum_bounds(4)
    assert (cert.lam_lo, cert.lam_hi) == (lo, hi)
    P = cert.P
    assert P is not None and np.allclose(P, P.T) and np.linalg.eigvalsh(P)[0] > 0
    assert np.trace(P) == pytest.approx(3.0, rel=1e-6)
    ag, bg, cg = C2.loop_state_space()
    for lam in np.linspace(lo, hi, 25):  # affine in lambda: the ends cover the interval
        acl = ag - 0.1 * lam * bg @ cg
        assert np.linalg.eigvalsh(acl.T @ P + P @ acl)[-1] < 0


@settings(max_examples=25, deadline=None)
@given(A=connected_pinned(4))
def test_certificate_decreases_v_for_every_connected_graph(A: np.ndarray) -> None:
    """V = sum z_i^T P z_i: (I (x) P) A_cl + A_cl^T (I (x) P) < 0 for any such graph."""
    cert = certify(C2, 0.1, 4)
    assert cert.P is not None
    acl = closed_loop_matrix(C2, grounded_laplacian(A), 0.1)
    big_p = np.kron(np.eye(4), cert.P)
    assert np.linalg.eigvalsh(acl.T @ big_p + big_p @ acl)[-1] < 0


def test_infeasible_beyond_all_graphs_bound() -> None:
    """k >= GM/(N+1) makes the complete graph unstable: no certificate can exist."""
    k_all = gain_margin(C2).gm / 5
    cert = certify(C2, k_all * 1.01, 4)
    assert not cert.feasible and cert.P is None and cert.margin <= 0


def test_max_certified_k_values() -> None:
    k2 = max_certified_k(C2, 4)
    assert k2 == pytest.approx(0.1249, abs=5e-4)
    assert certify(C2, k2, 4).feasible
    assert not certify(C2, k2 * 1.01, 4).feasible
    path = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
    assert k2 < 2 / 5 < k_star(C2, grounded_laplacian(path))  # certified < all graphs < path
    # 1/(0.1s+1)^2 = C2(0.1 s): time scaling multiplies every admissible k by 10
    kp = max_certified_k(CP, 4)
    assert kp == pytest.approx(10 * k2, rel=2e-3)
    assert kp == pytest.approx(1.249, abs=5e-3)
    assert kp < gain_margin(CP).gm / 5 == pytest.approx(4.0)


def test_counterexample_is_consistent_with_certificate() -> None:
    """1/(s+1), N = 3: every graph is stable for every k, the certificate stops near 0.41,
    and the counterexample's k = 20 is far outside it."""
    kc = max_certified_k(C1, 3)
    assert 0.3 < kc < 0.5
    assert not certify(C1, 20.0, 3).feasible
    ce = switching_counterexample()
    assert periodic_growth(C1, ce.adjacencies, kc, ce.dwell) < 1


def test_counterexample() -> None:
    ce = switching_counterexample()
    assert ce.controller == C1 and ce.k == 20.0 and ce.dwell == 0.5
    assert gain_margin(ce.controller).gm == math.inf  # each graph is stable for every k
    for A in ce.adjacencies:
        H = grounded_laplacian(A)
        assert np.linalg.eigvalsh(H)[0] > 0.1  # connected and pinned
        assert np.max(np.linalg.eigvals(closed_loop_matrix(C1, H, ce.k)).real) < 0
    assert ce.growth == pytest.approx(1.3055576, rel=1e-6)
    assert ce.growth == periodic_growth(C1, ce.adjacencies, ce.k, ce.dwell)
    e = switched_error_norms(C1, ce.adjacencies, ce.k, ce.dwell, 30)
    assert e.shape == (31,)
    ratio = e[-1] / e[-11]
    assert ratio == pytest.approx(ce.growth**10, rel=0.05)
    # each graph alone decays
    for A in ce.adjacencies:
        assert periodic_growth(C1, (A, A), ce.k, ce.dwell) < 1


def test_monodromy_order() -> None:
    ce = switching_counterexample()
    a, b = ce.adjacencies
    m_ab = monodromy(C1, (a, b), 20.0, 0.5)
    m_ba = monodromy(C1, (b, a), 20.0, 0.5)
    assert not np.allclose(m_ab, m_ba)
    # similar matrices: same spectral radius
    assert periodic_growth(C1, (a, b), 20.0, 0.5) == pytest.approx(
        periodic_growth(C1, (b, a), 20.0, 0.5), rel=1e-10
    )


def test_not_small_gain_stable_gives_zero() -> None:
    assert max_certified_k(([-2, -1], [1, 1]), 3) == 0.0


BAD = [
    (lambda: certify(C2, 0.0, 4), ConsensusInputError, "k: got 0.0; expected a positive"),
    (lambda: certify(C2, -0.1, 4), ConsensusInputError, "k: got -0.1"),
    (lambda: certify(C2, 0.1, 0), ConsensusInputError, "n_followers: got 0"),
    (lambda: certify(C2, 0.1, 4, lam_lo=2, lam_hi=1), ConsensusInputError, "lam_lo <= lam_hi"),
    (lambda: max_certified_k(C2, 4, tol=0), ConsensusInputError, "tol: got 0"),
    (lambda: monodromy(C1, ([[0, 1], [1, 0]],), 1.0, 0), ConsensusInputError, "dwell: got 0"),
    (lambda: monodromy(C1, ([[0, 1], [1, 0]],), 0, 1.0), ConsensusInputError, "k: got 0"),
    (
        lambda: switched_error_norms(C1, ([[0, 1], [1, 0]],), 1.0, 0.5, -1),
        ConsensusInputError,
        "periods: got -1",
    ),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call: object, error: type[Exception], message: str) -> None:
    with pytest.raises(error) as info:
        call()  # type: ignore[operator]
    assert message in str(info.value)
