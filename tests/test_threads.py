"""The threaded passes (issue 21): any thread count gives the same bits, and the per-follower
rows and obstacle lists give the serial pair pass's and the dense obstacle loop's sums."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from leadfollow.consensus.adjacency import (
    build_adjacency,
    clearance_pairs,
    csr_rows,
    near_rows,
    neighbour_csr,
    obstacle_lists,
)
from leadfollow.consensus.cbf import CBFParams, filter_kernel, filter_rows
from leadfollow.consensus.jit import set_threads
from leadfollow.consensus.kernels import (
    closed_loop_into,
    filter_reach,
    obstacle_reach2,
    rate_constants,
)
from leadfollow.consensus.neighbors import candidate_pairs
from leadfollow.consensus.params import ProtocolParams

LEADFOLLOW = str(Path(sys.executable).with_name("leadfollow"))


def _params(dim: int, centers: np.ndarray, radii: np.ndarray, **safety) -> ProtocolParams:
    return ProtocolParams.from_transfer_function(
        [1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2,
        leader_gain=1.0, centers=centers, radii=radii, **safety,
    )  # fmt: skip


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rows_and_indexed_obstacles_equal_the_serial_dense_rate_bit_for_bit(dim, seed):
    rng = np.random.default_rng(seed)
    n, m = 300, 120
    x = rng.uniform(0.0, 40.0, (n, dim))
    centers = rng.uniform(0.0, 40.0, (m, dim))
    radii = rng.uniform(0.2, 1.5, m)
    p = _params(dim, centers, radii)
    c = rate_constants(p, dim)
    cand = candidate_pairs(x, 6.0, 1.0)
    xt = np.ascontiguousarray(x.T)
    zt = np.ascontiguousarray(rng.normal(size=(1, dim, n)))
    x0, target = rng.uniform(0.0, 40.0, dim), rng.uniform(0.0, 40.0, dim)
    outs = []
    for adj in (None, build_adjacency(cand.i, cand.j, xt, c.centers, c.radii, c.reach2, 0.5)):
        out = (np.empty((dim, n)), np.empty((1, dim, n)), np.empty(dim))
        closed_loop_into(xt, x0, zt, cand.i, cand.j, target, c, out, adjacency=adj)
        outs.append(out)
    for a, b in zip(*outs, strict=True):
        assert np.array_equal(a, b)
    assert np.abs(outs[0][0]).max() > 0.0


SAFETY = [
    {"safety": "cbf"},
    {"safety": "apf+cbf", "max_speed": 4.0, "walls": np.array([[-1.0] * 3, [41.0] * 3])},
    {"safety": "cbf", "cbf_alpha": 50.0, "cbf_radius": 3.0, "safety_distance": 0.5},
    {"safety": "cbf", "max_speed": 1.0},  # pair reach 3.15 (2-D): the filter's rows cut
]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("case", range(len(SAFETY)))
def test_threaded_cbf_filter_equals_the_serial_pair_filter_bit_for_bit(dim, case):
    """The filter over the rows and obstacle lists (built before a move of at most the margin)
    gives the pair filter's velocities and counts, on 1 and on 2 threads, and so do the rows
    cut to the filter's pair reach; many agents bound."""
    rng = np.random.default_rng(10 * case + dim)
    n, m = 400, 150
    x = rng.uniform(0.0, 40.0, (n, dim))
    centers = rng.uniform(0.0, 40.0, (m, dim))
    radii = rng.uniform(0.2, 1.5, m)
    kw = dict(SAFETY[case])
    if "walls" in kw:
        kw["walls"] = kw["walls"][:, :dim]
    c = rate_constants(_params(dim, centers, radii, **kw), dim)
    cand = candidate_pairs(x, 6.0, 1.0)
    step = rng.normal(size=x.shape)
    moved = x + rng.uniform(0.0, 0.5, (n, 1)) * step / np.linalg.norm(step, axis=1)[:, None]
    xt = np.ascontiguousarray(moved.T)
    zt = np.ascontiguousarray(rng.normal(scale=20.0, size=(1, dim, n)))  # fast: many bound
    x0, target = rng.uniform(0.0, 40.0, dim), rng.uniform(0.0, 40.0, dim)
    reach2 = obstacle_reach2(c)
    x_ref = np.ascontiguousarray(x.T)
    adj = build_adjacency(cand.i, cand.j, x_ref, c.centers, c.radii, reach2, 0.5)
    cut = build_adjacency(cand.i, cand.j, x_ref, c.centers, c.radii, reach2, 0.5, filter_reach(c))
    assert cut.fptr.shape == (n + 1,) and adj.fptr.shape == (0,)
    assert (cut.fnbr.size < cut.nbr.size) == (filter_reach(c) < 6.0)
    outs, stats = [], []
    before = set_threads(None)  # the count in use, restored after each run
    for a, threads in ((None, 1), (adj, 1), (adj, 2), (cut, 1), (cut, 2)):
        set_threads(threads)
        try:
            c.cbf_stats[:] = 0.0
            out = (np.empty((dim, n)), np.empty((1, dim, n)), np.empty(dim))
            closed_loop_into(xt, x0, zt, cand.i, cand.j, target, c, out, adjacency=a)
        finally:
            set_threads(before)
        outs.append(out)
        stats.append(c.cbf_stats.copy())
    for other, st in zip(outs[1:], stats[1:], strict=True):
        for a, b in zip(outs[0], other, strict=True):
            assert np.array_equal(a, b)
        assert np.array_equal(st, stats[0])
    assert np.isfinite(outs[0][0]).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_filter_rows_equals_filter_kernel_with_many_agents_bound(dim):
    """``cbf.filter_rows`` (threaded, indexed obstacles) against ``cbf.filter_kernel`` (every
    obstacle, one thread): the same velocities, statuses, active counts and violations."""
    rng = np.random.default_rng(dim)
    n, m = 700, 200
    xt = rng.uniform(0.0, 40.0, (dim, n))
    ut = rng.normal(scale=5.0, size=(dim, n))
    centers = rng.uniform(0.0, 40.0, (m, dim))
    radii = rng.uniform(0.2, 1.5, m)
    prm = CBFParams(safety_distance=1.0, alpha=2.0, radius=4.0, max_speed=6.0).pack()
    cand = candidate_pairs(xt.T, 4.0, 0.5)
    ptr, nbr = neighbour_csr(cand.i, cand.j, n)
    optr, oidx = obstacle_lists(xt, centers, (4.0 + radii) ** 2, 0.0)
    x0, u0 = rng.uniform(0.0, 40.0, dim), rng.normal(size=dim)
    wlo, whi = np.full(dim, -2.0), np.full(dim, 42.0)
    res = []
    before = set_threads(None)
    for threads in (None, 1, 2):
        out = (np.empty((dim, n)), np.empty(n, np.int8), np.empty(n, np.int64), np.empty(n))
        if threads is None:
            bad = filter_kernel(xt, ut, ptr, nbr, x0, u0, centers, radii, wlo, whi, prm, *out)
        else:
            set_threads(threads)
            try:
                u_in = ut.copy()  # in place, as the compiled loop calls it
                bad = filter_rows(xt, u_in, ptr, nbr, optr, oidx, x0, u0, centers, radii, wlo,
                                  whi, prm, u_in, *out[1:], np.zeros((0,) * dim))  # fmt: skip
                out = (u_in, *out[1:])
            finally:
                set_threads(before)
        res.append((bad, *out))
    for other in res[1:]:
        assert other[0] == res[0][0]
        for a, b in zip(res[0][1:], other[1:], strict=True):
            assert np.array_equal(a, b)
    assert (res[0][3] > 0).sum() > n // 5  # many agents have active rows
    assert res[0][0] > 0  # and some relaxed


def test_obstacle_lists_hold_every_obstacle_within_reach_after_a_move_of_margin():
    rng = np.random.default_rng(5)
    for dim in (2, 3):
        x = rng.uniform(0.0, 30.0, (dim, 500))
        centers = rng.uniform(0.0, 30.0, (200, dim))
        reach2 = rng.uniform(0.5, 3.0, 200) ** 2
        optr, oidx = obstacle_lists(x, centers, reach2, 0.5)
        step = rng.normal(size=x.shape)
        moved = x + 0.5 * step / np.linalg.norm(step, axis=0)  # every follower 0.5 away
        d2 = ((moved.T[:, None, :] - centers[None]) ** 2).sum(-1)
        for p in range(x.shape[1]):
            row = oidx[optr[p] : optr[p + 1]]
            assert np.all(np.diff(row) > 0)  # ascending: the dense loop's order
            assert set(np.flatnonzero(d2[p] <= reach2)) <= set(row.tolist())


def test_clearance_pairs_hold_the_exact_clearance_after_every_follower_moved():
    rng = np.random.default_rng(9)
    for dim in (2, 3):
        for trial in range(5):
            x = rng.uniform(-50.0, 80.0, (dim, 400))  # many far from every obstacle
            centers = rng.uniform(0.0, 30.0, (150, dim))
            radii = rng.uniform(0.1, 2.0, 150)
            fol, obs = clearance_pairs(x, centers, radii, 0.5)
            step = rng.normal(size=x.shape)
            moved = x + rng.uniform(0, 0.5, x.shape[1]) * step / np.linalg.norm(step, axis=0)
            surf = np.sqrt(((moved.T[:, None, :] - centers[None]) ** 2).sum(-1)) - radii
            assert surf[fol, obs].min() == surf.min(), trial
            assert len(fol) < 50  # a few pairs, not N M


@pytest.mark.parametrize("dim", [2, 3])
def test_near_rows_keep_each_rows_candidates_within_the_radius_in_order(dim):
    rng = np.random.default_rng(dim)
    x = rng.uniform(0.0, 20.0, (300, dim))
    cand = candidate_pairs(x, 6.0, 1.0)
    ptr, nbr = csr_rows(cand.i, cand.j, len(x))
    fptr, fnbr = near_rows(ptr, nbr, np.ascontiguousarray(x.T), 3.0)
    for p in range(len(x)):
        row = nbr[ptr[p] : ptr[p + 1]]
        near = row[np.linalg.norm(x[row] - x[p], axis=1) <= 3.0]
        assert fnbr[fptr[p] : fptr[p + 1]].tolist() == near.tolist()
    assert 0 < fnbr.size < nbr.size


def test_csr_rows_list_each_followers_pairs_in_the_pair_lists_order():
    ci, cj = np.array([0, 2, 1, 0]), np.array([1, 0, 2, 3])
    ptr, nbr = csr_rows(ci, cj, 4)
    assert [nbr[ptr[p] : ptr[p + 1]].tolist() for p in range(4)] == [[1, 2, 3], [0, 2], [0, 1], [0]]


def _positions(tmp: Path, threads: int) -> np.ndarray:
    out = tmp / f"t{threads}"
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    cmd = [LEADFOLLOW, "simulate", "swarm10k", "--followers", "5000", "--duration", "1"]
    cmd += ["--threads", str(threads), "--no-figures", "--json", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["collisions"] == 0
    return np.load(out / "positions.npy")


def test_one_and_two_threads_give_bit_identical_swarm_positions(tmp_path):
    one, two = _positions(tmp_path, 1), _positions(tmp_path, 2)
    assert one.shape[1] == 5001 and np.array_equal(one, two)  # (threaded RK4 passes too)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "paper", "--threads", "3"], "threads: got 3; expected an integer from 1"),
        (["sweep", "paper", "--set", "control.k=1,2", "--threads", "3"], "threads: got 3"),
        (["simulate", "paper", "--threads", "0"], "--threads: got '0'"),
    ],
)
def test_a_thread_count_numba_cannot_use_is_refused_with_one_line(tmp_path, argv, message):
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    proc = subprocess.run(
        [LEADFOLLOW, *argv, "--out", str(tmp_path / "o")], capture_output=True, text=True,
        env=env, check=False,
    )  # fmt: skip
    assert proc.returncode == 2 and message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stdout == ""
