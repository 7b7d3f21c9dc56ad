"""Tests for leadfollow.consensus.graph: radius graphs, grounded Laplacians, pinning, spectrum
bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _strategies import connected_pinned
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.graph import (
    adjacency_from_edges,
    adjacency_from_grounded,
    disk_adjacency,
    grounded_laplacian,
    lambda_max,
    laplacian,
    pinned,
    spectrum_bounds,
    unpinned_components,
    validate_adjacency,
)


def test_disk_adjacency_values_and_boundary() -> None:
    pts = [[0, 0], [3, 4], [6, 8], [0, 5.0000001]]
    A = disk_adjacency(pts, 5.0)
    assert A.tolist() == [
        [0, 1, 0, 0],
        [1, 0, 1, 1],  # |(3,4)-(0,5)| = sqrt(10)
        [0, 1, 0, 0],
        [0, 1, 0, 0],
    ]
    assert A.dtype == float


@settings(max_examples=40, deadline=None)
@given(
    pts=st.lists(st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3), min_size=1, max_size=9),
    rho=st.floats(0.1, 15),
)
def test_disk_adjacency_matches_definition(pts: list[tuple[float, ...]], rho: float) -> None:
    A = disk_adjacency(pts, rho)
    n = len(pts)
    assert A.shape == (n, n)
    assert np.array_equal(A, A.T) and np.all(np.diag(A) == 0)
    assert set(np.unique(A)) <= {0.0, 1.0}
    p = np.asarray(pts)
    for i in range(n):
        for j in range(n):
            if i != j:
                assert A[i, j] == (np.linalg.norm(p[i] - p[j]) <= rho)


def test_laplacian_and_grounded_laplacian() -> None:
    A = adjacency_from_edges(4, [(0, 1), (0, 3), (1, 2), (2, 3)], weights=[2, 1, 3, 0.5])
    L = laplacian(A)
    np.testing.assert_allclose(L.sum(axis=1), 0)
    H = grounded_laplacian(A)
    lf = laplacian(A[1:, 1:])
    np.testing.assert_allclose(H, lf + np.diag(A[1:, 0]))
    np.testing.assert_allclose(adjacency_from_grounded(H), A)
    assert pinned(A).tolist() == [1, 3]
    assert unpinned_components(A) == ()


def test_path_pinned_at_one_end_spectrum() -> None:
    """leader-1-2-3-4: eigenvalues 2 - 2cos((2j - 1) pi / 9), j = 1..4."""
    A = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
    H = grounded_laplacian(A)
    expected = sorted(2 - 2 * math.cos((2 * j - 1) * math.pi / 9) for j in range(1, 5))
    np.testing.assert_allclose(np.linalg.eigvalsh(H), expected, rtol=1e-13)
    assert lambda_max(H) == pytest.approx(3.53209, abs=5e-6)
    assert lambda_max(H) == pytest.approx(2 + 2 * math.cos(2 * math.pi / 9), rel=1e-14)
    lo, hi = spectrum_bounds(4)
    assert float(np.linalg.eigvalsh(H)[0]) == pytest.approx(lo, rel=1e-12)  # bound is tight
    assert hi == 5.0


def test_complete_graph_attains_upper_bound() -> None:
    n = 5
    A = np.ones((n + 1, n + 1)) - np.eye(n + 1)
    assert lambda_max(grounded_laplacian(A)) == pytest.approx(spectrum_bounds(n)[1])


def test_unpinned_components_names_followers() -> None:
    A = adjacency_from_edges(7, [(0, 1), (1, 2), (3, 4), (5, 6)])
    assert unpinned_components(A) == ((3, 4), (5, 6))
    H = grounded_laplacian(A)
    assert np.linalg.eigvalsh(H)[0] == pytest.approx(0, abs=1e-12)  # singular
    assert pinned(A).tolist() == [1]
    isolated = adjacency_from_edges(3, [(0, 1)])
    assert unpinned_components(isolated) == ((2,),)


@settings(max_examples=60, deadline=None)
@given(connected_pinned())
def test_spectrum_bounds_hold(A: np.ndarray) -> None:
    n = A.shape[0] - 1
    eig = np.linalg.eigvalsh(grounded_laplacian(A))
    lo, hi = spectrum_bounds(n)
    assert unpinned_components(A) == ()
    assert eig[0] >= lo * (1 - 1e-12)
    assert eig[-1] <= hi * (1 + 1e-12)


def test_weighted_spectrum_bounds() -> None:
    lo, hi = spectrum_bounds(3, w_min=0.5, w_max=2.0)
    assert lo == pytest.approx(0.5 * (2 - 2 * math.cos(math.pi / 7)))
    assert hi == 8.0
    A = 2.0 * (np.ones((4, 4)) - np.eye(4))
    assert lambda_max(grounded_laplacian(A)) == pytest.approx(hi)


BAD = [
    (lambda: adjacency_from_edges(3, [(0, 3)]), ConsensusInputError, "node indices in 0..2"),
    (lambda: adjacency_from_edges(3, [(-1, 1)]), ConsensusInputError, "node indices in 0..2"),
    (lambda: adjacency_from_edges(3, [(1, 1)]), ConsensusInputError, "no self loops"),
    (lambda: adjacency_from_edges(3, [(0, 1), (1, 0)]), ConsensusInputError, "at most once"),
    (
        lambda: adjacency_from_edges(3, [(0, 1)], weights=[-1.0]),
        ConsensusInputError,
        "weights: got -1.0; expected non-negative finite weights",
    ),
    (
        lambda: adjacency_from_edges(3, [(0, 1)], weights=[1.0, 2.0]),
        ConsensusInputError,
        "1 weights, one per edge",
    ),
    (lambda: adjacency_from_edges(3, [(0, 1.5)]), ConsensusInputError, "integer node indices"),
    (lambda: adjacency_from_edges(3, [(0, 1, 2)]), ConsensusInputError, "pairs (i, j)"),
    (lambda: adjacency_from_edges(0, []), ConsensusInputError, "n_nodes: got 0"),
    (lambda: disk_adjacency([[0, 0], [1, 1]], 0.0), ConsensusInputError, "rho: got 0.0"),
    (lambda: disk_adjacency([[0, 0], [1, 1]], -1), ConsensusInputError, "rho: got -1"),
    (lambda: disk_adjacency([0, 1], 1.0), ConsensusInputError, "an (N + 1, d) array"),
    (lambda: disk_adjacency([[0, np.nan]], 1.0), ConsensusInputError, "finite coordinates"),
    (lambda: laplacian([[0, 1], [0, 0]]), ConsensusInputError, "symmetric (undirected)"),
    (lambda: laplacian([[0, -1], [-1, 0]]), ConsensusInputError, "non-negative weights"),
    (lambda: laplacian([[1, 1], [1, 0]]), ConsensusInputError, "zero diagonal"),
    (lambda: laplacian([[0, 1, 0]]), ConsensusInputError, "square (n, n) matrix"),
    (lambda: grounded_laplacian([[0]]), ConsensusInputError, "at least one follower"),
    (lambda: adjacency_from_grounded([[1, 1], [1, 1]]), ConsensusInputError, "grounded Lap"),
    (lambda: spectrum_bounds(0), ConsensusInputError, "n_followers: got 0"),
    (lambda: validate_adjacency("ab"), ConsensusInputError, "adjacency"),
]


@pytest.mark.parametrize(("call", "error", "message"), BAD)
def test_bad_input(call: object, error: type[Exception], message: str) -> None:
    with pytest.raises(error) as info:
        call()  # type: ignore[operator]
    assert message in str(info.value)
