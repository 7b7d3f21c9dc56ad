"""Closed-loop RHS: packed layout, agreement with the laws, switching graph, Verlet path."""

from __future__ import annotations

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
    pairwise_repulsion,
)
from leadfollow.consensus.neighbors import candidate_pairs, leader_links, radius_pairs
from leadfollow.consensus.params import ProtocolParams
from leadfollow.consensus.protocol import leader_law
from leadfollow.sim.dynamics import State, advance_waypoint, rhs
from leadfollow.sim.dynamics import make_params as scenario_params
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.integrator import rk4_step

BASE = dict(k=0.7, rho=4.0, d_b=2.0, d_c=1.5, mu_b=5.0, mu_c=4.0, gamma=0.3, leader_gain=1.2)


def make_params(d=2, m=3, num=(1.0,), den=(0.01, 0.2, 1.0), seed=0, **kw):
    rng = np.random.default_rng(seed)
    opts = {**BASE, **kw}
    if m:
        opts.setdefault("centers", rng.uniform(0, 10, (m, d)))
        opts.setdefault("radii", rng.uniform(0.2, 1.0, m))
    return ProtocolParams.from_transfer_function(list(num), list(den), **opts)


def reference_rhs(s: State, p: ProtocolParams, target: np.ndarray) -> tuple[np.ndarray, ...]:
    """The closed loop composed from the public laws (the spec of ``rhs``)."""
    x, x0, z = s.x, s.x0, s.z
    pairs = radius_pairs(x, p.rho) if len(x) > 1 else ([], [])
    e = consensus_error(x, x0, pairs, leader_links(x, x0, p.rho))
    c, r = (p.centers, p.radii) if len(p.centers) else (np.empty((0, s.dim)), [])
    ux = -p.k * controller_output(z, e, p.C, p.D)
    if len(x) > 1:
        ux = ux + pairwise_repulsion(x, pairs, p.mu_b, p.d_b)
    ux = ux + obstacle_repulsion(x, c, r, p.mu_c, p.d_c, p.measure)
    zd = controller_derivative(z, e, p.A, p.B)
    u0 = leader_law(x0, target, p)
    return u0, ux, zd


def test_state_layout_and_views():
    x = np.arange(6.0).reshape(3, 2)
    z = np.arange(12.0).reshape(3, 2, 2) + 100
    s = State.pack([7.0, 8.0], x, z)
    assert (s.n, s.dim, s.nc, s.size) == (3, 2, 2, 2 + 6 + 12)
    np.testing.assert_array_equal(s.x, x)
    np.testing.assert_array_equal(s.z, z)
    np.testing.assert_array_equal(s.flat[2:8], x.T.ravel())  # axis-major positions
    assert np.shares_memory(s.x, s.flat) and np.shares_memory(s.z, s.flat)
    assert s.xt.flags.c_contiguous and s.zt.flags.c_contiguous
    s.x[1, 0] = -1.0
    assert s.flat[2 + 1] == -1.0
    t = s.like(s.flat * 2)
    np.testing.assert_array_equal(t.z, 2 * s.z)
    c = s.copy()
    c.x[0, 0] = 99.0
    assert s.x[0, 0] != 99.0


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(1, 25),
    measure=st.sampled_from(["surface", "center"]),
    den=st.sampled_from([(1.0, 1.0), (0.01, 0.2, 1.0), (1.0,)]),
)
def test_rhs_equals_composed_laws(seed, d, n, measure, den):
    rng = np.random.default_rng(seed)
    p = make_params(d=d, den=den, seed=seed, measure=measure)
    x = rng.uniform(0, 10, (n, d))
    s = State.pack(rng.uniform(0, 10, d), x, rng.normal(size=(n, d, p.nc)))
    target = rng.uniform(0, 10, d)
    ds = rhs(0.0, s, p, target)
    u0, ux, zd = reference_rhs(s, p, target)
    np.testing.assert_allclose(ds.x0, u0, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(ds.x, ux, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(ds.z, zd, rtol=1e-12, atol=1e-9)
    # the Verlet path gives the same derivative, fresh or stale (stale -> tree fallback)
    cand = candidate_pairs(x, p.rho, 0.5)
    np.testing.assert_allclose(rhs(0.0, s, p, target, neighbors=cand).flat, ds.flat, atol=1e-9)
    old = candidate_pairs(x + 3.0, p.rho, 0.5)
    np.testing.assert_allclose(rhs(0.0, s, p, target, neighbors=old).flat, ds.flat, atol=1e-9)


def test_graph_is_recomputed_from_positions():
    p = make_params(m=0)
    x0 = np.array([-0.5, 0.0])  # only follower 0 is within rho = 4 of the leader
    near = State.pack(x0, [[1.0, 0.0], [4.0, 0.0]], nc=p.nc)  # 3 apart < rho: an edge
    far = State.pack(x0, [[1.0, 0.0], [6.0, 0.0]], nc=p.nc)  # now 5 apart: no edge
    e_near = rhs(0.0, near, p, x0).z  # dz/dt = B e at z = 0
    e_far = rhs(0.0, far, p, x0).z
    b = p.B[0, 0]
    np.testing.assert_allclose(e_near[:, 0, 0] / b, [(1.0 - 4.0) + 1.5, 4.0 - 1.0])
    np.testing.assert_allclose(e_far[:, 0, 0] / b, [1.5, 0.0])


def test_db_larger_than_rho_is_not_repelled_beyond_rho():
    p = make_params(m=0, d_b=6.0, rho=4.0)
    s = State.pack([50.0, 50.0], [[0.0, 0.0], [5.0, 0.0]], nc=p.nc)  # 5: within d_b, not rho
    assert np.all(rhs(0.0, s, p, [50.0, 50.0]).x == 0)


def test_single_follower_converges_to_static_leader():
    p = make_params(m=0, num=(1.0,), den=(1.0, 1.0), k=1.0)
    x0 = np.array([2.0, -1.0])
    s = State.pack(x0, [[3.0, 1.0]], nc=p.nc)

    def f(t, y):
        return rhs(t, y, p, x0)

    for _ in range(500):
        s = rk4_step(f, 0.0, s, 0.05)
    np.testing.assert_allclose(s.x[0], x0, atol=1e-4)
    np.testing.assert_allclose(s.x0, x0)


def test_three_dimensional_rhs():
    p = make_params(d=3, m=2)
    s = State.pack([5.0, 5.0, 5.0], np.random.default_rng(3).uniform(3, 7, (6, 3)), nc=p.nc)
    ds = rhs(0.0, s, p, [9.0, 9.0, 9.0])
    assert ds.x.shape == (6, 3) and ds.z.shape == (6, 3, 2) and np.all(np.isfinite(ds.flat))


WPS = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])


@pytest.mark.parametrize(
    ("x0", "index", "tol", "expected"),
    [
        ([3.0, 0.0], 0, 0.5, 0),
        ([0.1, 0.0], 0, 0.5, 1),
        ([0.5, 0.0], 0, 1.0, 2),
        ([5.0, 0.0], 2, 0.5, 2),
        ([1.0, 0.0], 1, 0.5, 2),
    ],
)
def test_advance_waypoint(x0, index, tol, expected):
    assert advance_waypoint(x0, WPS, index, tol) == expected


def _params(**kw):
    return lambda: make_params(m=0, **kw)


BAD = [
    (_params(k=0.0), ConsensusInputError, "k: got 0.0; expected a positive finite number"),
    (_params(rho=-1.0), ConsensusInputError, "rho: got -1.0"),
    (_params(gamma=1.0), ConsensusInputError, "gamma: got 1.0; expected a number in (0, 1)"),
    (_params(mu_b="x"), ConsensusInputError, "mu_b: got 'x'; expected a number"),
    (_params(mu_b=-1.0), ConsensusInputError, "mu_b: got -1.0; expected a finite number >= 0"),
    (_params(mu_c=np.inf), ConsensusInputError, "mu_c: got inf; expected a finite number >= 0"),
    (_params(d_b=0.0), ConsensusInputError, "d_b: got 0.0; expected a positive finite number"),
    (_params(measure="edge"), ConsensusInputError, "measure: got 'edge'"),
    (_params(centers=[[0, 0]], radii=[1, 2]), ConsensusInputError, "radii"),
    (_params(centers=[[0, 0, 0, 0]], radii=[1]), ConsensusInputError, "centers"),
    (_params(num=(1.0, 0.0, 0.0), den=(1.0, 1.0)), ConsensusInputError, "a proper transfer"),
    (_params(den=(0.0,)), ConsensusInputError, "controller.den"),
    (_params(offsets=[[0.0, np.nan]]), ConsensusInputError, "offsets: got (1, 2)"),
    (_params(walls=[[0.0, 0.0], [0.0, 1.0]]), ConsensusInputError, "lower < upper"),
    (_params(leader_repulsion="yes"), ConsensusInputError, "leader_repulsion: got 'yes'"),
    (
        lambda: ProtocolParams(np.eye(2), np.ones((3, 1)), np.ones((1, 2)), [[0.0]], **BASE),
        ConsensusInputError,
        "B: got (3, 1)",
    ),
    (lambda: State.pack([0.0], [[0.0]], nc=1), ScenarioError, "x0: got (1,)"),
    (lambda: State.pack([0.0, 0.0], [[0.0]], nc=1), ScenarioError, "x: got (1, 1)"),
    (lambda: State.pack([0.0, 0.0], [[0.0, 0.0]]), ScenarioError, "nc: got None"),
    (lambda: State(np.zeros(5), 1, 2, 1), ScenarioError, "state.flat: got 5"),
    (lambda: State(np.zeros(12)[::2], 1, 2, 1), ScenarioError, "contiguous"),
    (lambda: advance_waypoint([0, 0], np.zeros((0, 2)), 0, 1.0), ScenarioError, "waypoints"),
    (lambda: advance_waypoint([0, 0], WPS, 3, 1.0), ScenarioError, "index: got 3"),
    (lambda: advance_waypoint([0, 0], WPS, 0, 0.0), ScenarioError, "tol: got 0.0"),
    (
        lambda: rhs(0.0, State.pack([0.0] * 3, [[0.0] * 3], nc=2), make_params(d=2), [0.0] * 3),
        ScenarioError,
        "centers",
    ),
    (
        lambda: rhs(0.0, State.pack([0.0] * 2, [[0.0] * 2], nc=1), make_params(m=0), [0.0] * 2),
        ScenarioError,
        "state.nc: got 1",
    ),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call, error, message):
    with pytest.raises(error) as info:
        call()
    assert message in str(info.value)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("d", [2, 3])
def test_zero_repulsion_gains_switch_the_terms_off(backend, d):
    """mu_b = mu_c = 0 is accepted (finite, >= 0) and removes u_b and u_c on both backends:
    agents on top of each other and of an obstacle get the consensus term only."""
    rng = np.random.default_rng(d)
    p = make_params(d=d, m=2, mu_b=0.0, mu_c=0.0, leader_repulsion=True)
    x = rng.uniform(0, 10, (8, d))
    x[1] = x[0] + 1e-9  # inside the clamp of the agent repulsion
    x[2] = p.centers[0]  # at an obstacle's centre
    s = State.pack(x[3] + 1e-9, x, rng.normal(size=(8, d, p.nc)))
    ds = rhs(0.0, s, p, rng.uniform(0, 10, d), backend=backend)
    e = consensus_error(x, s.x0, radius_pairs(x, p.rho), leader_links(x, s.x0, p.rho))
    np.testing.assert_allclose(ds.x, -p.k * controller_output(s.z, e, p.C, p.D), atol=1e-12)
    assert np.all(np.isfinite(ds.flat))


def test_make_params_is_the_one_parameter_object():
    """The scenario's parameters are a ProtocolParams with python-control's realisation, and
    the compiled loop's constants are read off that same object by name."""
    from leadfollow.consensus.controller import Controller
    from leadfollow.consensus.kernels import rate_constants
    from leadfollow.sim.scenario import load_scenario

    sc = load_scenario("paper")
    p = scenario_params(sc)
    assert type(p) is ProtocolParams
    ctrl = Controller(sc.control.num, sc.control.den)
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(p, name), getattr(ctrl, name))
    c = rate_constants(p, sc.dim)
    assert (c.k, c.rho2, c.mu_b, c.leader_repulsion) == (p.k, p.rho**2, p.mu_b, True)
    np.testing.assert_array_equal(c.a_mat, p.A)
    assert c.dim_tag == (0,) * sc.dim and c.order_tag == (0,) * p.nc
