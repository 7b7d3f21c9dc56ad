"""Analysis that scales: sparse lambda_max, modal poles, the bounded switching bisection, the
gain guard before and during a run, the fast spawn and the ``swarm`` scenario."""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from _scenarios import contracting
from _strategies import connected_pinned
from hypothesis import event, example, given, settings
from hypothesis import strategies as st
from leadfollow.consensus import graph as graph_mod
from leadfollow.consensus import switching as switching_mod
from leadfollow.consensus.closed_loop import closed_loop_matrix, modal_poles
from leadfollow.consensus.gain import analyse, k_star
from leadfollow.consensus.graph import (
    disk_adjacency,
    extreme_eigenvalues,
    gershgorin_bound,
    graph_change_bound,
    grounded_from_pairs,
    grounded_laplacian,
    grounded_laplacian_sparse,
    lambda_max,
    sparse_adjacency,
    unpinned_components,
)
from leadfollow.consensus.switching import certified_gain, max_certified_k
from leadfollow.sim.analysis import analyse_scenario
from leadfollow.sim.cli import main
from leadfollow.sim.commands.gain_report import format_report
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.formations import formation_offsets
from leadfollow.sim.scenario import (
    initial_positions,
    load_scenario,
    with_overrides,
)
from leadfollow.sim.simulate import check_gain, simulate
from scipy import sparse
from scipy.optimize import linear_sum_assignment

PAPER_C = ([1.0], [0.0025, 0.1, 1.0])  # GM = 40
CONTROLLERS = [PAPER_C, ([1.0], [1.0, 2.0, 1.0]), ([0.1, 1.0], [1.0, 0.2, 1.0]), ([1], [1, 1])]


def _parts(A: np.ndarray):
    """(i, j, pinned) of a dense (N + 1)-node adjacency, 0-based follower pairs."""
    i, j = np.nonzero(np.triu(A[1:, 1:], 1))
    return i, j, A[0, 1:] > 0


def _same_multiset(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between matched elements of two complex multisets."""
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


# -- sparse spectrum against dense --------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(A=connected_pinned(max_followers=25), drop=st.integers(0, 3))
@example(A=np.array([[0, 1, 1, 1], [1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], float), drop=3)
def test_sparse_lambda_max_agrees_with_dense(A, drop):
    A = A.copy()
    n = A.shape[0] - 1
    for v in range(1, min(drop, n) + 1):  # unpin some followers (may disconnect: H singular)
        A[0, v] = A[v, 0] = 0.0
    H = grounded_laplacian(A)
    eig = np.linalg.eigvalsh(H)
    i, j, pin = _parts(A)
    Hs = grounded_from_pairs(n, i, j, pin)
    assert np.array_equal(Hs.toarray(), H)
    assert np.array_equal(grounded_laplacian_sparse(sparse.csr_array(A)).toarray(), H)
    assert np.array_equal(sparse_adjacency(n, i, j, pin).toarray(), A)
    assert unpinned_components(sparse.csr_array(A)) == unpinned_components(A)
    g = gershgorin_bound(n, i, j, pin)
    assert g == pytest.approx(np.abs(H).sum(axis=1).max()) and g >= eig[-1] - 1e-9
    singular = bool(unpinned_components(A))
    e = extreme_eigenvalues(Hs, dense_limit=1, singular=singular)  # force the sparse solvers
    assert e.lambda_max == pytest.approx(eig[-1], rel=1e-8, abs=1e-9)
    assert e.lambda_min == pytest.approx(max(eig[0], 0.0), rel=1e-6, abs=1e-8)
    assert e.gershgorin == pytest.approx(g)
    if g == 0.0:  # H = 0 (no edge, nobody pinned): Lanczos has nothing to find, the bound 0 is it
        event("H = 0")
        assert e.lambda_max == 0.0
    else:
        if n > 2:
            assert e.method == "lanczos"
        assert e.residual < 1e-6 * max(1.0, g)
    assert lambda_max(Hs) == pytest.approx(eig[-1], rel=1e-10)


def _rho_graph(n: int, seed: int) -> tuple[sparse.csr_array, np.ndarray]:
    """H of a random connected rho-disk graph (rho 6) of ``n`` followers around a leader at
    the middle, and its eigenvalues."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, math.sqrt(n) * 2.5, (n, 2))
    A = disk_adjacency(np.vstack([x.mean(axis=0), x]), 6.0)
    assert not unpinned_components(A), "seed gives a split graph"
    H = grounded_laplacian_sparse(sparse.csr_array(A))
    return H, np.linalg.eigvalsh(H.toarray())


@pytest.mark.parametrize("n, seed", [(400, 1), (1500, 2)])
def test_multigrid_lambda_min_is_the_smallest_eigenvalue(n, seed):
    """LOBPCG with the multigrid preconditioner, and its shift-invert fallback, both find the
    smallest eigenvalue of a rho-graph's H (to 1e-9 of the dense one, which is ~1e-3 here)."""
    H, eig = _rho_graph(n, seed)
    e = extreme_eigenvalues(H)
    assert e.method == "lanczos"
    assert e.lambda_min == pytest.approx(eig[0], rel=1e-9)
    assert e.lambda_max == pytest.approx(eig[-1], rel=1e-9)

    def stalled(h, x, **kwargs):  # LOBPCG returning a vector that is not an eigenvector
        return np.array([0.5]), x

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(graph_mod, "lobpcg", stalled)
        fallback = extreme_eigenvalues(H)
        assert fallback.lambda_min == pytest.approx(eig[0], rel=1e-9) and fallback.lambda_min_exact
    assert e.lambda_min_exact and not extreme_eigenvalues(H, smallest=False).lambda_min_exact


def test_a_failed_lambda_min_is_reported_as_a_bound(monkeypatch):
    """When both sparse solves for lambda_min fail, 0 is reported as the lower bound it is, and
    the observer's rate is flagged inexact (not "exact" with rate 0), through admission too."""
    from leadfollow.consensus import leader_info as LI

    H, _ = _rho_graph(400, 1)

    def stalled(h, x, **kwargs):
        return np.array([0.5]), x

    def no_factor(*args, **kwargs):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(graph_mod, "lobpcg", stalled)
    monkeypatch.setattr(graph_mod, "splu", no_factor)
    e = extreme_eigenvalues(H)
    assert (e.lambda_min, e.lambda_min_exact, e.exact) == (0.0, False, True)
    rep = analyse(PAPER_C, sparse_adjacency(400, *_pairs_of(H), _pins_of(H)), 1.0, switching=False)
    assert rep.lambda_min == 0.0 and not rep.lambda_min_exact and not rep.spectrum.lambda_min_exact
    obs = LI.observer_analysis(400, _pairs_of(H), _pins_of(H), 2.0, spectrum=rep.spectrum)
    own = LI.observer_analysis(400, _pairs_of(H), _pins_of(H), 2.0)
    assert obs == own and obs.rate == 0.0 and not obs.rate_exact


def _pairs_of(H):
    """The follower pairs of a grounded Laplacian's off-diagonal entries."""
    c = sparse.triu(sparse.csr_array(H), k=1).tocoo()
    return c.row.astype(np.intp), c.col.astype(np.intp)


def _pins_of(H):
    """Which followers are pinned: a diagonal above the follower degree."""
    h = sparse.csr_array(H)
    deg = np.asarray(abs(h).sum(axis=1)).ravel() - h.diagonal()
    return h.diagonal() - deg > 0.5


@settings(max_examples=40, deadline=None)
@given(
    A=connected_pinned(max_followers=12),
    flips=st.lists(st.tuples(st.integers(0, 12), st.integers(0, 12)), max_size=4),
)
def test_graph_change_bound_is_a_weyl_bound(A, flips):
    n = A.shape[0] - 1
    B = A.copy()
    for a, b in flips:
        a, b = a % (n + 1), b % (n + 1)
        if a != b:
            B[a, b] = B[b, a] = 1.0 - B[a, b]
    d = graph_change_bound(n, _parts(A), _parts(B))
    assert np.linalg.norm(grounded_laplacian(B) - grounded_laplacian(A), 2) <= d + 1e-9
    assert lambda_max(grounded_laplacian(B)) <= lambda_max(grounded_laplacian(A)) + d + 1e-9


@settings(max_examples=40, deadline=None)
@given(
    A=connected_pinned(max_followers=10),
    ci=st.integers(0, len(CONTROLLERS) - 1),
    k=st.floats(0.01, 5.0),
)
def test_modal_poles_are_the_closed_loop_eigenvalues(A, ci, k):
    c = CONTROLLERS[ci]
    H = grounded_laplacian(A)
    dense = np.linalg.eigvals(closed_loop_matrix(c, H, k))
    modal = modal_poles(c, k, np.linalg.eigvalsh(H)).ravel()
    assert modal.shape == dense.shape
    scale = max(1.0, float(np.abs(dense).max()))
    assert _same_multiset(modal, dense) < 1e-6 * scale


@settings(max_examples=30, deadline=None)
@given(A=connected_pinned(max_followers=20), k=st.floats(0.05, 3.0))
def test_sparse_analysis_matches_dense(A, k):
    dense = analyse(PAPER_C, A, k, switching=False)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(graph_mod, "DENSE_LIMIT", 1)
        big = analyse(PAPER_C, sparse.csr_array(A), k, switching=False)
    assert big.k_star == pytest.approx(dense.k_star, rel=1e-8)
    assert big.lambda_max == pytest.approx(dense.lambda_max, rel=1e-8)
    assert big.closed_loop_stable == dense.closed_loop_stable  # one stable interval: exact
    assert big.unpinned == dense.unpinned and big.k_ok == dense.k_ok
    H = grounded_laplacian(A)
    assert k_star(PAPER_C, sparse.csr_array(H)) == pytest.approx(k_star(PAPER_C, H), rel=1e-10)


# -- the switching bisection --------------------------------------------------------------
@pytest.fixture
def count_solves(monkeypatch):
    calls = []
    orig = switching_mod._LMI.solve

    def solve(self, k):
        calls.append(k)
        return orig(self, k)

    monkeypatch.setattr(switching_mod._LMI, "solve", solve)
    return calls


@pytest.mark.parametrize("n", [1000, 3000, 10_000])
@pytest.mark.parametrize("tol", [1e-3, 1e-6])
def test_bisection_is_logarithmic_when_nothing_is_certified(count_solves, n, tol):
    upper = 40.0 / (n + 1)  # GM / lambda_hi for the paper's C(s)
    r = certified_gain(PAPER_C, n, tol, k_max=upper)
    assert not r.certified and r.k == 0.0
    assert r.solves == len(count_solves) <= math.ceil(math.log2(1 / tol)) + 1
    assert min(count_solves) >= r.k_floor / 2 and r.k_floor == pytest.approx(tol * upper)
    assert "nothing certified" in r.reason and f"N = {n}" in r.reason


@pytest.mark.parametrize("tol", [1e-2, 1e-3, 1e-4])
def test_bisection_is_logarithmic_when_certified(count_solves, tol):
    r = certified_gain(PAPER_C, 4, tol, k_max=8.0)
    assert r.certified and r.solves == len(count_solves) <= 2 * math.ceil(math.log2(1 / tol)) + 2
    assert certified_gain(PAPER_C, 4, tol, k_max=8.0).k == r.k  # deterministic
    assert switching_mod.certify(PAPER_C, r.k, 4).feasible
    assert not switching_mod.certify(PAPER_C, r.k * (1 + 2 * tol), 4).feasible


def test_bisection_without_upper_end_doubles_or_halves(count_solves):
    c = ([1], [1, 1])  # GM = inf: the upper end is found by doubling / halving from 1
    r = certified_gain(c, 3)
    assert r.certified and r.solves == len(count_solves) <= 2 * 10 + 2
    assert switching_mod.certify(c, r.k, 3).feasible
    assert max_certified_k(c, 3) == r.k == certified_gain(c, 3, k_max=math.inf).k
    r2 = analyse(
        ([1], [1, 2, 1]), graph_mod.adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)]), 0.1
    )
    assert r2.k_certified_switching == pytest.approx(0.4 * 639 / 2048)  # bisection from GM/2


def test_analysis_says_when_nothing_is_certified():
    sc = with_overrides(load_scenario("swarm"), {"followers.count": 1000})
    a = analyse_scenario(sc)
    assert a.report.k_certified_switching == 0.0 and not a.spectrum_complete
    assert a.report.lambda_method == "lanczos"
    text = format_report(a)
    assert "NOTHING certified at N = 1000" in text
    assert "extremes only" in text and "exact to" in text and "Gershgorin bound" in text


# -- the paper numbers ---------------------------------------------------------------------
def test_paper_numbers_unchanged(paper):
    a = analyse_scenario(paper)
    r = a.report
    assert r.gain_margin == 40.0 and r.k_star == pytest.approx(8.0, rel=1e-12)
    assert r.k_star_all_graphs == 8.0 and r.lambda_method == "dense"
    assert r.k_certified_switching == 2.49609375  # the bisection's k, exactly as before
    text = format_report(a)
    assert "k* this graph  8 = GM / lambda_max (exact)" in text
    assert "k switching    2.49609 certified" in text
    assert "eig H = 0.657077, 2.52932, 4.81361, 5" in text


# -- the gain guard ------------------------------------------------------------------------


def test_runtime_guard_stops_on_a_denser_graph():
    sc = contracting(4.5, 2.0)
    g = check_gain(sc, switching=False)
    assert g.ok and g.k < g.k_star and g.k > g.k_star_all_graphs  # fine on the initial graph
    with pytest.raises(SimulationError, match=r"t = 0\.\d+ s: .* k\* = GM/lambda_max = 4\.4"):
        simulate(sc)


def test_runtime_guard_records_with_allow_unstable_gain():
    sc = contracting(4.5, 0.16)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(sc, allow_unstable_gain=True)
    s = res.summary
    assert s.steps == 16 and s.gain_ok
    assert s.worst_gain_ratio >= 1 and 0 < s.worst_gain_time <= 0.16
    assert any("unstable when frozen" in str(w.message) for w in caught)


def test_runtime_guard_ratio_is_the_worst_visited_graph():
    k = 1.0
    res = simulate(contracting(k, 3.0))
    s = res.summary
    lams = [lambda_max(grounded_laplacian(graph_mod.disk_adjacency(p, 6.0))) for p in res.positions]
    ratios = k * np.asarray(lams) / 40.0
    assert 0 < s.worst_gain_ratio < 1  # every visited frozen graph stable
    assert s.worst_gain_ratio == pytest.approx(ratios.max(), rel=1e-9)  # exact for N <= 64
    assert s.worst_gain_time == pytest.approx(res.t[int(np.argmax(ratios))])
    assert ratios.max() > ratios[0]  # the graph got denser than the initial one
    assert s.analysis_seconds > 0


def test_initial_graph_refusals(paper, tmp_path, capsys):
    with pytest.raises(ScenarioError, match=r"control\.k: got 9\.0.*k\* = 8 "):
        simulate(with_overrides(paper, {"control.k": 9.0}))
    # k = 4 is above GM/(N+1) = 40/13 for 12 followers but below k* of the initial graph
    assert check_gain(contracting(4.0, 1.0), switching=False).ok
    far = paper.to_dict()
    far["followers"] = {"count": 2, "positions": [[30.0, 5.0], [30.0, 9.0]]}
    f = tmp_path / "far.toml"
    from leadfollow.sim.scenario import dumps_toml

    f.write_text(dumps_toml(far))
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "followers: got 2" in err and "followers 1, 2 have no path to the leader" in err


# -- spawn and the swarm scenario -----------------------------------------------------------
def _reference_spawn(sc) -> np.ndarray:
    """The one-by-one sequential rejection the vectorised spawn must reproduce."""
    fol = sc.followers
    lo, hi = (np.asarray(v, dtype=float) for v in fol.spawn_region())
    rng = np.random.default_rng(fol.seed)
    ws = sc.workspace
    chosen = np.asarray(sc.leader.start, dtype=float)[None, :]  # the leader's start counts
    min_sep = sc.control.d_b / 2 if fol.min_separation is None else fol.min_separation
    batch = max(64, 4 * fol.count)
    while len(chosen) < fol.count + 1:
        cand = rng.uniform(lo, hi, size=(batch, sc.dim))
        cand = cand[ws.clearance(cand) > 0] if ws.n_obstacles else cand
        for q in cand:
            if len(chosen) == fol.count + 1:
                break
            if np.min(np.sum((chosen - q) ** 2, axis=1)) >= min_sep**2:
                chosen = np.vstack([chosen, q])
    return chosen[1:]


@pytest.mark.parametrize(
    ("count", "seed", "sep", "box"),
    [(4, 3, None, 8.0), (60, 1, 1.5, 20.0), (150, 7, 1.0, 20.0), (300, 2, 0.8, 18.0)],
)
def test_spawn_is_the_sequential_rejection(paper, count, seed, sep, box):
    sc = with_overrides(
        paper,
        {
            "followers.count": count,
            "followers.seed": seed,
            "followers.min_separation": sep,
            "followers.spawn_box": [[0.0, 0.0], [box, box]],
        },
    )
    x = initial_positions(sc)
    assert np.array_equal(x, _reference_spawn(sc))
    assert np.array_equal(x, initial_positions(sc))


def test_swarm_spawn_scales_with_followers():
    """The swarm is a grid formation: followers start near their slots around the leader,
    the formation's radius grows like sqrt(N), and a formation too large for the workspace
    (or reaching into the obstacles) is refused naming the follower."""
    base = load_scenario("swarm")
    start = np.asarray(base.leader.start)
    radii = []
    for n in (100, 1000):
        sc = with_overrides(base, {"followers.count": n})
        x = initial_positions(sc)
        slots = start + formation_offsets("grid", n, 2, sc.followers.spacing)
        assert np.abs(x - slots).max() <= 0.2 * sc.followers.spacing
        radii.append(np.linalg.norm(x - start, axis=1).max())
        from scipy.spatial import cKDTree

        assert cKDTree(x).query(x, k=2)[0][:, 1].min() >= 0.4 * sc.followers.spacing
    assert radii[1] / radii[0] == pytest.approx(np.sqrt(10), rel=0.1)


def test_swarm_formation_must_fit_the_workspace():
    with pytest.raises(ScenarioError, match=r"followers\.formation: .*every slot start inside"):
        initial_positions(with_overrides(load_scenario("swarm"), {"followers.count": 40_000}))


def test_gain_cli_followers_for_a_scenario(capsys):
    assert main(["gain", "swarm", "--followers", "1000", "--no-switching", "--json"]) == 0
    import json

    d = json.loads(capsys.readouterr().out)
    assert d["n_followers"] == 1000 and d["k_ok"] is True
    assert d["lambda_method"] == "lanczos" and d["spectrum_complete"] is False
    assert d["lambda_max"] <= d["lambda_gershgorin"] and len(d["eigenvalues"]) == 2


def test_runtime_guard_bounds_every_visited_graph_of_a_large_run():
    sc = with_overrides(
        load_scenario("swarm"),
        {"followers.count": 100, "sim.duration": 0.5},
    )
    res = simulate(sc)
    k, rho = sc.control.k, sc.control.rho
    exact = [
        k * lambda_max(grounded_laplacian(graph_mod.disk_adjacency(p, rho))) / res.gain.gain_margin
        for p in res.positions
    ]
    assert max(exact) <= res.summary.worst_gain_ratio < 1  # an upper bound above 64 followers


def test_swarm10k_passes_every_static_check_and_its_dt_follows_the_guard(capsys):
    """The 10 000-follower swarm: its formation fits, k is inside k* of the initial graph and
    dt = 0.01 is within the dt check because the runtime guard bounds lambda_max(H(t)) by
    GM/k; with the guard off (--allow-unstable-gain) every graph on N followers is covered,
    which dt = 0.01 is not."""
    assert main(["scenario", "check", "swarm10k"]) == 0
    out = capsys.readouterr().out
    assert "10000 followers" in out and "dt         ok: dt = 0.01 s" in out
    with pytest.raises(ScenarioError) as info:
        simulate(load_scenario("swarm10k"), allow_unstable_gain=True)
    msg = str(info.value)
    assert msg.startswith("sim.dt: got 0.01; expected at most") and "guard is off" in msg


def test_the_benchmark_layout_rule_is_swarm10k(tmp_path, monkeypatch):
    """benchmarks/e2e_scaling.py lays out 100 000 followers by the rule that gives swarm10k at
    10 000: the same rule reproduces the built-in exactly, and at 100 000 the formation fits
    (every slot inside the box, off the obstacles, clear of the obstacle columns)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "e2e_scaling.py"
    spec = importlib.util.spec_from_file_location("e2e_scaling", path)
    e2e = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "e2e_scaling", e2e)  # (its dataclasses look it up)
    spec.loader.exec_module(e2e)
    same = load_scenario(e2e.scaled_swarm(10_000, tmp_path / "a.toml")).to_dict()
    built = load_scenario("swarm10k").to_dict()
    for key in ("name", "description"):
        del same[key], built[key]
    assert same == built
    big = load_scenario(e2e.scaled_swarm(100_000, tmp_path / "b.toml"))
    x = initial_positions(big)
    assert x.shape == (100_000, 2) and big.workspace.clearance(x).min() > 20
