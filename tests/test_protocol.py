"""The closed loop (consensus.protocol): backends agree, composition of the laws, leader law,
symmetries (antisymmetric repulsion, permutation, translation, rotation), 2-D and 3-D."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import event, example, given, settings
from hypothesis import strategies as st
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.laws import obstacle_repulsion, pairwise_repulsion
from leadfollow.consensus.neighbors import candidate_pairs, radius_pairs
from leadfollow.consensus.numerics import TREE_OBSTACLES
from leadfollow.consensus.params import LEADER_INFO, MODELS, SAFETY
from leadfollow.consensus.protocol import (
    ClosedLoopRate,
    DelayedInput,
    FilterHold,
    ProtocolParams,
    RelayInput,
    closed_loop,
    consensus_input,
    follower_law,
    leader_law,
)
from leadfollow.consensus.unicycle import unicycle_rate
from leadfollow.sim.dynamics import Params

# one worker compiles (or loads) the kernels for these tests and test_kernels.py
pytestmark = pytest.mark.xdist_group("numba")

GAINS = dict(k=0.7, rho=4.0, d_b=2.0, d_c=1.5, mu_b=5.0, mu_c=4.0, gamma=0.3, leader_gain=1.2)
CONTROLLERS = [((1.0,), (1.0, 1.0)), ((1.0,), (0.01, 0.2, 1.0)), ((2.0,), (1.0,))]  # nc 1, 2, 0


def make(d: int, m: int, ctrl: int, measure: str, rng: np.random.Generator, **kw) -> ProtocolParams:
    opts = {**GAINS, "measure": measure, **kw}
    if m:
        opts.update(centers=rng.uniform(0, 10, (m, d)), radii=rng.uniform(0.2, 1.0, m))
    return ProtocolParams.from_controller(Controller(*CONTROLLERS[ctrl]), **opts)


def scene(d: int, n: int, p: ProtocolParams, rng: np.random.Generator):
    x = rng.uniform(0, 10, (n, d))
    if n >= 3:
        x[1] = x[0] + 1e-4  # nearly coincident followers: clamped repulsion
    if len(p.centers) and n >= 3:
        x[2] = p.centers[0]  # at an obstacle's centre
    x0 = rng.uniform(0, 10, d)
    z = rng.normal(size=(n, d, p.nc))
    return x0, x, z, rng.uniform(0, 10, d)


def close(got: np.ndarray, ref: np.ndarray, rel: float = 1e-12) -> None:
    """Equal to ``rel`` relative to the largest magnitude (sums of large repulsions cancel)."""
    scale = max(1.0, float(np.max(np.abs(ref), initial=0.0)))
    np.testing.assert_allclose(got, ref, rtol=rel, atol=rel * scale)


def rotation(d: int, rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(d, d)))
    return q * np.sign(np.diag(r))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(0, 50),
    m=st.sampled_from([0, 3, TREE_OBSTACLES + 4]),
    ctrl=st.sampled_from([0, 1, 2]),
    measure=st.sampled_from(["surface", "center"]),
)
def test_numpy_and_numba_backends_agree(seed, d, n, m, ctrl, measure):
    rng = np.random.default_rng(seed)
    p = make(d, m, ctrl, measure, rng)
    x0, x, z, target = scene(d, n, p, rng)
    ref = closed_loop(x, x0, z, target, p, backend="numpy")
    cand = candidate_pairs(x, p.rho, 0.5) if n else None
    for nb in (None, cand):
        got = closed_loop(x, x0, z, target, p, neighbors=nb, backend="numba")
        close(got.leader_velocity, ref.leader_velocity)
        close(got.velocity, ref.velocity)
        close(got.controller_rate, ref.controller_rate)
    pairs = radius_pairs(x, p.rho + 1.0) if n else ([], [])  # a superset: filtered by rho
    fn = follower_law(x, x0, z, pairs, p, backend="numpy")
    fc = follower_law(x, x0, z, pairs, p, backend="numba")
    close(fn.velocity, ref.velocity)
    close(fc.velocity, fn.velocity)
    close(fc.controller_rate, fn.controller_rate)
    close(leader_law(x0, target, p, backend="numba"), leader_law(x0, target, p, backend="numpy"))
    again = closed_loop(x.copy(), x0, z.copy(), target, p, backend="numba")
    assert np.array_equal(
        again.velocity, closed_loop(x, x0, z, target, p, backend="numba").velocity
    )


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(2, 30),
    ctrl=st.sampled_from([0, 1, 2]),
)
def test_follower_law_is_the_sum_of_the_three_terms(seed, d, n, ctrl):
    """Eq. (11) = eq. (4) + eqs. (7, 9) + eqs. (8, 10), each from its own function."""
    rng = np.random.default_rng(seed)
    p = make(d, 4, ctrl, "surface", rng)
    x0, x, z, target = scene(d, n, p, rng)
    pairs = radius_pairs(x, p.rho)
    ua = consensus_input(x, x0, z, pairs, p)
    ub = pairwise_repulsion(x, pairs, p.mu_b, p.d_b)
    uc = obstacle_repulsion(x, p.centers, p.radii, p.mu_c, p.d_c, p.measure)
    law = follower_law(x, x0, z, pairs, p, backend="numpy")
    close(law.velocity, ua.u_a + ub + uc)
    np.testing.assert_array_equal(law.controller_rate, ua.controller_rate)
    loop = closed_loop(x, x0, z, target, p, backend="numpy")
    close(loop.velocity, law.velocity)
    np.testing.assert_array_equal(loop.leader_velocity, leader_law(x0, target, p))


def test_consensus_input_through_the_controller_state():
    """u_a = -k (C z + D e), dz/dt = A z + B e, with e the grounded-Laplacian error."""
    rng = np.random.default_rng(2)
    p = make(3, 0, 1, "surface", rng)
    x = rng.uniform(0, 4, (6, 3))
    x0 = np.full(3, 2.0)
    z = rng.normal(size=(6, 3, p.nc))
    pairs = radius_pairs(x, p.rho)
    r = consensus_input(x, x0, z, pairs, p)
    adj = np.zeros((6, 6))
    adj[pairs.i, pairs.j] = adj[pairs.j, pairs.i] = 1.0
    lead = np.linalg.norm(x - x0, axis=1) <= p.rho
    h = np.diag(adj.sum(1) + lead) - adj
    np.testing.assert_allclose(r.error, h @ (x - x0), atol=1e-12)
    y = np.einsum("r,ndr->nd", p.C[0], z) + p.D[0, 0] * r.error
    np.testing.assert_allclose(r.u_a, -p.k * y, atol=1e-12)
    dz = np.einsum("qr,ndr->ndq", p.A, z) + r.error[:, :, None] * p.B[:, 0]
    np.testing.assert_allclose(r.controller_rate, dz, atol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("d", [2, 3])
def test_repulsion_is_antisymmetric_and_the_free_group_conserves_momentum(backend, d):
    """Without leader links and obstacles, u_a and u_b sum to zero over the pairs."""
    rng = np.random.default_rng(d)
    p = make(d, 0, 2, "surface", rng)  # static C(s) = 2
    x = rng.uniform(0, 6, (25, d))
    x[3] = x[4] + 0.3  # inside d_b: strong repulsion
    far = np.full(d, 1e3)  # the leader sees nobody
    z = np.zeros((25, d, 0))
    u = closed_loop(x, far, z, far, p, backend=backend).velocity
    close(u.sum(axis=0), np.zeros(d), rel=1e-12 * np.abs(u).max())
    two = closed_loop(x[3:5], far, z[:2], far, p, backend=backend).velocity
    close(two[0], -two[1])
    assert np.dot(two[0], x[3] - x[4]) > 0  # pushed apart along the line between them


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("d", [2, 3])
def test_permutation_translation_and_rotation_equivariance(backend, d):
    rng = np.random.default_rng(10 + d)
    p = make(d, 3, 1, "surface", rng)
    x0, x, z, target = scene(d, 20, p, rng)
    x[2] += 0.05  # not at the centre, where the push is along axis 0 (not rotation-invariant)
    ref = closed_loop(x, x0, z, target, p, backend=backend)
    perm = rng.permutation(20)
    got = closed_loop(x[perm], x0, z[perm], target, p, backend=backend)
    close(got.velocity, ref.velocity[perm])
    close(got.controller_rate, ref.controller_rate[perm])
    shift = rng.uniform(-5, 5, d)
    rot = rotation(d, rng)
    moved = ProtocolParams.from_controller(
        Controller(*CONTROLLERS[1]),
        **GAINS,
        centers=p.centers @ rot.T + shift,
        radii=p.radii,
    )
    zr = np.einsum("ab,nbr->nar", rot, z)  # the controller states rotate with their axes
    got = closed_loop(
        x @ rot.T + shift, rot @ x0 + shift, zr, rot @ target + shift, moved, backend=backend
    )
    close(got.velocity, ref.velocity @ rot.T, rel=1e-9)
    close(got.leader_velocity, rot @ ref.leader_velocity, rel=1e-9)
    close(got.controller_rate, np.einsum("ab,nbr->nar", rot, ref.controller_rate), rel=1e-9)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_leader_law(backend):
    rng = np.random.default_rng(0)
    free = make(2, 0, 0, "surface", rng, gamma=0.2, leader_gain=1.5)
    u = leader_law([0.0, 0.0], [10.0, 5.0], free, backend=backend)
    np.testing.assert_allclose(u, 0.2 * 1.5 * np.array([10.0, 5.0]))
    c, r = np.array([[0.0, -4.0]]), np.array([3.0])
    p = make(2, 0, 0, "surface", rng, gamma=0.2, leader_gain=1.0, mu_c=80.0, d_c=2.0, centers=c,
             radii=r)  # fmt: skip
    u2 = leader_law([0.0, 0.0], [10.0, 0.0], p, backend=backend)
    uc = obstacle_repulsion([[0.0, 0.0]], c, r, 80.0, 2.0)[0]
    close(u2, 0.2 * (np.array([10.0, 0.0]) + uc))
    assert u2[1] > 0  # pushed away from the obstacle below
    p3 = make(3, 0, 0, "surface", rng, gamma=0.5, leader_gain=1.0)
    close(leader_law([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], p3, backend=backend), [0.0, 0.0, 0.5])


def test_the_leader_ignores_the_followers_and_scales_with_gamma():
    """No C(s), no u_b: the leader's velocity depends on x0, the target and the obstacles only."""
    rng = np.random.default_rng(5)
    p = make(2, 3, 1, "surface", rng)
    x0, x, z, target = scene(2, 12, p, rng)
    a = closed_loop(x, x0, z, target, p).leader_velocity
    b = closed_loop(x + 0.5, x0, -z, target, p).leader_velocity
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, leader_law(x0, target, p))
    half = make(2, 0, 1, "surface", rng, gamma=GAINS["gamma"] / 2)
    full = make(2, 0, 1, "surface", rng)
    close(leader_law(x0, target, half), leader_law(x0, target, full) / 2)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_out_is_filled_in_place(backend):
    rng = np.random.default_rng(1)
    p = make(3, 2, 1, "surface", rng)
    x0, x, z, target = scene(3, 9, p, rng)
    ref = closed_loop(x, x0, z, target, p, backend=backend)
    blocks = (np.empty(3), np.empty((3, 9)), np.empty((p.nc, 3, 9)))
    for out in (
        ClosedLoopRate(blocks[0], blocks[1].T, blocks[2].T),  # axis-major, as sim's State
        ClosedLoopRate(np.empty(3), np.empty((9, 3)), np.empty((9, 3, p.nc))),  # row-major
    ):
        got = closed_loop(x, x0, z, target, p, backend=backend, out=out)
        assert got is out
        np.testing.assert_array_equal(out.velocity, ref.velocity)
        np.testing.assert_array_equal(out.controller_rate, ref.controller_rate)
        np.testing.assert_array_equal(out.leader_velocity, ref.leader_velocity)


def test_inputs_are_not_modified_and_non_finite_positions_give_nan_on_numba():
    rng = np.random.default_rng(8)
    p = make(2, 3, 1, "surface", rng)
    x0, x, z, target = scene(2, 10, p, rng)
    saved = [a.copy() for a in (x0, x, z, target)]
    closed_loop(x, x0, z, target, p, backend="numpy")
    closed_loop(x, x0, z, target, p, backend="numba")
    for a, b in zip(saved, (x0, x, z, target), strict=True):
        np.testing.assert_array_equal(a, b)
    x[4, 1] = np.nan
    r = closed_loop(x, x0, z, target, p, backend="numba")
    assert np.isnan(r.velocity).all() and np.isnan(r.leader_velocity).all()


def test_one_realisation_of_c():
    """``from_transfer_function`` is python-control's realisation (the one the runs use), and
    the sim package's ``Params`` is this class, not a copy."""
    num, den = [1.0], [0.01, 0.2, 1.0]
    a = ProtocolParams.from_transfer_function(num, den, **GAINS)
    b = ProtocolParams.from_controller(Controller(num, den), **GAINS)
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert Params is ProtocolParams


RNG = np.random.default_rng(0)
P2 = make(2, 2, 1, "surface", RNG)
X = np.zeros((3, 2))
Z = np.zeros((3, 2, 2))
HELD = make(2, 0, 1, "surface", RNG, safety="cbf", cbf_update="step")
OK = dict(GAINS, A=[[-1.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]])
BAD = [
    (lambda: closed_loop(X, [0.0, 0.0], np.zeros((3, 2, 1)), [1, 1], P2), "z: got (3, 2, 1)"),
    (lambda: closed_loop(X, [0.0], Z, [1, 1], P2), "x0: got (1,)"),
    (lambda: closed_loop(X, [0.0, 0.0], Z, [1, 1, 1], P2), "target: got (3,)"),
    (lambda: closed_loop(np.zeros(3), [0.0, 0.0], Z, [1, 1], P2), "x: got (3,)"),
    (
        lambda: closed_loop(np.zeros((3, 3)), np.zeros(3), np.zeros((3, 3, 2)), np.zeros(3), P2),
        "3-D",
    ),
    (lambda: closed_loop(X, [0.0, 0.0], Z, [1, 1], P2, backend="gpu"), "backend: got 'gpu'"),
    (
        lambda: closed_loop(
            X, [0.0, 0.0], Z, [1, 1], P2, out=ClosedLoopRate(np.empty(2), X, np.empty((3, 2, 1)))
        ),
        "out: got",
    ),
    (lambda: follower_law(X, [0.0, 0.0], Z, ([0], [3]), P2), "[0, 3)"),
    (lambda: follower_law(X, [0.0, 0.0], Z, ([0, 1], [2]), P2), "aligned"),
    (lambda: leader_law([0.0], [1.0], P2), "x0: got (1,)"),
    (lambda: leader_law([0.0, 0.0], [1.0], P2), "target: got (1,)"),
    (lambda: leader_law([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], P2), "centers"),
    (lambda: ProtocolParams(**{**OK, "gamma": 1.5}), "gamma: got 1.5; expected a number in (0, 1)"),
    (lambda: ProtocolParams(**{**OK, "k": -1.0}), "k: got -1.0; expected a positive finite"),
    (lambda: ProtocolParams(**{**OK, "rho": "far"}), "rho: got 'far'; expected a number"),
    (lambda: ProtocolParams(**{**OK, "B": [[1.0], [1.0]]}), "B: got (2, 1)"),
    (lambda: ProtocolParams(**OK, centers=np.zeros((1, 4)), radii=[1.0]), "centers: got (1, 4)"),
    (lambda: ProtocolParams(**OK, centers=[[0.0, 0.0]], radii=[-1.0]), "radii: got [-1.0]"),
    (lambda: ProtocolParams(**OK, centers=[[np.nan, 0.0]], radii=[1.0]), "finite coordinates"),
    (lambda: ProtocolParams(**OK, measure="edge"), "measure: got 'edge'"),
    (
        lambda: ProtocolParams(**{**OK, "mu_b": -1.0}),
        "mu_b: got -1.0; expected a finite number >= 0",
    ),
    (
        lambda: ProtocolParams(**{**OK, "mu_c": 1e400}),
        "mu_c: got inf; expected a finite number >= 0",
    ),
    (lambda: ProtocolParams(**{**OK, "k": 10**400}), "k: got 1000"),
    (
        lambda: ProtocolParams(**OK, cbf_update="sample"),
        "cbf_update: got 'sample'; expected one of 'stage', 'step'",
    ),
    (
        lambda: closed_loop(X, [0.0, 0.0], Z, [1, 1], P2, filter_hold=FilterHold.new(3, 2)),
        "filter_hold: got 'given'; expected None with safety 'apf' (no filter)",
    ),
    (
        lambda: closed_loop(X, [0.0, 0.0], Z, [1, 1], HELD, filter_hold=FilterHold.new(2, 2)),
        "filter_hold.velocity_t: got (2, 2); expected shape (2, 3)",
    ),
    (
        lambda: closed_loop(X, [0.0, 0.0], Z, [1, 1], HELD, filter_hold=np.zeros((2, 3))),
        "filter_hold: got 'ndarray'; expected a FilterHold or None",
    ),
    (
        lambda: closed_loop(
            X, [0.0, 0.0], Z, [1, 1], HELD, filter_hold=FilterHold(np.zeros((3, 2)).T)
        ),
        "expected a C-contiguous float64 array",
    ),
]


@pytest.mark.parametrize(("call", "message"), BAD)
def test_bad_input(call, message):
    with pytest.raises(ConsensusInputError) as info:
        call()
    assert message in str(info.value)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("model", MODELS)
def test_a_filter_hold_stores_the_first_rate_and_replays_it(backend, model):
    """``filter_hold``: the first rate of a step filters (the same bits as without a hold) and
    stores the output; a later stage uses it whatever its positions, the rest of its rate
    (the controller, the leader, the unicycle's map) from its own state."""
    rng = np.random.default_rng(5)
    p = make(2, 2, 1, "surface", rng, safety="cbf", safety_distance=1.0, max_speed=2.0,
             cbf_update="step", model=model)  # fmt: skip
    n = 12
    x = rng.uniform(0, 4, (n, 2))  # crowded: the filter binds
    z, x0, target = rng.normal(size=(n, 2, p.nc)), np.array([2.0, 2.0]), np.array([9.0, 9.0])
    uni = {"heading": rng.uniform(-np.pi, np.pi, n)} if model == "unicycle" else {}
    hold = FilterHold.new(n, 2)

    def rate(pos, **kw):
        return closed_loop(pos, x0, z, target, p, backend=backend, **uni, **kw)

    plain, first = rate(x), rate(x, filter_hold=hold)
    for a, b in [(plain.velocity, first.velocity), (plain.controller_rate, first.controller_rate)]:
        np.testing.assert_array_equal(a, b)
    moved = x + rng.normal(0.0, 0.2, x.shape)
    later, fresh = rate(moved, filter_hold=hold.at(False)), rate(moved)
    np.testing.assert_array_equal(later.controller_rate, fresh.controller_rate)
    np.testing.assert_array_equal(later.leader_velocity, fresh.leader_velocity)
    if model == "single":  # the stored filter output is the first rate's velocity
        np.testing.assert_array_equal(hold.velocity_t.T, plain.velocity)
        np.testing.assert_array_equal(later.velocity, plain.velocity)
    else:  # stored before the look-ahead map, which is taken at the stage's headings
        m = unicycle_rate(uni["heading"], hold.velocity_t.T, p.lookahead, math.inf, math.inf)
        np.testing.assert_allclose(later.heading_rate, m.turn_rate, rtol=0, atol=1e-12)
        np.testing.assert_allclose(later.velocity, hold.velocity_t.T, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(plain.heading_rate, first.heading_rate)
    assert np.abs(fresh.velocity - later.velocity).max() > 1e-3  # the filter did not run again


# -- formations, leader repulsion, walls (issues 9 and 11) ----------------------------------


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(1, 50),
    m=st.sampled_from([0, 3]),
    ctrl=st.sampled_from([0, 1, 2]),
    lead=st.booleans(),
    walls=st.booleans(),
    offsets=st.booleans(),
    mu=st.sampled_from([(5.0, 4.0), (0.0, 4.0), (5.0, 0.0), (0.0, 0.0)]),
    info=st.sampled_from(LEADER_INFO),
    delay=st.sampled_from([None, "all", "neighbors"]),
    safety=st.sampled_from(SAFETY),
    model=st.sampled_from(MODELS),
)
@example(  # a relaxed QP's violation agrees to 3.9e-10 (found by a CI-sized run, 2026-12-25)
    seed=337050868, d=2, n=39, m=0, ctrl=0, lead=False, walls=True, offsets=False,
    mu=(5.0, 4.0), info="direct", delay=None, safety="apf+cbf", model="single",
)  # fmt: skip
def test_backends_agree_with_offsets_leader_repulsion_and_walls(
    seed, d, n, m, ctrl, lead, walls, offsets, mu, info, delay, safety, model
):
    """Every term of the follower law, compiled against the NumPy reference on random 2-D and
    3-D inputs (the test a new term adds its switch to: see docs/CONTRIBUTING.md)."""
    rng = np.random.default_rng(seed)
    event(f"mu_b, mu_c = {mu}")
    event(f"leader_info = {info}")
    extra = dict(
        leader_info=info,
        observer_gain=float(rng.uniform(0.5, 5.0)),
        mu_b=mu[0],
        mu_c=mu[1],
        leader_repulsion=lead,
        walls=np.array([np.full(d, 1.0), np.full(d, 9.0)]) if walls else None,
        offsets=rng.normal(scale=2.0, size=(n, d)) if offsets else None,
    )
    event(f"delay model {delay}")
    if delay is not None:  # issue 20: the delayed links (positions from t - tau)
        extra.update(delay=0.1, delay_model=delay)
    event(f"safety {safety}")
    if safety != "apf":  # issue 19: the CBF filter last, on the whole velocity
        speed = float(rng.choice([np.inf, 2.0]))
        extra.update(safety=safety, safety_distance=0.5, cbf_alpha=2.0, max_speed=speed)
    uni = model == "unicycle" and d == 2  # the unicycle is planar
    event(f"model {model if uni else 'single'}")
    if uni:  # issue 19: the look-ahead map last, after the filter
        extra.update(model="unicycle", lookahead=float(rng.uniform(0.05, 0.3)))
        extra.update(max_forward_speed=float(rng.choice([np.inf, 1.5])))
        extra.update(max_turn_rate=float(rng.choice([np.inf, 2.0])))
    p = make(d, m, ctrl, "surface", rng, **extra)
    x0, x, z, target = scene(d, n, p, rng)
    x[0] = x0 + rng.normal(scale=0.5, size=d)  # inside the leader's repulsion
    if walls:
        x[-1, 0] = 9.7  # outside the box: the clamped push back
    li: dict = {}
    if info != "direct":  # the observer's v_hat or the relay's x0_hat, and its packets
        li["leader_state"] = x0 + rng.normal(scale=3.0, size=(n, d))
    if info == "relay":
        pinned = rng.random(n) < 0.6
        li["relay"] = RelayInput(rng.normal(size=(n, d)) * pinned[:, None], pinned)
    if delay is not None:  # the leader information of t - tau too (observer, relay)
        li["delayed"] = DelayedInput(
            x0 + rng.normal(size=d),
            x + rng.normal(size=(n, d)),
            None if info == "direct" else x0 + rng.normal(scale=3.0, size=(n, d)),
            rng.normal(size=d) if info == "observer" else None,
            rng.random(n) < 0.5 if info == "relay" else None,
        )
    if uni:
        li["heading"] = rng.uniform(-np.pi, np.pi, n)
    ref_stats, ref_sat = np.zeros(2), np.zeros(1)
    sat_arg = {"saturation_stats": ref_sat} if uni else {}
    ref = closed_loop(
        x, x0, z, target, p, backend="numpy", safety_stats=ref_stats, **li, **sat_arg
    )  # fmt: skip
    cand = candidate_pairs(x, p.rho, 0.5) if n > 1 else None
    for nb in (None, cand):
        stats, sat = np.zeros(2), np.zeros(1)
        sat_arg = {"saturation_stats": sat} if uni else {}
        got = closed_loop(
            x, x0, z, target, p, neighbors=nb, backend="numba", safety_stats=stats, **li,
            **sat_arg,
        )  # fmt: skip
        close(got.leader_velocity, ref.leader_velocity)
        # the filter projects a nominal velocity that agrees to rounding of its own (large:
        # the clamped repulsion), and its relaxation is conditioned like its weight 1e6
        filtered = 1e-12 if safety == "apf" else 1e-9
        close(got.velocity, ref.velocity, filtered)
        close(got.controller_rate, ref.controller_rate)
        if info != "direct":
            close(got.leader_state_rate, ref.leader_state_rate)
        assert stats[0] == ref_stats[0]  # the same QPs relaxed
        close(stats[1:], ref_stats[1:], filtered)  # their largest violation: as the velocity
        if uni:
            close(got.heading_rate, ref.heading_rate, 1e-9)
            assert sat[0] == ref_sat[0]  # the same followers saturated
    if uni:
        event(f"saturated: {'some' if ref_sat[0] else 'none'}")
        return  # the checks below are of the commanded velocity, before the map
    if safety != "apf":
        event(f"relaxed QPs: {'some' if ref_stats[0] else 'none'}")
        _check_filtered(x, x0, p, ref)
    if delay is not None:
        _check_delayed_links(x, x0, z, target, p, ref, li)
    elif info == "direct" and safety == "apf":  # follower_law: the direct, unfiltered mode's
        pairs = radius_pairs(x, p.rho + 1.0) if n > 1 else ([], [])
        close(follower_law(x, x0, z, pairs, p, backend="numba").velocity, ref.velocity)
        close(follower_law(x, x0, z, pairs, p, backend="numpy").velocity, ref.velocity)


def _check_filtered(x, x0, p, ref):
    """The filtered velocities meet every barrier row of a follower whose QP was feasible
    (pairs within the radius at half responsibility, the leader, the obstacles, the walls,
    the speed limit), up to rounding."""
    from leadfollow.consensus.cbf import cbf_filter

    n = len(x)
    i, j = np.triu_indices(n, 1)
    r = cbf_filter(
        x, ref.velocity, i, j, p.cbf_params(), leader_position=x0,
        leader_velocity=ref.leader_velocity,
        obstacle_centers=p.centers if len(p.centers) else None,
        obstacle_radii=p.radii if len(p.centers) else None,
        walls=None if p.walls is None else (p.walls[0], p.walls[1]),
    )  # fmt: skip
    ok = ~r.infeasible
    close(r.u[ok], ref.velocity[ok], 1e-9)  # a filtered velocity is its own projection
    u, ds2, alpha = ref.velocity, p.safety_distance**2, p.cbf_alpha
    for a in range(n):
        if not ok[a]:
            continue
        for b in range(n):
            dx = x[a] - x[b]
            if b != a and dx @ dx <= p.cbf_radius**2:
                lhs, rhs = 2 * dx @ u[a], -0.5 * alpha * (dx @ dx - ds2)
                assert lhs >= rhs - 1e-7 * (1 + abs(lhs) + abs(rhs))  # the relaxation: ~1e6
        assert np.all(np.abs(u[a]) <= p.max_speed * (1 + 1e-9))


def _check_delayed_links(x, x0, z, target, p, ref, li):
    """A history equal to the present is no delay (either model, both backends, every mode:
    the observer hearing the leader's current velocity, the relay its current estimates and
    pins), and the leader's law has none."""
    plain = dataclasses.replace(p, delay=0.0)
    given = {key: v for key, v in li.items() if key != "delayed"}
    now = closed_loop(x, x0, z, target, plain, backend="numpy", **given)
    w = given.get("leader_state")
    relay = given.get("relay")
    late = DelayedInput(
        x0, x, w, now.leader_velocity if p.leader_info == "observer" else None,
        None if relay is None else relay.pinned,
    )  # fmt: skip
    for backend in ("numpy", "numba"):
        same = closed_loop(x, x0, z, target, p, backend=backend, delayed=late, **given)
        close(same.velocity, now.velocity, 1e-12 if p.safety == "apf" else 1e-9)
        close(same.controller_rate, now.controller_rate)
        if w is not None:
            close(same.leader_state_rate, now.leader_state_rate)
    close(ref.leader_velocity, now.leader_velocity)  # the leader's law has no delay


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_leader_repulsion_pushes_followers_away_and_not_the_leader(backend):
    rng = np.random.default_rng(4)
    x0 = np.array([5.0, 5.0])
    x = x0 + rng.uniform(-3, 3, (30, 2))
    z = np.zeros((30, 2, 1))
    base = make(2, 0, 0, "surface", rng)
    with_rep = make(2, 0, 0, "surface", rng, leader_repulsion=True)
    a = closed_loop(x, x0, z, x0 + 1, base, backend=backend)
    b = closed_loop(x, x0, z, x0 + 1, with_rep, backend=backend)
    push = b.velocity - a.velocity
    dist = np.linalg.norm(x - x0, axis=1)
    near = dist <= with_rep.d_b
    assert near.any() and (~near).any()
    assert np.all(push[~near] == 0)  # only within d_b
    radial = np.einsum("nd,nd->n", push[near], (x - x0)[near]) / dist[near]
    np.testing.assert_allclose(radial, np.linalg.norm(push[near], axis=1))  # straight away
    expect = with_rep.mu_b * (1 / dist[near] - 1 / with_rep.d_b) / dist[near]
    np.testing.assert_allclose(radial, expect)  # eq. (7)
    assert np.array_equal(a.leader_velocity, b.leader_velocity)  # the leader is not pushed
    assert np.array_equal(a.controller_rate, b.controller_rate)  # not a consensus term


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("d", [2, 3])
def test_walls_push_inwards_symmetrically_within_d_c(backend, d):
    rng = np.random.default_rng(5)
    lo, hi = np.zeros(d), np.full(d, 10.0)
    p = make(2 if d == 2 else 3, 0, 2, "surface", rng, walls=np.array([lo, hi]), k=1e-9)
    free = make(2 if d == 2 else 3, 0, 2, "surface", rng, k=1e-9)
    x = rng.uniform(-0.5, 10.5, (40, d))
    x0 = np.full(d, -50.0)  # far: no leader links

    def wall(points):
        zz = np.zeros((len(points), d, 0))
        return (
            closed_loop(points, x0, zz, x0, p, backend=backend).velocity
            - closed_loop(points, x0, zz, x0, free, backend=backend).velocity
        )

    f = wall(x)
    mirrored = wall(hi - x)  # the box is symmetric about its centre
    np.testing.assert_allclose(mirrored, -f, atol=1e-9)
    lo_gap, hi_gap = x - lo, hi - x
    inside_band = (lo_gap > p.d_c) & (hi_gap > p.d_c)
    assert np.all(f[inside_band] == 0)  # beyond d_c from every face: no push
    assert np.all(f[lo_gap < p.d_c] > 0) and np.all(f[hi_gap < p.d_c] < 0)  # inwards
    assert np.all(np.isfinite(f))  # outside the box: clamped, finite
    one = np.full((1, d), 5.0)
    one[0, 0] = 1.0
    np.testing.assert_allclose(wall(one)[0, 0], p.mu_c * (1 / 1.0 - 1 / p.d_c) / 1.0)  # eq. (8)
