"""Compiled kernels: cell list against brute force, fused RHS against the NumPy path, switch."""

from __future__ import annotations

import doctest
import os
import subprocess
import sys
import warnings
from pathlib import Path

import leadfollow.consensus.kernels as K  # numba is a runtime dependency: imported plainly
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.consensus.backend import kernels_for
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.laws import pair_repulsion_sum, pair_sum
from leadfollow.consensus.neighbors import candidate_pairs, radius_pairs, refresh_candidates
from leadfollow.consensus.numerics import COMPILED_MIN_AGENTS, TREE_OBSTACLES
from leadfollow.consensus.params import ProtocolParams
from leadfollow.sim.dynamics import State, rhs
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.integrator import rk4_step

# one worker compiles (or loads) the kernels for all of these tests
pytestmark = pytest.mark.xdist_group("numba")

ROOT = Path(__file__).resolve().parents[1]
BASE = dict(k=0.7, rho=4.0, d_b=2.0, d_c=1.5, mu_b=5.0, mu_c=4.0, gamma=0.3, leader_gain=1.2)
DENS = [(1.0, 1.0), (0.01, 0.2, 1.0), (1.0,)]  # controller orders 1, 2, 0


def brute_pairs(p: np.ndarray, r: float) -> tuple[set, set]:
    """(pairs certainly within r, pairs certainly beyond r); ties within 1e-9 are in neither."""
    if len(p) < 2:
        return set(), set()
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    iu, ju = np.triu_indices(len(p), 1)
    v = d2[iu, ju]
    tol = 1e-9 * max(1.0, r * r)
    inside = {(int(a), int(b)) for a, b, w in zip(iu, ju, v, strict=True) if w < r * r - tol}
    outside = {(int(a), int(b)) for a, b, w in zip(iu, ju, v, strict=True) if w > r * r + tol}
    return inside, outside


def check_pairs(i: np.ndarray, j: np.ndarray, p: np.ndarray, r: float) -> None:
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    inside, outside = brute_pairs(p, r)
    assert inside <= got
    assert not (got & outside)
    assert np.all(i < j)
    assert len(got) == len(i)
    assert i.dtype == np.intp and j.dtype == np.intp


@pytest.mark.slow
@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(0, 120),
    r=st.floats(0.05, 12.0),
    spread=st.sampled_from([1.0, 10.0, 1e3]),
    layout=st.sampled_from(["uniform", "clumped", "outlier", "line"]),
)
def test_cell_pairs_match_brute_force(seed, d, n, r, spread, layout):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-spread, spread, (n, d))
    if layout == "clumped" and n:  # many coincident and near-coincident points
        p[: n // 2] = p[0] + rng.normal(scale=1e-3, size=(n // 2, d)) * (rng.random() < 0.5)
    elif layout == "outlier" and n:  # a far point: the grid must be coarsened, stay exact
        p[-1] = 1e9
    elif layout == "line":  # all points on one axis: a 1-cell-thick grid
        p[:, 1:] = 0.0
    i, j = K.cell_pairs(p, r)
    check_pairs(i, j, p, r)
    i2, j2 = radius_pairs(p, r, method="cells")
    np.testing.assert_array_equal(i2, i)
    np.testing.assert_array_equal(j2, j)


def test_cell_pairs_on_a_lattice_hit_the_radius_exactly():
    # distances equal to r: both the cell list and the tree count them (<=)
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0), indexing="ij"), -1).reshape(-1, 2)
    i, j = radius_pairs(g, 1.0, method="cells")
    it, jt = radius_pairs(g, 1.0, method="tree")
    assert len(i) == 2 * 30 * 29
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == set(
        zip(it.tolist(), jt.tolist(), strict=True)
    )


def test_cell_pairs_are_deterministic_and_match_the_tree_at_scale():
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 200, (3000, 3))
    a = K.cell_pairs(p, 7.0)
    b = K.cell_pairs(p.copy(), 7.0)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    t = radius_pairs(p, 7.0, method="tree")
    assert set(zip(*map(np.ndarray.tolist, a), strict=True)) == set(
        zip(*map(np.ndarray.tolist, t), strict=True)
    )


def test_a_far_outlier_keeps_memory_linear():
    import tracemalloc

    rng = np.random.default_rng(6)
    p = rng.uniform(0, 300, (6000, 2))
    p[17] = [1e6, -1e6]  # a dense grid over the bounding box would have 3e10 cells
    tracemalloc.start()
    i, j = K.cell_pairs(p, 6.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 8 * 2**20
    t = radius_pairs(p, 6.0, method="tree")
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == set(
        zip(t.i.tolist(), t.j.tolist(), strict=True)
    )


def test_auto_method_switches_at_the_threshold():
    rng = np.random.default_rng(1)
    p = rng.uniform(0, 100, (COMPILED_MIN_AGENTS, 2))
    i, j = radius_pairs(p, 5.0)  # auto: cells here
    ic, jc = radius_pairs(p, 5.0, method="cells")
    np.testing.assert_array_equal(i, ic)
    np.testing.assert_array_equal(j, jc)
    small = p[: COMPILED_MIN_AGENTS - 1]
    it, jt = radius_pairs(small, 5.0, method="tree")
    ia, ja = radius_pairs(small, 5.0)  # auto: the tree below the threshold
    np.testing.assert_array_equal(ia, it)
    np.testing.assert_array_equal(ja, jt)
    assert kernels_for(COMPILED_MIN_AGENTS - 1) is None
    assert kernels_for(COMPILED_MIN_AGENTS) is K
    assert kernels_for(1, "numba") is K and kernels_for(10**7, "numpy") is None


def test_max_displacement_is_bitwise_the_numpy_one():
    rng = np.random.default_rng(2)
    for d in (2, 3):
        ref = rng.uniform(0, 50, (700, d))
        pts = ref + rng.normal(scale=0.3, size=ref.shape)
        cand = candidate_pairs(ref, 3.0, 1.0, method="tree")
        numpy_value = float(np.sqrt(((pts - ref) ** 2).sum(1).max()))
        assert cand.max_displacement(pts) == K.max_displacement(pts, ref)
        assert K.max_displacement(pts, ref) == pytest.approx(numpy_value, rel=1e-15)
        bad = pts.copy()
        bad[3, 0] = np.nan
        assert np.isnan(K.max_displacement(bad, ref))
        assert not cand.exact_for(bad, 3.0)  # NaN never passes the staleness test


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(2, 80),
    db_over_rho=st.sampled_from([0.5, 1.5]),
)
def test_edge_sums_equal_the_numpy_laws(seed, d, n, db_over_rho):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 8, (n, d))
    x[1] = x[0]  # coincident: no force, no NaN
    rho = 3.0
    d_b = db_over_rho * rho
    cand = candidate_pairs(x, rho, 1.5, method="tree")  # a superset: the kernel filters
    e, ub = K.edge_sums(x, cand.i, cand.j, rho, 2.0, d_b)
    i, j = radius_pairs(x, rho, method="tree")
    diff = x[i] - x[j]
    dist2 = (diff**2).sum(1)
    np.testing.assert_allclose(e, pair_sum(i, j, diff, n), rtol=1e-12, atol=1e-12)
    ref = pair_repulsion_sum(i, j, diff, dist2, 2.0, d_b, n)
    np.testing.assert_allclose(ub, ref, rtol=1e-12, atol=1e-9)
    assert np.all(np.isfinite(ub))


def make_params(
    d: int, m: int, den: tuple, measure: str, rng: np.random.Generator
) -> ProtocolParams:
    opts = dict(BASE, measure=measure)
    if m:
        opts.update(centers=rng.uniform(0, 10, (m, d)), radii=rng.uniform(0.2, 1.0, m))
    return ProtocolParams.from_transfer_function([1.0], list(den), **opts)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    n=st.integers(1, 60),
    m=st.sampled_from([0, 3, TREE_OBSTACLES + 8]),
    den=st.sampled_from(DENS),
    measure=st.sampled_from(["surface", "center"]),
)
def test_compiled_rhs_equals_numpy_rhs(seed, d, n, m, den, measure):
    rng = np.random.default_rng(seed)
    p = make_params(d, m, den, measure, rng)
    x = rng.uniform(0, 10, (n, d))
    if n >= 3:
        x[1] = x[0]  # coincident followers
    if m and n >= 3:
        x[2] = p.centers[0]  # at an obstacle's centre
    s = State.pack(rng.uniform(0, 10, d), x, rng.normal(size=(n, d, p.nc)))
    target = rng.uniform(0, 10, d)
    ref = rhs(0.0, s, p, target, backend="numpy")
    fresh = rhs(0.0, s, p, target, backend="numba")
    verlet = rhs(0.0, s, p, target, neighbors=candidate_pairs(x, p.rho, 0.5), backend="numba")
    stale = candidate_pairs(x + 3.0, p.rho, 0.5)  # too old: the kernel searches cells itself
    old = rhs(0.0, s, p, target, neighbors=stale, backend="numba")
    for got in (fresh, verlet, old):
        np.testing.assert_allclose(got.x0, ref.x0, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(got.x, ref.x, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(got.z, ref.z, rtol=1e-12, atol=1e-9)
    again = rhs(0.0, s.copy(), p, target, backend="numba")
    assert np.array_equal(again.flat, fresh.flat)  # bitwise deterministic


def test_rk4_trajectories_agree_and_repeat_bitwise():
    rng = np.random.default_rng(11)
    p = make_params(2, 3, DENS[1], "surface", rng)
    s0 = State.pack(np.array([5.0, 5.0]), rng.uniform(0, 10, (40, 2)), nc=p.nc)
    target = np.array([9.0, 9.0])

    def run(backend):
        s, cand = s0, None
        for _ in range(60):
            cand = refresh_candidates(cand, s.x, p.rho, 1.0)

            def f(t, y, c=cand):
                return rhs(t, y, p, target, neighbors=c, backend=backend)

            s = rk4_step(f, 0.0, s, 0.005)
        return s.flat

    a, b, ref = run("numba"), run("numba"), run("numpy")
    assert np.array_equal(a, b)
    np.testing.assert_allclose(a, ref, rtol=1e-9, atol=1e-9)


def test_auto_backend_uses_the_kernel_from_the_threshold():
    rng = np.random.default_rng(4)
    n = COMPILED_MIN_AGENTS
    p = make_params(2, 2, DENS[1], "surface", rng)
    side = 4.0 * np.sqrt(n)
    s = State.pack(np.full(2, side / 2), rng.uniform(0, side, (n, 2)), nc=p.nc)
    target = np.full(2, side)
    auto = rhs(0.0, s, p, target)
    assert np.array_equal(auto.flat, rhs(0.0, s, p, target, backend="numba").flat)
    ref = rhs(0.0, s, p, target, backend="numpy")
    np.testing.assert_allclose(auto.flat, ref.flat, rtol=1e-10, atol=1e-9)


def test_non_finite_positions_give_a_non_finite_derivative():
    rng = np.random.default_rng(3)
    p = make_params(2, 2, DENS[0], "surface", rng)
    x = rng.uniform(0, 10, (20, 2))
    cand = candidate_pairs(x, p.rho, 1.0)
    x[4, 1] = np.nan
    s = State.pack(np.zeros(2), x, nc=p.nc)
    for nb in (None, cand):
        ds = rhs(0.0, s, p, np.ones(2), neighbors=nb, backend="numba")
        assert not np.all(np.isfinite(ds.flat))
    with pytest.raises(ValueError, match="finite"):
        K.cell_pairs(x, 1.0)


def test_bad_backend():
    s = State.pack(np.zeros(2), np.ones((2, 2)), nc=1)
    p = make_params(2, 0, DENS[0], "surface", np.random.default_rng(0))
    with pytest.raises(ScenarioError, match="backend: got 'gpu'"):
        rhs(0.0, s, p, np.zeros(2), backend="gpu")
    with pytest.raises(ConsensusInputError, match="backend: got 'gpu'"):
        kernels_for(3, "gpu")
    with pytest.raises(ConsensusInputError, match="method: got 'grid'"):
        radius_pairs(np.zeros((3, 2)), 1.0, method="grid")
    with pytest.raises(ConsensusInputError, match="finite coordinates"):
        radius_pairs([[0.0, np.nan], [0.0, 0.0]], 1.0, method="cells")


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-W", "always", "-c", code],
        cwd=ROOT,
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )


@pytest.mark.slow
def test_results_repeat_bitwise_in_another_process():
    code = (
        "import numpy as np; from leadfollow.consensus import kernels as K\n"
        "x = np.random.default_rng(9).uniform(0, 60, (800, 2))\n"
        "i, j = K.cell_pairs(x, 6.0)\n"
        "e, u = K.edge_sums(x, i, j, 6.0, 80.0, 2.0)\n"
        "print(np.concatenate([e.ravel(), u.ravel(), i, j]).tobytes().hex())\n"
    )
    x = np.random.default_rng(9).uniform(0, 60, (800, 2))
    i, j = K.cell_pairs(x, 6.0)
    e, u = K.edge_sums(x, i, j, 6.0, 80.0, 2.0)
    here = np.concatenate([e.ravel(), u.ravel(), i, j]).tobytes().hex()
    assert _python(code).stdout.strip() == here


@pytest.mark.slow
def test_without_a_writable_cache_it_warns_once_and_still_runs():
    code = (
        "import numpy as np; import leadfollow.consensus.kernels as K\n"
        "print(K.max_displacement(np.zeros((2, 2)), np.ones((2, 2))))\n"
    )
    out = _python(
        code,
        NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator",
        NUMBA_CACHE_DIR=os.devnull + "/no-such-dir",
    )
    assert out.stdout.strip() == str(np.sqrt(2.0))
    assert out.stderr.count("RuntimeWarning: numba finds no writable cache directory") == 1


def test_doctests():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert doctest.testmod(K).failed == 0


def _cbf_params(safety: str) -> ProtocolParams:
    return ProtocolParams.from_transfer_function(
        [1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2,
        leader_gain=1.0, safety=safety,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("safety", "hold", "message"),
    [
        ("apf", np.zeros((2, 4)), "filter_hold: given; expected None without the CBF filter"),
        ("cbf", np.zeros((3, 4)), "filter_hold: got (3, 4); expected a C-contiguous (2, N)"),
        ("cbf", np.zeros((4, 2)).T, "expected a C-contiguous (2, N) array"),
        ("cbf", np.zeros((2, 4), dtype=np.int64), "expected a C-contiguous (2, N) array"),
        ("cbf", np.zeros(8), "filter_hold: got (8,)"),
    ],
)
def test_rate_constants_refuse_a_filter_hold_the_loop_cannot_read(safety, hold, message):
    """The compiled loop reads the held buffer unchecked: ``rate_constants`` checks it."""
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        K.rate_constants(_cbf_params(safety), 2, filter_hold=hold)
    held = K.rate_constants(_cbf_params("cbf"), 2, filter_hold=np.zeros((2, 4)))
    assert held.cbf_step and held.cbf_held.shape == (2, 4)
    assert not K.rate_constants(_cbf_params("cbf"), 2).cbf_step
