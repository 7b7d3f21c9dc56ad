"""The decentralised CBF safety filter (leadfollow.consensus.cbf, issue 19): the exact per-agent
QP against cvxpy (CLARABEL, tight tolerances) in 2-D and 3-D, degenerate and infeasible cases,
the all-agents driver against per-agent QPs built here, forward invariance under a sampled
integrator, the integration error bound, and bad input."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest
from leadfollow.consensus.adjacency import neighbour_csr
from leadfollow.consensus.cbf import (
    STATUS_OK,
    STATUS_RELAXED,
    CBFParams,
    cbf_filter,
    filter_kernel,
    pair_reach,
    separation_bound,
    solve_qp,
)
from leadfollow.consensus.errors import ConsensusInputError
from scipy.spatial import cKDTree

TOL = 1e-9
W = 1e6
CLARABEL = {
    "tol_gap_abs": 1e-12,
    "tol_gap_rel": 1e-12,
    "tol_feas": 1e-12,
    "tol_ktratio": 1e-10,
    "max_iter": 500,
}


def reference(u_nom, A, b, hard=None, relaxed=False):
    """cvxpy: the QP, or (``relaxed``) the least-violation relaxation of the module notes.
    Returns ``(u, t, duals, objective)``."""
    A = np.asarray(A, float)
    b = np.asarray(b, float)
    d = len(u_nom)
    hard = np.zeros(len(b), bool) if hard is None else np.asarray(hard)
    nrm = np.linalg.norm(A, axis=1)
    An, bn = A / nrm[:, None], b / nrm
    u = cp.Variable(d)
    if relaxed:
        t = cp.Variable()
        cons = [An[~hard] @ u + t >= bn[~hard], t >= 0]
        if hard.any():
            cons.append(An[hard] @ u >= bn[hard])
        obj = cp.sum_squares(u - u_nom) + W * cp.square(t)
    else:
        t = None
        cons = [An @ u >= bn]
        obj = cp.sum_squares(u - u_nom)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver="CLARABEL", **CLARABEL)
    assert prob.status == "optimal", prob.status
    duals = None if relaxed else cons[0].dual_value
    return u.value, (None if t is None else float(t.value)), duals, prob.value


def random_feasible(rng, d, m, degenerate=False):
    """Rows through a random feasible point with random slack; ``u_nom`` far enough to make
    several of them active."""
    A = rng.normal(size=(m, d)) * rng.uniform(0.1, 10.0, size=(m, 1))
    xf = rng.normal(size=d)
    slack = rng.exponential(0.5, size=m)
    if degenerate:
        slack[: m // 2] = 0.0  # many rows through one point: weakly active constraints
    b = A @ xf - slack * np.linalg.norm(A, axis=1)
    u_nom = xf + rng.normal(size=d) * 3.0
    return u_nom, A, b


def check_kkt(r, u_nom, A, b):
    """Feasible, and u - u_nom a non-negative combination of the active rows."""
    nrm = np.linalg.norm(A, axis=1)
    assert ((A @ r.u - b) / nrm >= -1e-12).all()
    if len(r.active) == 0:
        np.testing.assert_allclose(r.u, u_nom, atol=1e-15)
        return
    S = A[r.active]
    lam, *_ = np.linalg.lstsq(S.T, r.u - u_nom, rcond=None)
    np.testing.assert_allclose(S.T @ lam, r.u - u_nom, atol=1e-12)
    assert (lam >= -1e-12).all()
    np.testing.assert_allclose((S @ r.u - b[r.active]) / nrm[r.active], 0.0, atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("m", [1, 3, 5, 20, 50])
@pytest.mark.parametrize("seed", range(6))
def test_qp_matches_cvxpy(d, m, seed):
    rng = np.random.default_rng(1000 * d + 10 * m + seed)
    u_nom, A, b = random_feasible(rng, d, m)
    r = solve_qp(u_nom, A, b)
    assert r.status == STATUS_OK and r.violation == 0.0
    u_ref, _, duals, _ = reference(u_nom, A, b)
    np.testing.assert_allclose(r.u, u_ref, atol=TOL)
    check_kkt(r, u_nom, A, b)
    # active sets: every row with a clear multiplier is active here; every active row is tight
    # at the reference point
    nrm = np.linalg.norm(A, axis=1)
    assert set(np.flatnonzero(duals > 1e-7)) <= set(r.active.tolist())
    assert (np.abs(A[r.active] @ u_ref - b[r.active]) / nrm[r.active] < 1e-8).all()
    assert len(r.active) <= d


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(6))
def test_degenerate_rows_through_one_point(d, seed):
    rng = np.random.default_rng(77 + 10 * d + seed)
    u_nom, A, b = random_feasible(rng, d, 12, degenerate=True)
    r = solve_qp(u_nom, A, b)
    assert r.status == STATUS_OK
    u_ref, *_ = reference(u_nom, A, b)
    np.testing.assert_allclose(r.u, u_ref, atol=1e-8)
    check_kkt(r, u_nom, A, b)


@pytest.mark.parametrize("d", [2, 3])
def test_parallel_and_duplicate_rows(d):
    rng = np.random.default_rng(5 + d)
    a = rng.normal(size=d)
    # a.u >= 1 three times (scaled copies), a.u >= 0.5 (dominated), 2 a.u >= 3 (binding)
    A = np.array([a, 2 * a, 0.5 * a, a, 2 * a])
    b = np.array([1.0, 2.0, 0.5, 0.5, 3.0])
    u_nom = -a
    r = solve_qp(u_nom, A, b)
    u_ref, *_ = reference(u_nom, A, b)
    np.testing.assert_allclose(r.u, u_ref, atol=TOL)
    assert r.status == STATUS_OK and len(r.active) == 1
    np.testing.assert_allclose(a @ r.u, 1.5, atol=1e-12)
    check_kkt(r, u_nom, A, b)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(8))
def test_one_active_row_is_the_projection_onto_it(d, seed):
    """A QP whose optimum has one active row, the most violated (the filter's common case,
    solved without the dual method): cvxpy's point, that row alone active, and the projection
    onto it to rounding; with the optimum on two rows, both active."""
    rng = np.random.default_rng(60 + 10 * d + seed)
    m = 25
    A = rng.normal(size=(m, d)) * rng.uniform(0.5, 4.0, size=(m, 1))
    nrm = np.linalg.norm(A, axis=1)
    u_nom = rng.normal(size=d)
    b = A @ u_nom - rng.uniform(1.0, 3.0, size=m) * nrm  # every row met with room ...
    b[0] = A[0] @ u_nom + 0.5 * nrm[0]  # ... but row 0, violated by 0.5 (its unit form)
    r = solve_qp(u_nom, A, b)
    proj = u_nom + 0.5 * A[0] / nrm[0]
    assert r.status == STATUS_OK and r.active.tolist() == [0]
    np.testing.assert_allclose(r.u, proj, rtol=0, atol=1e-14)
    u_ref, *_ = reference(u_nom, A, b)
    np.testing.assert_allclose(r.u, u_ref, atol=TOL)
    check_kkt(r, u_nom, A, b)
    # two rows active at the optimum: the projection onto either misses the other
    two = solve_qp(np.zeros(d), np.eye(d)[:2] * [[1.0], [3.0]], np.array([1.0, 3.0]))
    assert two.status == STATUS_OK and sorted(two.active.tolist()) == [0, 1]
    np.testing.assert_allclose(two.u, np.eye(d)[0] + np.eye(d)[1], rtol=0, atol=1e-15)


@pytest.mark.parametrize("d", [2, 3])
def test_feasible_nominal_is_returned_unchanged(d):
    rng = np.random.default_rng(d)
    u_nom, A, b = random_feasible(rng, d, 30)
    b = A @ u_nom - 0.1 * np.linalg.norm(A, axis=1)
    r = solve_qp(u_nom, A, b)
    assert r.status == STATUS_OK and len(r.active) == 0
    assert np.array_equal(r.u, u_nom)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(4))
def test_many_constraints(d, seed):
    rng = np.random.default_rng(900 + 10 * d + seed)
    u_nom, A, b = random_feasible(rng, d, 300)
    r = solve_qp(u_nom, A, b)
    u_ref, *_ = reference(u_nom, A, b)
    np.testing.assert_allclose(r.u, u_ref, atol=TOL)
    check_kkt(r, u_nom, A, b)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(6))
def test_screened_rows_change_nothing(d, seed):
    """With ``u = 0`` feasible (every ``b <= 0``, as the filter's rows of a safe state), the
    rows ``u_nom`` meets by more than ``|u_nom|`` are left out of the solve (``cbf._solve``'s
    screen, most of them here): the solution is cvxpy's, and the one found with a row added
    that ``u = 0`` violates (so nothing is screened) but the solution meets."""
    rng = np.random.default_rng(500 + 10 * d + seed)
    m = 80
    A = rng.normal(size=(m, d)) * rng.uniform(0.1, 10.0, size=(m, 1))
    nrm = np.linalg.norm(A, axis=1)
    b = -rng.exponential(4.0, size=m) * nrm  # u = 0 meets every row
    u_nom = rng.normal(size=d)
    u_nom *= 2.0 / np.linalg.norm(u_nom)
    slack = (A @ u_nom - b) / nrm
    assert (slack < 0).any() and (slack > np.linalg.norm(u_nom)).mean() > 0.5
    r = solve_qp(u_nom, A, b)
    assert r.status == STATUS_OK and len(r.active) > 0
    u_ref, *_ = reference(u_nom, A, b)
    np.testing.assert_allclose(r.u, u_ref, atol=TOL)
    check_kkt(r, u_nom, A, b)
    a = r.u / np.linalg.norm(r.u)  # a.u >= |r.u| / 2: violated at 0, met by r.u with slack
    full = solve_qp(u_nom, np.vstack([A, a]), np.append(b, 0.5 * np.linalg.norm(r.u)))
    assert full.status == STATUS_OK
    np.testing.assert_allclose(full.u, r.u, atol=1e-13)
    assert sorted(full.active.tolist()) == sorted(r.active.tolist())


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(8))
def test_infeasible_relaxation_matches_cvxpy(d, seed):
    """Rows pointing every way with positive offsets: no u satisfies them all; the relaxation
    (shared violation, speed rows hard) matches cvxpy's, objective and point."""
    rng = np.random.default_rng(300 + 10 * d + seed)
    m = int(rng.integers(d + 2, 15))
    A = rng.normal(size=(m, d))
    A = np.vstack([A, -A.sum(0, keepdims=True)])  # 0 in the interior of the rows' cone
    b = rng.uniform(0.1, 2.0, size=m + 1) * np.linalg.norm(A, axis=1)
    speed = 0.7
    A = np.vstack([A, np.eye(d), -np.eye(d)])
    b = np.concatenate([b, -speed * np.ones(2 * d)])
    hard = np.zeros(len(b), bool)
    hard[-2 * d :] = True
    u_nom = rng.normal(size=d)
    r = solve_qp(u_nom, A, b, hard=hard, slack_weight=W)
    assert r.status == STATUS_RELAXED
    u_ref, t_ref, _, obj_ref = reference(u_nom, A, b, hard=hard, relaxed=True)
    obj = float(np.sum((r.u - u_nom) ** 2) + W * r.violation**2)
    assert obj == pytest.approx(obj_ref, rel=1e-9)
    np.testing.assert_allclose(r.u, u_ref, atol=1e-7)
    assert r.violation == pytest.approx(t_ref, rel=1e-7)
    assert (np.abs(r.u) <= speed + 1e-9).all()  # hard rows stay hard (to rounding, see below)
    nrm = np.linalg.norm(A, axis=1)
    # rounding of the lifted problem, whose Gram matrices have condition ~W: 1e-10 here
    assert ((A @ r.u - b) / nrm >= -r.violation - 1e-9).all()


def test_antiparallel_conflict_is_flagged():
    r = solve_qp([0.3, 0.0], [[1.0, 0.0], [-1.0, 0.0]], [1.0, 1.0])
    assert r.status == STATUS_RELAXED
    assert r.violation == pytest.approx(1.0, rel=1e-5)  # min-max violation 1 (at u_x = 0)
    assert abs(r.u[0]) < 1e-5


def test_zero_row_with_positive_bound_is_flagged():
    r = solve_qp([1.0, 0.0], [[0.0, 0.0], [-1.0, 0.0]], [0.5, -0.25])
    assert r.status == STATUS_RELAXED
    np.testing.assert_allclose(r.u, [0.25, 0.0], atol=1e-15)
    assert solve_qp([1.0, 0.0], [[0.0, 0.0]], [0.0]).status == STATUS_OK


# ----------------------------------------------------------------------------- the driver


def scene(rng, n, d, spacing=1.2):
    side = math.ceil(n ** (1 / d))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * d, indexing="ij"), -1).reshape(-1, d)
    x = grid[:n] * spacing + rng.uniform(-0.1, 0.1, size=(n, d))
    u = rng.normal(size=(n, d))
    return x, u


def agent_rows(x, i, nbrs, p, x0, u0, centers, radii, lo, hi):
    """Issue 19's constraints of follower ``i``, written out in NumPy."""
    d = x.shape[1]
    A, b, hard = [], [], []
    for j in nbrs:
        dx = x[i] - x[j]
        if dx @ dx <= p.radius**2:
            A.append(2 * dx)
            b.append(-0.5 * p.alpha * (dx @ dx - p.safety_distance**2))
            hard.append(False)
    dx = x[i] - x0
    if dx @ dx <= p.radius**2:
        A.append(2 * dx)
        hv = dx @ dx - p.safety_distance**2
        b.append(-p.alpha * hv + 2 * dx @ u0 + 2 * np.linalg.norm(dx) * p.leader_speed)
        hard.append(False)
    for c, rk in zip(centers, radii, strict=True):
        dx = x[i] - c
        if np.linalg.norm(dx) - rk <= p.radius:
            A.append(2 * dx)
            b.append(-p.alpha * (dx @ dx - (rk + p.safety_distance / 2) ** 2))
            hard.append(False)
    for ax in range(d):
        for sgn, hv in ((1.0, x[i, ax] - lo[ax]), (-1.0, hi[ax] - x[i, ax])):
            hv -= p.safety_distance / 2
            if hv <= p.radius:
                A.append(sgn * np.eye(d)[ax])
                b.append(-p.alpha * hv)
                hard.append(False)
    for ax in range(d):
        for sgn in (1.0, -1.0):
            A.append(sgn * np.eye(d)[ax])
            b.append(-p.max_speed)
            hard.append(True)
    return np.array(A), np.array(b), np.array(hard)


@pytest.mark.parametrize("d", [2, 3])
def test_driver_equals_per_agent_qps(d):
    rng = np.random.default_rng(40 + d)
    n = 60
    x, u = scene(rng, n, d)
    p = CBFParams(safety_distance=1.0, alpha=1.5, radius=2.5, max_speed=1.2, leader_speed=0.2)
    x0 = x.mean(0) + 0.3
    u0 = rng.normal(size=d)
    centers = x.mean(0) + rng.normal(size=(3, d)) * 2
    radii = np.array([0.3, 0.5, 0.2])
    lo, hi = x.min(0) - 0.6, x.max(0) + 0.6
    ci, cj = (a.astype(np.int64) for a in cKDTree(x).query_pairs(3.0, output_type="ndarray").T)
    r = cbf_filter(x, u, ci, cj, p, leader_position=x0, leader_velocity=u0,
                   obstacle_centers=centers, obstacle_radii=radii, walls=(lo, hi))  # fmt: skip
    ptr, idx = neighbour_csr(ci, cj, n)
    for i in range(n):
        A, b, hard = agent_rows(x, i, idx[ptr[i] : ptr[i + 1]], p, x0, u0, centers, radii, lo, hi)
        one = solve_qp(u[i], A, b, hard=hard)
        assert np.array_equal(r.u[i], one.u)
        assert r.status[i] == one.status and r.active[i] == len(one.active)
        assert r.violation[i] == one.violation
    assert np.array_equal(r.infeasible, r.status != 0)
    assert (np.abs(r.u) <= 1.2 + 1e-12).all()
    # the agents that were inside a barrier (h < 0, the scene was not safe) are relaxed or
    # pushed out; every feasible agent meets its constraints: checked by solve_qp above


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("speed", [math.inf, 1.5])
def test_the_order_agents_are_visited_in_changes_no_result(d, speed):
    """The driver checks an agent after a bound one by building its rows at once, after a
    free one without: the same decision either way. Relabelling the agents (each keeping its
    neighbours in the same order) visits them in another order: the same bits per agent."""
    rng = np.random.default_rng(90 + d)
    n = 150
    x, u = scene(rng, n, d, 1.1)
    u *= rng.choice([0.05, 1.0, 3.0], size=(n, 1))  # free, bound and fast agents, mixed
    ci, cj = (a.astype(np.int64) for a in cKDTree(x).query_pairs(3.5, output_type="ndarray").T)
    prm = CBFParams(1.0, 2.0, 3.0, speed).pack()
    centers, radii = x.mean(0)[None, :] + 0.5, np.array([0.4])
    lo, hi = x.min(0) - 0.6, x.max(0) + 0.6
    perm = rng.permutation(n)  # agent k of the relabelled scene is agent perm[k]
    outs = []
    for lab in (np.arange(n), perm):
        back = np.argsort(lab)
        xt, ut = np.ascontiguousarray(x[lab].T), np.ascontiguousarray(u[lab].T)
        ptr, idx = neighbour_csr(back[ci], back[cj], n)
        out, st = np.empty_like(ut), np.empty(n, np.int8)
        act, vio = np.empty(n, np.int64), np.empty(n)
        filter_kernel(xt, ut, ptr, idx, x.mean(0) + 0.4, np.full(d, 0.3), centers, radii, lo, hi,
                      prm, out, st, act, vio)  # fmt: skip
        outs.append((out.T[back], st[back], act[back], vio[back]))
    for a, b in zip(*outs, strict=True):
        assert np.array_equal(a, b)
    assert 0.2 * n < (outs[0][2] > 0).sum() < 0.9 * n  # bound agents and free ones


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("alpha,speed", [(2.0, 3.0), (0.5, 1.0), (20.0, 3.0)])
def test_no_pair_row_is_built_beyond_the_pair_reach(d, alpha, speed):
    """``pair_reach``: every pair row farther is implied by the speed box (the filter leaves
    it out), and one along a diagonal just inside it is not."""
    p = CBFParams(1.0, alpha, 1e3, max_speed=speed)
    reach = pair_reach(p.pack(), d)
    rng = np.random.default_rng(d)
    for r in reach * np.array([1.0 + 1e-12, 1.001, 1.5, 3.0]):
        for dx in rng.normal(size=(200, d)):
            dx *= r / np.linalg.norm(dx)
            rhs = -0.5 * alpha * (dx @ dx - 1.0)
            assert rhs <= -2.0 * speed * np.abs(dx).sum()
    diag = np.full(d, reach * (1.0 - 1e-9) / math.sqrt(d))
    assert not -0.5 * alpha * (diag @ diag - 1.0) <= -2.0 * speed * np.abs(diag).sum()
    assert pair_reach(CBFParams(1.0, alpha, 4.0).pack(), d) == 4.0  # no limit: the radius
    assert p.pair_reach(d) == reach


def test_neighbour_csr_lists_both_directions():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 10, size=(200, 2))
    ci, cj = cKDTree(x).query_pairs(1.5, output_type="ndarray").T
    ptr, idx = neighbour_csr(ci, cj, len(x))
    tree = cKDTree(x)
    for i in range(len(x)):
        want = sorted(j for j in tree.query_ball_point(x[i], 1.5) if j != i)
        assert sorted(idx[ptr[i] : ptr[i + 1]].tolist()) == want


def crowd_run(d, method, steps, dt, seed):
    """Followers on a jittered grid (spacing 1.25 > D_s = 1) all driven to the centre, filtered
    at every step (Euler) or every RK4 stage; returns the smallest pair distance and whether
    any QP was relaxed."""
    rng = np.random.default_rng(seed)
    x, _ = scene(rng, 49 if d == 2 else 64, d, spacing=1.25)
    p = CBFParams(safety_distance=1.0, alpha=2.0, radius=2.0, max_speed=1.0)
    target = x.mean(0)

    def rate(pos):
        ci, cj = cKDTree(pos).query_pairs(p.radius, output_type="ndarray").T
        r = cbf_filter(pos, 2.0 * (target - pos), ci, cj, p)
        return r.u, bool(r.infeasible.any())

    dmin, relaxed = math.inf, False
    for _ in range(steps):
        if method == "euler":
            k, bad = rate(x)
            x = x + dt * k
        else:
            k1, b1 = rate(x)
            k2, b2 = rate(x + dt / 2 * k1)
            k3, b3 = rate(x + dt / 2 * k2)
            k4, b4 = rate(x + dt * k3)
            bad = b1 or b2 or b3 or b4
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        relaxed |= bad
        dmin = min(dmin, float(cKDTree(x).query(x, k=2)[0][:, 1].min()))
    return dmin, relaxed


@pytest.mark.parametrize("d", [2, 3])
def test_euler_keeps_every_pair_at_the_safety_distance(d):
    """Held over the step, the filter is exact: h(t + dt) >= (1 - alpha dt) h >= 0."""
    dmin, relaxed = crowd_run(d, "euler", steps=80, dt=0.1, seed=d)
    assert not relaxed
    assert dmin >= 1.0 - 1e-12
    assert dmin < 1.05  # the crowd did compress to the barrier: the test can fail


def test_rk4_stays_within_the_stated_bound():
    dt = 0.1
    dmin, relaxed = crowd_run(2, "rk4", steps=40, dt=dt, seed=7)
    assert not relaxed
    bound = separation_bound(1.0, 2.0, dt, 2 * math.sqrt(2) * 1.0)  # |u| <= sqrt(d) max_speed
    assert dmin >= bound.min_distance
    assert dmin < 1.05


def test_separation_bound_values():
    b = separation_bound(2.0, 1.0, 0.05, 3.0)
    c = 9.0 + 6.0 + 9.0 * 0.05 / 3
    assert b.one_step == pytest.approx(-c * 0.05**2)
    assert b.run == pytest.approx(-c * 0.05)
    assert b.min_distance == pytest.approx(math.sqrt(4.0 - c * 0.05))
    assert separation_bound(2.0, 1.0, 0.05, 3.0, "euler").run == 0.0
    # smaller steps, smaller bound
    assert separation_bound(2.0, 1.0, 0.01, 3.0).run > b.run


BAD = [
    (lambda: CBFParams(0.0, 1.0, 2.0), "safety_distance: got 0.0; expected a positive number"),
    (lambda: CBFParams(1.0, -1.0, 2.0), "alpha: got -1.0; expected a positive number"),
    (lambda: CBFParams(1.0, 1.0, 1.0), "radius: got 1.0; expected a number > safety_distance"),
    (lambda: CBFParams(1.0, 1.0, 2.0, max_speed=0), "max_speed: got 0; expected a positive"),
    (lambda: CBFParams(1.0, 1.0, math.inf), "radius: got inf; expected a finite positive"),
    (lambda: CBFParams(1.0, 1.0, 2.0, leader_speed=-1.0), "leader_speed: got -1.0"),
    (lambda: solve_qp([1.0], [[1.0]], [0.0]), "u_nom: got 'length 1'; expected a 2-D or 3-D"),
    (lambda: solve_qp([1.0, 0.0], [[1.0, 0.0, 0.0]], [0.0]), "A: got 'shape (1, 3)'"),
    (lambda: solve_qp([1.0, 0.0], [[1.0, 0.0]], [0.0, 1.0]), "b: got 'shape (2,)'"),
    (lambda: solve_qp([np.nan, 0.0], [[1.0, 0.0]], [0.0]), "u_nom: got 'non-finite entries'"),
    (lambda: solve_qp([1.0, 0.0], [[1.0, 0.0]], [0.0], slack_weight=0), "slack_weight: got 0"),
    (
        lambda: cbf_filter(np.zeros((2, 4)), np.zeros((2, 4)), [], [], CBFParams(1, 1, 2)),
        "positions: got 'shape (2, 4)'; expected 2-D or 3-D positions",
    ),
    (
        lambda: cbf_filter(np.zeros((2, 2)), np.zeros((3, 2)), [], [], CBFParams(1, 1, 2)),
        "nominal: got 'shape (3, 2)'; expected an array of shape (2, 2)",
    ),
    (
        lambda: cbf_filter(np.zeros((2, 2)), np.zeros((2, 2)), [0], [2], CBFParams(1, 1, 2)),
        "pairs: got 'an index out of range'; expected indices in [0, 2)",
    ),
    (
        lambda: cbf_filter(np.zeros((2, 2)), np.zeros((2, 2)), [], [], None),
        "params: got 'NoneType'; expected a CBFParams",
    ),
    (
        lambda: cbf_filter(
            np.zeros((2, 2)), np.zeros((2, 2)), [], [], CBFParams(1, 1, 2), walls=([0, 0], [0.5, 3])
        ),
        "walls: got",
    ),
    (lambda: separation_bound(1.0, 10.0, 0.2, 1.0), "dt: got 0.2; expected alpha * dt <= 1"),
    (lambda: separation_bound(1.0, 1.0, 0.1, 1.0, "rk2"), "method: got 'rk2'"),
]


@pytest.mark.parametrize(("call", "message"), BAD)
def test_bad_input(call, message):
    with pytest.raises(ConsensusInputError) as err:
        call()
    assert message in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("spacing", [0.9, 1.2, 3.0])
def test_pair_driver_equals_the_csr_driver(d, spacing):
    """``filter_pairs`` (the step loops' entry: a quick test per agent, neighbour lists only for
    the agents that fail it) gives the same bits as ``filter_kernel`` on the CSR lists."""
    from leadfollow.consensus.cbf import filter_kernel, filter_pairs

    rng = np.random.default_rng(7 + d)
    n = 80
    x, u = scene(rng, n, d, spacing)
    u *= rng.choice([0.05, 1.0, 3.0], size=(n, 1))  # free, busy and fast agents
    xt, ut = np.ascontiguousarray(x.T), np.ascontiguousarray(u.T)
    ci, cj = (a.astype(np.int64) for a in cKDTree(x).query_pairs(3.5, output_type="ndarray").T)
    centers = x.mean(0) + rng.normal(size=(3, d)) * 2
    radii = np.array([0.3, 0.5, 0.2])
    lo, hi = x.min(0) - 0.6, x.max(0) + 0.6
    args = (x.mean(0) + 0.4, np.full(d, 0.3), centers, radii, lo, hi)  # leader, obstacles, walls
    ptr, idx = neighbour_csr(ci, cj, n)
    for speed in (math.inf, 2.0):
        prm = CBFParams(1.0, 2.0, 3.0, speed).pack()
        outs = []
        for kind in ("csr", "pairs"):
            out, st = np.empty_like(ut), np.empty(n, np.int8)
            act, vio = np.empty(n, np.int64), np.empty(n)
            if kind == "csr":
                bad = filter_kernel(xt, ut, ptr, idx, *args, prm, out, st, act, vio)
            else:
                dtag = np.zeros((0,) * d)
                bad = filter_pairs(xt, ut, ci, cj, *args, prm, out, st, act, vio, dtag)
            outs.append((bad, out, st, act, vio))
        (b1, o1, s1, a1, v1), (b2, o2, s2, a2, v2) = outs
        assert b1 == b2 and np.array_equal(o1, o2) and np.array_equal(s1, s2)
        assert np.array_equal(a1, a2) and np.array_equal(v1, v2)
        assert 0 < (a1 > 0).sum() or spacing == 3.0  # some agents were busy
