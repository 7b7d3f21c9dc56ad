"""Control laws: dense Laplacian reference, antisymmetric repulsion, obstacle measures, C(s)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.laws import (
    consensus_error,
    controller_derivative,
    controller_output,
    obstacle_repulsion,
    pair_sum,
    pairwise_repulsion,
    repulsion_magnitude,
)
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from scipy import signal

dims = st.sampled_from([2, 3])
seeds = st.integers(0, 2**31)


def dense_grounded_laplacian(p: np.ndarray, x0: np.ndarray, rho: float) -> np.ndarray:
    n = len(p)
    a = (np.linalg.norm(p[:, None] - p[None], axis=-1) <= rho).astype(float)
    np.fill_diagonal(a, 0.0)
    lap = np.diag(a.sum(1)) - a
    return lap + np.diag((np.linalg.norm(p - x0, axis=1) <= rho).astype(float)), n


@settings(max_examples=40, deadline=None)
@given(seed=seeds, d=dims, n=st.integers(1, 30))
def test_consensus_error_equals_dense_laplacian(seed, d, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 10, (n, d))
    x0 = rng.uniform(0, 10, d)
    h, _ = dense_grounded_laplacian(p, x0, 4.0)
    e = consensus_error(p, x0, radius_pairs(p, 4.0), leader_links(p, x0, 4.0))
    np.testing.assert_allclose(e, h @ (p - x0), atol=1e-12)


def ref_pair_force(xi, xj, mu, db):
    v = xi - xj
    r = np.linalg.norm(v)
    return mu * (1 / r - 1 / db) * v / r**2 if r <= db else np.zeros_like(v)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, d=dims, n=st.integers(2, 25))
def test_pairwise_repulsion_reference_and_zero_net_force(seed, d, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 6, (n, d))
    pairs = radius_pairs(p, 3.0)
    f = pairwise_repulsion(p, pairs, mu_b=80.0, d_b=2.0)
    ref = np.zeros_like(p)
    for i, j in zip(*pairs, strict=True):  # reference loop over the few pairs
        fij = ref_pair_force(p[i], p[j], 80.0, 2.0)
        ref[i] += fij
        ref[j] -= fij
    np.testing.assert_allclose(f, ref, rtol=1e-10, atol=1e-9)
    scale = np.abs(f).sum() + 1.0
    assert np.all(np.abs(f.sum(axis=0)) <= 1e-12 * scale)  # antisymmetric: zero net force
    # the pairs within d_b alone give the same result
    np.testing.assert_allclose(pairwise_repulsion(p, radius_pairs(p, 2.0), 80.0, 2.0), f)


def test_pair_repulsion_direction_cutoff_and_continuity():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    f = pairwise_repulsion(x, ([0], [1]), 1.0, 2.0)
    assert np.dot(f[0], x[0] - x[1]) > 0 and np.dot(f[1], x[1] - x[0]) > 0
    far = np.array([[0.0, 0.0], [2.0 + 1e-9, 0.0]])
    assert np.all(pairwise_repulsion(far, ([0], [1]), 1.0, 2.0) == 0)
    at = np.array([[0.0, 0.0], [2.0, 0.0]])
    assert np.all(pairwise_repulsion(at, ([0], [1]), 1.0, 2.0) == 0)  # continuous at d_b
    assert repulsion_magnitude(np.array([2.0 - 1e-9]), 1.0, 2.0)[0] < 1e-8


def test_pair_repulsion_requires_both_conditions_when_db_exceeds_rho():
    # d_b = 5 > rho = 3: a pair at distance 4 is not a neighbour, hence not repelled
    x = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 1.0]])
    pairs = radius_pairs(x, 3.0)
    f = pairwise_repulsion(x, pairs, 1.0, 5.0)
    only_02 = pairwise_repulsion(x, ([0], [2]), 1.0, 5.0)
    np.testing.assert_allclose(f, only_02)
    assert np.all(f[1] == 0)


def test_coincident_agents_give_no_nan():
    x = np.zeros((2, 2))
    f = pairwise_repulsion(x, ([0], [1]), 1.0, 2.0)
    assert np.all(np.isfinite(f)) and np.all(f == 0)


def test_pair_sum_is_bincount_scatter():
    rng = np.random.default_rng(0)
    i = rng.integers(0, 10, 50)
    j = rng.integers(0, 10, 50)
    v = rng.normal(size=(50, 3))
    ref = np.zeros((10, 3))
    np.add.at(ref, i, v)
    np.subtract.at(ref, j, v)
    np.testing.assert_allclose(pair_sum(i, j, v, 10), ref, atol=1e-12)


def test_obstacle_surface_vs_center():
    c, r = np.array([[0.0, 0.0]]), np.array([3.0])
    x = np.array([[4.0, 0.0], [0.0, -4.5], [6.0, 0.0]])  # clearances 1, 1.5, 3
    s = obstacle_repulsion(x, c, r, 1.0, 2.0, "surface")
    np.testing.assert_allclose(s[0], [(1 / 1 - 1 / 2) / 1, 0.0])
    np.testing.assert_allclose(s[1], [0.0, -(1 / 1.5 - 1 / 2) / 1.5])
    assert np.all(s[2] == 0)  # beyond d_c
    # the paper's centre distance ignores the radius: r = 3 > d_c = 2 never repels outside
    assert np.all(obstacle_repulsion(x, c, r, 1.0, 2.0, "center") == 0)
    # centre formula where it is active: distance 1.5 from a small obstacle
    cc = obstacle_repulsion([[1.5, 0.0]], c, [0.1], 1.0, 2.0, "center")
    np.testing.assert_allclose(cc, [[(1 / 1.5 - 1 / 2) * 1.5 / 1.5**2, 0.0]])


@settings(max_examples=30, deadline=None)
@given(seed=seeds, d=dims)
def test_obstacle_zero_radius_measures_coincide_and_point_outward(seed, d):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 10, (30, d))
    c = rng.uniform(0, 10, (5, d))
    zero = np.zeros(5)
    s = obstacle_repulsion(x, c, zero, 3.0, 2.5, "surface")
    np.testing.assert_allclose(s, obstacle_repulsion(x, c, zero, 3.0, 2.5, "center"))
    # single obstacle: the force points away from its centre
    one = obstacle_repulsion(x, c[:1], [0.5], 3.0, 2.5)
    dots = np.einsum("ij,ij->i", one, x - c[0])
    assert np.all(dots >= 0)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, d=dims, measure=st.sampled_from(["surface", "center"]))
def test_obstacle_dense_and_tree_agree(seed, d, measure):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 20, (200, d))
    c = rng.uniform(0, 20, (60, d))
    r = rng.uniform(0, 1.5, 60)
    a = obstacle_repulsion(x, c, r, 2.0, 1.5, measure, method="dense")
    b = obstacle_repulsion(x, c, r, 2.0, 1.5, measure, method="tree")
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_inside_obstacle_is_finite_and_outward():
    c, r = np.array([[0.0, 0.0]]), np.array([3.0])
    x = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, -2.9]])
    f = obstacle_repulsion(x, c, r, 80.0, 2.0)
    assert np.all(np.isfinite(f))
    assert f[0, 0] > 1e6 and f[0, 1] == 0  # large push along +x
    assert f[1, 0] > 1e6  # at the centre: along axis 0
    assert f[2, 1] < -1e6
    assert np.all(np.isfinite(obstacle_repulsion(x, c, r, 80.0, 2.0, "center")))


def test_no_obstacles():
    assert obstacle_repulsion(np.ones((3, 2)), np.empty((0, 2)), [], 1.0, 1.0).shape == (3, 2)
    assert np.all(obstacle_repulsion(np.ones((3, 3)), [], [], 1.0, 1.0) == 0)


NUM_DEN = [([1.0], [1.0, 1.0]), ([1.0], [0.01, 0.2, 1.0]), ([2.0, 1.0], [1.0, 3.0, 2.0])]


@pytest.mark.parametrize(("num", "den"), NUM_DEN)
def test_controller_matches_control_ss_per_agent(num, den):
    a, b, c, dd = signal.tf2ss(num, den)
    sys = control.ss(a, b, c, dd)
    rng = np.random.default_rng(1)
    n, d, nc = 5, 3, a.shape[0]
    z = rng.normal(size=(n, d, nc))
    e = rng.normal(size=(n, d))
    zd = controller_derivative(z, e, a, b)
    y = controller_output(z, e, c, dd)
    for i in range(n):  # per-agent, per-axis reference with the control package's matrices
        for ax in range(d):
            ref_zd = sys.A @ z[i, ax] + sys.B[:, 0] * e[i, ax]
            ref_y = sys.C[0] @ z[i, ax] + sys.D[0, 0] * e[i, ax]
            np.testing.assert_allclose(zd[i, ax], ref_zd, atol=1e-12)
            np.testing.assert_allclose(y[i, ax], ref_y, atol=1e-12)


def test_controller_step_response_matches_control():
    num, den = [1.0], [0.01, 0.2, 1.0]
    a, b, c, dd = signal.tf2ss(num, den)
    dt, steps = 1e-3, 500
    z = np.zeros((1, 2, 2))
    e = np.ones((1, 2))
    for _ in range(steps):  # RK4 on the vectorised derivative, constant input
        k1 = controller_derivative(z, e, a, b)
        k2 = controller_derivative(z + dt / 2 * k1, e, a, b)
        k3 = controller_derivative(z + dt / 2 * k2, e, a, b)
        k4 = controller_derivative(z + dt * k3, e, a, b)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    _, yref = control.step_response(control.tf(num, den), T=np.linspace(0, dt * steps, 11))
    np.testing.assert_allclose(controller_output(z, e, c, dd)[0], [yref[-1]] * 2, rtol=1e-8)


def test_static_controller_nc_zero():
    z = np.zeros((4, 2, 0))
    e = np.ones((4, 2))
    assert controller_derivative(z, e, np.zeros((0, 0)), np.zeros((0, 1))).shape == (4, 2, 0)
    np.testing.assert_allclose(controller_output(z, e, np.zeros((1, 0)), [[2.0]]), 2 * e)


X2 = np.zeros((2, 2))
BAD = [
    (lambda: consensus_error(np.zeros(2), [0, 0], ([], []), []), ConsensusInputError, "x: got"),
    (lambda: consensus_error(X2, [0, 0, 0], ([0], [1]), [1, 1]), ConsensusInputError, "x0"),
    (lambda: consensus_error(X2, [0, 0], ([0], [2]), [1, 1]), ConsensusInputError, "[0, 2)"),
    (lambda: consensus_error(X2, [0, 0], ([0], [1]), [1]), ConsensusInputError, "leader_mask"),
    (lambda: pairwise_repulsion(X2, ([0], [1]), -1.0, 2.0), ConsensusInputError, "mu_b: got"),
    (lambda: pairwise_repulsion(X2, ([0], [1]), 1.0, 0.0), ConsensusInputError, "d_b: got 0.0"),
    (lambda: obstacle_repulsion(X2, [[0, 0, 0]], [1], 1, 1), ConsensusInputError, "centers"),
    (lambda: obstacle_repulsion(X2, [[0, 0]], [1, 2], 1, 1), ConsensusInputError, "radii"),
    (lambda: obstacle_repulsion(X2, [[0, 0]], [-1], 1, 1), ConsensusInputError, "non-negative"),
    (lambda: obstacle_repulsion(X2, [[0, 0]], [1], 1, 1, "edge"), ConsensusInputError, "measure"),
    (
        lambda: obstacle_repulsion(X2, [[0, 0]], [1], 1, 1, method="x"),
        ConsensusInputError,
        "method",
    ),
    (
        lambda: controller_derivative(np.zeros((2, 2, 1)), X2, [[1, 0]], [[1]]),
        ConsensusInputError,
        "controller",
    ),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call, error, message):
    with pytest.raises(error) as info:
        call()
    assert message in str(info.value)
