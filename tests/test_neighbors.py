"""Sparse radius graphs: pairs against an O(N^2) reference, adjacency, reachability, Verlet."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.neighbors import (
    adjacency,
    candidate_pairs,
    degrees,
    edge_count,
    graph_stats,
    leader_links,
    leader_reachable,
    n_reachable,
    radius_pairs,
    refresh_candidates,
)
from scipy.sparse import csgraph


def brute_pairs(p: np.ndarray, r: float) -> tuple[set, set]:
    """(pairs certainly within r, pairs certainly beyond r); ties within 1e-9 are in neither."""
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    iu, ju = np.triu_indices(len(p), 1)
    v = d2[iu, ju]
    inside = {(int(a), int(b)) for a, b, w in zip(iu, ju, v, strict=True) if w < r * r - 1e-9}
    outside = {(int(a), int(b)) for a, b, w in zip(iu, ju, v, strict=True) if w > r * r + 1e-9}
    return inside, outside


points_st = st.integers(2, 3).flatmap(
    lambda d: st.lists(
        st.lists(st.floats(-10, 10, allow_nan=False), min_size=d, max_size=d),
        min_size=0,
        max_size=40,
    )
)


@settings(max_examples=60, deadline=None)
@given(pts=points_st, r=st.floats(0.1, 8.0))
def test_radius_pairs_match_brute_force(pts, r):
    p = np.array(pts, dtype=float).reshape(len(pts), -1) if pts else np.zeros((0, 2))
    i, j = radius_pairs(p, r)
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    inside, outside = brute_pairs(p, r)
    assert inside <= got
    assert not (got & outside)
    assert np.all(i < j)
    assert len(got) == len(i)  # no duplicates
    assert i.dtype == np.intp and j.dtype == np.intp


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), d=st.sampled_from([2, 3]), n=st.integers(1, 50))
def test_adjacency_symmetric_zero_diagonal_matches_dense(seed, d, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 10, (n, d))
    r = 3.0
    a = adjacency(radius_pairs(p, r), n)
    assert a.shape == (n, n)
    assert (a != a.T).nnz == 0
    assert np.all(a.diagonal() == 0)
    dense = (((p[:, None] - p[None]) ** 2).sum(-1) <= r * r).astype(int)
    np.fill_diagonal(dense, 0)
    np.testing.assert_array_equal(a.toarray(), dense)
    assert edge_count(a) == dense.sum() // 2
    np.testing.assert_array_equal(degrees(a), dense.sum(1))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), d=st.sampled_from([2, 3]), n=st.integers(1, 40))
def test_reachability_matches_dense_components(seed, d, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 12, (n, d))
    x0 = rng.uniform(0, 12, d)
    a = adjacency(radius_pairs(p, 2.5), n)
    mask = leader_links(p, x0, 2.5)
    np.testing.assert_array_equal(mask, np.linalg.norm(p - x0, axis=1) <= 2.5)
    # reference: components of the (N+1)-node graph with the leader as node n
    full = np.zeros((n + 1, n + 1), dtype=int)
    full[:n, :n] = a.toarray()
    full[:n, n] = full[n, :n] = mask
    _, lab = csgraph.connected_components(full, directed=False)
    ref = lab[:n] == lab[n]
    np.testing.assert_array_equal(leader_reachable(a, mask), ref)
    assert n_reachable(a, mask) == ref.sum()


def test_chain_reachability_and_stats():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [9.0, 0.0]])
    s = graph_stats(p, [-1.0, 0.0], 1.1)
    assert (s.n_edges, s.n_leader_links, s.n_reachable, s.n_components) == (2, 1, 3, 2)
    assert (s.max_degree, s.mean_degree, s.all_reachable) == (2, 1.0, False)
    s3 = graph_stats(np.c_[p, np.zeros(4)], [-1.0, 0.0, 0.0], 1.1)
    assert s3 == s  # 3-D, same geometry


def test_empty_and_single_point():
    assert len(radius_pairs(np.zeros((0, 2)), 1.0).i) == 0
    assert len(radius_pairs(np.zeros((1, 3)), 1.0).i) == 0
    s = graph_stats(np.zeros((0, 2)), [0.0, 0.0], 1.0)
    assert (s.n_followers, s.n_edges, s.max_degree) == (0, 0, 0)


def test_duplicate_pairs_count_once():
    a = adjacency(([0, 0, 1], [1, 1, 0]), 2)
    assert a.toarray().tolist() == [[0, 1], [1, 0]]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), d=st.sampled_from([2, 3]), frac=st.floats(0.0, 0.499))
def test_verlet_list_exact_while_fresh(seed, d, frac):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 20, (60, d))
    skin = 1.0
    cand = candidate_pairs(p, 3.0, skin)
    step = rng.normal(size=p.shape)
    step *= frac * skin / np.linalg.norm(step, axis=1).max()  # every point moves < skin/2
    moved = p + step
    got = cand.pairs_within(moved, 3.0)
    assert got is not None
    ref = radius_pairs(moved, 3.0)
    assert set(zip(*map(np.ndarray.tolist, got), strict=True)) == set(
        zip(*map(np.ndarray.tolist, ref), strict=True)
    )


def test_verlet_list_refuses_when_stale_and_refresh_rebuilds():
    p = np.array([[0.0, 0.0], [10.0, 0.0]])
    cand = candidate_pairs(p, 3.0, 1.0)
    assert cand.pairs_within(p + np.array([[0.6, 0.0], [0.0, 0.0]]), 3.0) is None
    assert cand.pairs_within(np.zeros((3, 2)), 3.0) is None  # other shape
    assert refresh_candidates(cand, p + 0.1, 3.0, 1.0) is cand
    new = refresh_candidates(cand, p + np.array([[7.0, 0.0], [0.0, 0.0]]), 3.0, 1.0)
    assert new is not cand and new.i.tolist() == [0]
    assert refresh_candidates(cand, p, 3.5, 1.0) is not cand  # larger radius: rebuild


BAD = [
    (lambda: radius_pairs(np.zeros(3), 1.0), ConsensusInputError, "points: got (3,)"),
    (lambda: radius_pairs(np.zeros((2, 4)), 1.0), ConsensusInputError, "an (n, 2) or (n, 3)"),
    (lambda: radius_pairs([[0, np.nan]], 1.0), ConsensusInputError, "finite coordinates"),
    (lambda: radius_pairs(np.zeros((2, 2)), 0.0), ConsensusInputError, "r: got 0.0"),
    (lambda: radius_pairs(np.zeros((2, 2)), np.inf), ConsensusInputError, "positive finite"),
    (lambda: leader_links(np.zeros((2, 2)), [0.0], 1.0), ConsensusInputError, "leader: got"),
    (lambda: adjacency(([0], [5]), 3), ConsensusInputError, "indices in [0, 3)"),
    (lambda: adjacency(([1], [1]), 3), ConsensusInputError, "i != j"),
    (lambda: adjacency(([0, 1], [1]), 3), ConsensusInputError, "aligned"),
    (lambda: leader_reachable(adjacency(([0], [1]), 2), [True]), ConsensusInputError, "(2,)"),
    (lambda: candidate_pairs(np.zeros((2, 2)), 1.0, -1.0), ConsensusInputError, "skin"),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call, error, message):
    with pytest.raises(error) as info:
        call()
    assert message in str(info.value)
