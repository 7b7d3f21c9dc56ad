"""Formations: shapes, scenario keys, spawn at the slots, and the error dynamics of the paper."""

from __future__ import annotations

import numpy as np
import pytest
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.graph import grounded_from_pairs
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from leadfollow.consensus.protocol import ProtocolParams, closed_loop, consensus_input
from leadfollow.sim.dynamics import Params, State, rhs
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.formations import formation_offsets
from leadfollow.sim.integrator import rk4_step
from leadfollow.sim.scenario import initial_positions, load_scenario, with_overrides
from leadfollow.sim.simulate import simulate
from scipy.spatial.distance import pdist

pytestmark = pytest.mark.xdist_group("numba")


@pytest.mark.parametrize("shape", ["grid", "ring", "wedge"])
@pytest.mark.parametrize(("n", "dim"), [(1, 2), (7, 2), (50, 2), (30, 3)])
def test_shapes_are_distinct_slots_away_from_the_leader(shape, n, dim):
    off = formation_offsets(shape, n, dim, 2.5)
    assert off.shape == (n, dim)
    with_leader = np.vstack([np.zeros(dim), off])
    assert pdist(with_leader).min() >= 2.5 * (1 - 1e-12)  # spacing is the smallest gap
    assert np.array_equal(off, formation_offsets(shape, n, dim, 2.5))  # deterministic


def test_grid_is_the_nearest_lattice_points_and_ring_and_wedge_geometry():
    g = formation_offsets("grid", 24, 2, 1.0)
    assert np.allclose(g, np.round(g))  # lattice points
    r = np.linalg.norm(g, axis=1)
    outside = np.array([[i, j] for i in range(-5, 6) for j in range(-5, 6)], dtype=float)
    unused = [p for p in outside if not np.any(np.all(g == p, axis=1)) and np.any(p)]
    assert r.max() <= min(np.linalg.norm(unused, axis=1))  # nothing closer was left out
    ring = formation_offsets("ring", 40, 2, 2.0)
    rad = np.linalg.norm(ring, axis=1)
    assert np.allclose(rad, rad[0])
    assert np.allclose(np.linalg.norm(np.diff(ring, axis=0), axis=1), 2.0)  # chords = spacing
    w = formation_offsets("wedge", 6, 3, 1.0)
    assert np.all(w[:, 0] < 0) and np.all(w[:, 2] == 0)  # behind the leader, in the x-y plane
    assert np.allclose(np.abs(np.arctan2(w[:, 1], -w[:, 0])), np.pi / 6)


@pytest.mark.parametrize(("n", "dim"), [(1000, 2), (10_000, 2), (40_000, 2), (5000, 3)])
def test_large_grids_are_balls_not_clipped_boxes(n, dim):
    """For any N the grid is the N lattice points nearest the leader (a disk or ball: its
    radii equal those of a brute-force search in a box far larger than the ball)."""
    r = np.sort(np.linalg.norm(formation_offsets("grid", n, dim, 1.0), axis=1))
    m = int(np.ceil((n / (np.pi if dim == 2 else 4 * np.pi / 3)) ** (1 / dim))) + 6
    axis = np.arange(-m, m + 1)
    pts = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    brute = np.sort(np.linalg.norm(pts, axis=1))[1 : n + 1]
    np.testing.assert_allclose(r, brute)
    ball = (n / (np.pi if dim == 2 else 4 * np.pi / 3)) ** (1 / dim)
    assert abs(r[-1] - ball) < 1.5  # radius sqrt(N / pi) (2-D), not half a box side


def test_no_offsets_and_zero_offsets_are_the_paper_on_both_backends():
    rng = np.random.default_rng(1)
    x, x0, z = rng.uniform(0, 8, (20, 2)), rng.uniform(0, 8, 2), rng.normal(size=(20, 2, 2))
    ctrl = Controller([1.0], [0.01, 0.2, 1.0])
    gains = dict(k=0.7, rho=4.0, d_b=2.0, d_c=1.5, mu_b=5.0, mu_c=4.0, gamma=0.3, leader_gain=1.0)
    paper = ProtocolParams.from_controller(ctrl, **gains)
    zero = ProtocolParams.from_controller(ctrl, offsets=np.zeros((20, 2)), **gains)
    for backend in ("numpy", "numba"):
        a = closed_loop(x, x0, z, x0, paper, backend=backend)
        b = closed_loop(x, x0, z, x0, zero, backend=backend)
        assert np.array_equal(a.velocity, b.velocity)
        assert np.array_equal(a.controller_rate, b.controller_rate)


def test_consensus_error_with_offsets_is_h_times_the_formation_error():
    """e = (H kron I)(x - delta - 1 x0) with H of the *real* positions' graph."""
    rng = np.random.default_rng(2)
    n = 25
    x, x0 = rng.uniform(0, 10, (n, 2)), rng.uniform(0, 10, 2)
    delta = rng.normal(size=(n, 2))
    p = ProtocolParams.from_controller(
        Controller([1.0], [1.0, 1.0]), k=1.0, rho=4.0, d_b=1.0, d_c=1.0, mu_b=1.0, mu_c=1.0,
        gamma=0.5, leader_gain=1.0, offsets=delta,
    )  # fmt: skip
    pairs = radius_pairs(x, 4.0)
    h = grounded_from_pairs(n, pairs.i, pairs.j, leader_links(x, x0, 4.0), dense=True)
    got = consensus_input(x, x0, np.zeros((n, 2, 1)), (pairs.i, pairs.j), p).error
    np.testing.assert_allclose(got, h @ (x - delta - x0), atol=1e-12)
    # at the slots the consensus input vanishes (the equilibrium moved to x0 + delta)
    at = consensus_input(x0 + delta, x0, np.zeros((n, 2, 1)), (pairs.i, pairs.j), p)
    assert np.abs(at.u_a).max() < 1e-12


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("followers.formation", "square", "followers.formation: got 'square'; expected one of"),
        ("followers.spacing", 0, "followers.spacing: got 0"),
        ("followers.offsets", [[1.0, 0.0]], "followers.offsets: got [[1.0, 0.0]]; expected a list"),
        ("followers.offsets", [[1.0]] * 4, "followers.offsets[0]: got [1.0]; expected a list of 2"),
        ("control.leader_repulsion", "yes", "control.leader_repulsion: got 'yes'; expected true"),
        ("workspace.walls", 1, "workspace.walls: got 1; expected true or false"),
    ],
)
def test_bad_formation_keys(paper, key, value, message):
    with pytest.raises(ScenarioError) as err:
        with_overrides(paper, {key: value})
    assert message in str(err.value)


def test_bad_formation_combinations(paper):
    grid = with_overrides(paper, {"followers.formation": "grid"})
    with pytest.raises(ScenarioError, match="followers.offsets: .*no offsets with formation"):
        with_overrides(grid, {"followers.offsets": [[1.0, 0.0]] * 4})
    with pytest.raises(ScenarioError, match="followers.spawn_box: .*no spawn_box with a formation"):
        with_overrides(grid, {"followers.spawn_box": [[0, 0], [8, 8]]})
    with pytest.raises(ScenarioError, match="followers.formation: got 'ring'; expected every slot"):
        initial_positions(with_overrides(paper, {"followers.formation": "ring"}))  # start (0, 0)
    with pytest.raises(ScenarioError, match="coincident slots"):
        initial_positions(
            with_overrides(
                paper,
                {"leader.start": [10.0, 5.0], "followers.offsets": [[1.0, 0.0]] * 2 + [[0, 1]] * 2},
            )
        )


@pytest.mark.parametrize("shape", ["grid", "ring", "wedge"])
def test_spawn_near_the_slots_seeded(paper, shape):
    sc = with_overrides(
        paper, {"leader.start": [35.0, 8.0], "followers.formation": shape, "followers.count": 9}
    )
    off = formation_offsets(shape, 9, 2, sc.followers.spacing)
    x = initial_positions(sc)
    gap = 0.2 * sc.followers.spacing
    assert np.abs(x - (np.array([35.0, 8.0]) + off)).max() <= gap
    assert pdist(x).min() >= sc.followers.spacing * (1 - 0.4 * np.sqrt(2)) - 1e-12
    assert np.array_equal(x, initial_positions(sc))
    other = initial_positions(with_overrides(sc, {"followers.seed": 9}))
    assert not np.array_equal(x, other)


def _params(ctrl: Controller, k: float, offsets: np.ndarray | None) -> Params:
    return Params(
        A=ctrl.A, B=ctrl.B, C=ctrl.C, D=ctrl.D, k=k, rho=1e6, d_b=1e-12, d_c=1.0, mu_b=1e-300,
        mu_c=1e-9, gamma=0.5, leader_gain=1.0, offsets=offsets,
    )  # fmt: skip


def test_formation_error_obeys_the_papers_error_dynamics_at_the_predicted_rate():
    """A fixed (complete, all pinned) graph, static leader, no repulsion: the formation error
    e = x - delta - x0 follows exactly the paper's trajectory x - x0 from the same e(0), and
    decays at the slowest closed-loop pole, max Re of s d(s) + k lambda n(s) = 0 over the
    eigenvalues lambda of H (1 and N + 1 here)."""
    ctrl = Controller([1.0], [0.0025, 0.1, 1.0])
    n = 6
    k = 0.1 * 40.0 / (n + 1)  # GM = 40: 10 % of k*; the lambda = 1 mode is the slow one
    delta = formation_offsets("ring", n, 2, 3.0)
    rng = np.random.default_rng(0)
    e0 = rng.normal(size=(n, 2))
    x0 = np.array([5.0, -2.0])
    form = State.pack(x0, x0 + delta + e0, nc=ctrl.order)
    paper = State.pack(x0, x0 + e0, nc=ctrl.order)
    pf, pp = _params(ctrl, k, delta), _params(ctrl, k, None)
    dt, steps = 0.01, 800
    norms = np.empty(steps)
    for step in range(steps):
        form = rk4_step(lambda t, s: rhs(t, s, pf, x0), 0.0, form, dt)
        paper = rk4_step(lambda t, s: rhs(t, s, pp, x0), 0.0, paper, dt)
        err = form.x - delta - x0
        np.testing.assert_allclose(err, paper.x - x0, atol=1e-9)
        norms[step] = np.linalg.norm(err)
    sigma = max(
        np.roots(
            np.polyadd(np.polymul([1.0, 0.0], ctrl.den), k * lam * np.asarray(ctrl.num))
        ).real.max()
        for lam in (1.0, n + 1.0)
    )
    assert sigma < 0
    rate = np.log(norms[-1] / norms[300]) / ((steps - 1 - 300) * dt)
    assert rate == pytest.approx(sigma, rel=0.05)
    assert norms[-1] < 1e-2 * norms[0]


@pytest.mark.slow
def test_swarm_at_reduced_size_crosses_the_field_and_arrives_without_collisions():
    """The built-in swarm with 40 followers (its own k, dt, C(s), rho and obstacles), started
    30 units closer and with a faster leader (a small grid lags far less: max (H^-1 1)_i is
    about 1.6 at 40 followers against 43 at 1000): the formation crosses the disks and
    arrives with 0 collisions, within the gain guard."""
    sc = with_overrides(
        load_scenario("swarm"),
        {
            "followers.count": 40,
            "leader.start": [100.0, 100.0],
            "leader.gain": 4.0,
            "sim.duration": 90.0,
        },
    )
    res = simulate(sc, record_every=100)
    s = res.summary
    assert s.gain_ok and s.worst_gain_ratio < 1
    assert s.arrived, s
    assert s.collisions == 0 and s.leader_collisions == 0
    assert s.min_obstacle_clearance > 0 and s.min_leader_distance > sc.sim.collision_distance
    # it crossed: the group started left of every obstacle and ends right of them
    xs = sc.workspace.centers[:, 0]
    assert res.positions[0, 1:, 0].max() < xs.min() < xs.max() < res.positions[-1, 1:, 0].min()
    assert s.final_tracking_error < sc.sim.arrival_radius
