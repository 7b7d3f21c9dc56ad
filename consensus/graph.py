"""Graph tools for leader-follower networks (node 0 is the leader): dense and sparse.

The agents (leader 0, followers 1..N) form an undirected graph with symmetric, non-negative
weights ``a_ij`` (0/1 for the radius graph of the paper: ``a_ij = 1`` iff
``||x_i - x_j|| <= rho``). With the Laplacian ``L = diag(A 1) - A`` of all N+1 agents, the
follower error ``e = x - 1 x_0`` obeys a loop driven by the *grounded Laplacian*

    H = L[1:, 1:] = L_f + diag(a_10, ..., a_N0),

the followers' own Laplacian plus the pinning weights (the leader's row and column removed).
H is symmetric positive semidefinite and singular iff some connected group of followers has
no pinned member (then that group cannot feel the leader at all).

Spectrum bounds over *all* connected pinned graphs on N followers with weights in
``[w_min, w_max]`` (:func:`spectrum_bounds`):

* ``lambda_max(H) <= (N + 1) w_max``: ``L <= w_max L(K_{N+1})`` in the PSD order and H is a
  principal submatrix of L (interlacing); equality for the complete graph when N >= 2.
* ``lambda_min(H) >= w_min (2 - 2 cos(pi / (2N + 1)))``: glue two copies of the followers at
  the leader; an eigenvector u of H gives the eigenvector (0, u, -u) of that connected
  (2N+1)-node graph's Laplacian with the same eigenvalue, and among connected graphs on
  2N+1 nodes the path has the smallest algebraic connectivity (Fiedler), 2 - 2cos(pi/(2N+1)).
  Equality for the path pinned at one end.

Large graphs. Dense matrices are for small N. Up to :data:`DENSE_LIMIT` followers the spectrum
of H comes from ``numpy.linalg.eigvalsh`` (all eigenvalues, exact to rounding); above it H is a
``scipy.sparse`` matrix (:func:`sparse_adjacency`, :func:`grounded_laplacian_sparse`) and only
its extremes are computed (:func:`extreme_eigenvalues`: Lanczos ``scipy.sparse.linalg.eigsh``
for lambda_max, multigrid-preconditioned LOBPCG for lambda_min), checked against the Gershgorin
bound

    lambda_max(H) <= max_i sum_j |H_ij| = max_i (2 deg_i + a_i0)   (0/1 weights),

which :func:`gershgorin_bound` computes from neighbour pairs in O(N + edges) and which is the
fallback when Lanczos does not converge. For a rho-disk graph of agents kept apart by a
repulsion the degrees, hence lambda_max, stay bounded whatever N is.

Examples
--------
>>> import numpy as np
>>> A = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])  # leader-1-2-3-4 path
>>> H = grounded_laplacian(A)
>>> np.diag(H).tolist()
[2.0, 2.0, 2.0, 1.0]
>>> round(lambda_max(H), 5)
3.53209
>>> unpinned_components(adjacency_from_edges(4, [(0, 1), (2, 3)]))
((2, 3),)
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from leadfollow.consensus.errors import ConsensusInputError
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import (
    ArpackError,
    ArpackNoConvergence,
    LinearOperator,
    eigsh,
    lobpcg,
    splu,
)
from scipy.spatial.distance import cdist

__all__ = [
    "DENSE_LIMIT",
    "ExtremeEigenvalues",
    "adjacency_from_edges",
    "adjacency_from_grounded",
    "disk_adjacency",
    "extreme_eigenvalues",
    "gershgorin_bound",
    "graph_change_bound",
    "grounded_from_pairs",
    "grounded_laplacian",
    "grounded_laplacian_sparse",
    "lambda_max",
    "laplacian",
    "pinned",
    "sparse_adjacency",
    "spectrum_bounds",
    "unpinned_components",
    "validate_adjacency",
    "validate_sparse_adjacency",
]

#: Largest N (followers) whose H is handled densely (all eigenvalues by ``eigvalsh``, O(N^3)).
DENSE_LIMIT = 300

_SYM_TOL = 1e-12


def validate_adjacency(A: ArrayLike, field: str = "adjacency") -> NDArray[np.float64]:
    """Check a weighted adjacency matrix and return it as floats.

    Square, finite, non-negative, symmetric (to 1e-12 relative), zero diagonal.

    Examples
    --------
    >>> validate_adjacency([[0, 1], [1, 0]]).tolist()
    [[0.0, 1.0], [1.0, 0.0]]
    """
    try:
        arr = np.asarray(A, dtype=float)
    except (TypeError, ValueError):
        raise ConsensusInputError(field, A, "a square matrix of finite numbers") from None
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] < 1:
        raise ConsensusInputError(field, np.shape(arr), "a square (n, n) matrix with n >= 1")
    if not np.all(np.isfinite(arr)):
        raise ConsensusInputError(field, "non-finite entries", "finite weights")
    if np.any(arr < 0):
        raise ConsensusInputError(field, float(arr.min()), "non-negative weights")
    if np.any(np.diag(arr) != 0):
        raise ConsensusInputError(field, np.diag(arr).tolist(), "a zero diagonal (no self loops)")
    scale = max(1.0, float(np.abs(arr).max()))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=_SYM_TOL * scale):
        raise ConsensusInputError(field, "an asymmetric matrix", "symmetric (undirected) weights")
    return arr


def disk_adjacency(positions: ArrayLike, rho: float) -> NDArray[np.float64]:
    """Radius graph: ``a_ij = 1`` iff ``||x_i - x_j|| <= rho`` (``i != j``), else 0.

    Parameters
    ----------
    positions : array_like, shape (N + 1, d)
        Row 0 is the leader.
    rho : float
        Communication radius, positive and finite.

    Returns
    -------
    ndarray, shape (N + 1, N + 1)
        Symmetric 0/1 matrix with a zero diagonal.

    Examples
    --------
    >>> disk_adjacency([[0, 0], [1, 0], [3, 0]], 1.0).tolist()
    [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    """
    try:
        pts = np.asarray(positions, dtype=float)
    except (TypeError, ValueError):
        raise ConsensusInputError("positions", positions, "an (N + 1, d) array") from None
    if pts.ndim != 2 or pts.shape[0] < 1 or pts.shape[1] < 1:
        raise ConsensusInputError("positions", np.shape(pts), "an (N + 1, d) array")
    if not np.all(np.isfinite(pts)):
        raise ConsensusInputError("positions", "non-finite entries", "finite coordinates")
    if (
        isinstance(rho, bool)
        or not isinstance(rho, numbers.Real)
        or not math.isfinite(rho)
        or rho <= 0
    ):
        raise ConsensusInputError("rho", rho, "a positive finite radius")
    A = (cdist(pts, pts) <= rho).astype(float)
    np.fill_diagonal(A, 0.0)
    return A


def adjacency_from_edges(
    n_nodes: int,
    edges: Iterable[Sequence[int]],
    weights: Iterable[float] | None = None,
) -> NDArray[np.float64]:
    """Symmetric adjacency matrix from an undirected edge list (node 0 = leader).

    Parameters
    ----------
    n_nodes : int
        ``N + 1`` (leader included), at least 1.
    edges : iterable of (i, j)
        Each unordered pair at most once, ``0 <= i, j < n_nodes``, ``i != j``.
    weights : iterable of float, optional
        One non-negative finite weight per edge (default 1).

    Raises
    ------
    ConsensusInputError
        Fields ``"n_nodes"``, ``"edges"`` (missing nodes, self loops, duplicates, malformed
        pairs) or ``"weights"`` (negative, non-finite, wrong count).

    Examples
    --------
    >>> adjacency_from_edges(3, [(0, 1), (1, 2)], weights=[2.0, 0.5]).tolist()
    [[0.0, 2.0, 0.0], [2.0, 0.0, 0.5], [0.0, 0.5, 0.0]]
    """
    if isinstance(n_nodes, bool) or not isinstance(n_nodes, numbers.Integral) or n_nodes < 1:
        raise ConsensusInputError("n_nodes", n_nodes, "an integer >= 1 (leader included)")
    n = int(n_nodes)
    edge_list = list(edges)
    w_list = [1.0] * len(edge_list) if weights is None else list(weights)
    if len(w_list) != len(edge_list):
        raise ConsensusInputError("weights", len(w_list), f"{len(edge_list)} weights, one per edge")
    A = np.zeros((n, n))
    seen: set[tuple[int, int]] = set()
    for e, w in zip(edge_list, w_list, strict=True):
        try:
            i, j = e
        except (TypeError, ValueError):
            raise ConsensusInputError("edges", e, "pairs (i, j) of node indices") from None
        ok = all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in (i, j))
        if not ok:
            raise ConsensusInputError("edges", e, "pairs (i, j) of integer node indices")
        if not (0 <= i < n and 0 <= j < n):
            raise ConsensusInputError("edges", e, f"node indices in 0..{n - 1}")
        if i == j:
            raise ConsensusInputError("edges", e, "no self loops (i != j)")
        key = (min(int(i), int(j)), max(int(i), int(j)))
        if key in seen:
            raise ConsensusInputError("edges", e, "each undirected edge at most once")
        seen.add(key)
        if isinstance(w, bool) or not isinstance(w, numbers.Real) or not math.isfinite(w) or w < 0:
            raise ConsensusInputError("weights", w, "non-negative finite weights")
        A[i, j] = A[j, i] = float(w)
    return A


def laplacian(A: ArrayLike) -> NDArray[np.float64]:
    """Graph Laplacian ``L = diag(A 1) - A``.

    Examples
    --------
    >>> laplacian([[0, 1], [1, 0]]).tolist()
    [[1.0, -1.0], [-1.0, 1.0]]
    """
    arr = validate_adjacency(A)
    return np.diag(arr.sum(axis=1)) - arr


def grounded_laplacian(A: ArrayLike) -> NDArray[np.float64]:
    """``H = L[1:, 1:]``: followers' Laplacian plus ``diag(a_i0)``, shape (N, N).

    Examples
    --------
    >>> grounded_laplacian([[0, 1, 0], [1, 0, 1], [0, 1, 0]]).tolist()
    [[2.0, -1.0], [-1.0, 1.0]]
    """
    arr = validate_adjacency(A)
    if arr.shape[0] < 2:
        raise ConsensusInputError("adjacency", arr.shape, "a leader and at least one follower")
    return laplacian(arr)[1:, 1:]


def adjacency_from_grounded(H: ArrayLike, tol: float = 1e-12) -> NDArray[np.float64]:
    """Recover the (N + 1)-node adjacency matrix from a grounded Laplacian H.

    ``a_ij = -H_ij`` between followers and ``a_i0`` = row sum of H (set to 0 when below
    ``tol * max|H|``, which absorbs rounding).

    Examples
    --------
    >>> adjacency_from_grounded([[2.0, -1.0], [-1.0, 1.0]]).tolist()
    [[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]
    """
    try:
        h = np.asarray(H, dtype=float)
    except (TypeError, ValueError):
        raise ConsensusInputError("H", H, "a square matrix of finite numbers") from None
    if h.ndim != 2 or h.shape[0] != h.shape[1] or h.shape[0] < 1:
        raise ConsensusInputError("H", np.shape(h), "a square (N, N) matrix with N >= 1")
    if not np.all(np.isfinite(h)):
        raise ConsensusInputError("H", "non-finite entries", "finite entries")
    n = h.shape[0]
    scale = max(1.0, float(np.abs(h).max()))
    off = -(h - np.diag(np.diag(h)))
    off[np.abs(off) <= tol * scale] = 0.0
    pin = h.sum(axis=1)
    pin[np.abs(pin) <= tol * scale] = 0.0
    if np.any(off < 0) or np.any(pin < 0):
        raise ConsensusInputError(
            "H", "positive off-diagonal or negative row sums", "a grounded Laplacian"
        )
    A = np.zeros((n + 1, n + 1))
    A[1:, 1:] = off
    A[0, 1:] = A[1:, 0] = pin
    return validate_adjacency(A, "H")


def pinned(A: ArrayLike) -> NDArray[np.intp]:
    """Node indices (1..N) of the followers the leader talks to (``a_i0 > 0``).

    Examples
    --------
    >>> pinned([[0, 1, 0], [1, 0, 1], [0, 1, 0]]).tolist()
    [1]
    """
    arr = validate_adjacency(A)
    return np.flatnonzero(arr[0, 1:] > 0) + 1


def unpinned_components(A: ArrayLike | sparse.sparray) -> tuple[tuple[int, ...], ...]:
    """Connected groups of followers with no pinned member (no path to the leader).

    Each group is a sorted tuple of node indices (1..N); groups are sorted by first member.
    Empty iff the grounded Laplacian is nonsingular. ``A`` may be dense or ``scipy.sparse``.

    Examples
    --------
    >>> A = adjacency_from_edges(5, [(0, 1), (2, 3)])
    >>> unpinned_components(A)
    ((2, 3), (4,))
    """
    arr = validate_sparse_adjacency(A) if sparse.issparse(A) else validate_adjacency(A)
    _, labels = connected_components(arr > 0, directed=False)
    nodes = np.flatnonzero(labels[1:] != labels[0]) + 1
    if nodes.size == 0:
        return ()
    lab = labels[nodes]
    order = np.argsort(lab, kind="stable")
    lab, nodes = lab[order], nodes[order]
    cuts = np.flatnonzero(np.diff(lab)) + 1
    groups = [tuple(int(v) for v in g) for g in np.split(nodes, cuts)]
    return tuple(sorted(groups))


def lambda_max(H: ArrayLike | sparse.sparray) -> float:
    """Largest eigenvalue of a symmetric matrix: dense ``eigvalsh``, or Lanczos when large.

    Dense (``numpy.linalg.eigvalsh``) for a dense H with at most :data:`DENSE_LIMIT` rows;
    a ``scipy.sparse`` or larger H goes through :func:`extreme_eigenvalues`.

    Examples
    --------
    >>> lambda_max([[2.0, -1.0], [-1.0, 2.0]])
    3.0
    """
    if sparse.issparse(H):
        return extreme_eigenvalues(H).lambda_max
    h = np.asarray(H, dtype=float)
    if h.ndim != 2 or h.shape[0] != h.shape[1] or h.shape[0] < 1:
        raise ConsensusInputError("H", np.shape(h), "a square (N, N) matrix with N >= 1")
    if not np.all(np.isfinite(h)):
        raise ConsensusInputError("H", "non-finite entries", "finite entries")
    if h.shape[0] > DENSE_LIMIT:
        return extreme_eigenvalues(sparse.csr_array(h)).lambda_max
    return float(np.linalg.eigvalsh(h)[-1])


# ---------------------------------------------------------------------------------------
# Sparse graphs (many followers)
# ---------------------------------------------------------------------------------------
def validate_sparse_adjacency(A: ArrayLike, field: str = "adjacency") -> sparse.csr_array:
    """:func:`validate_adjacency` for a ``scipy.sparse`` (or dense) matrix, without densifying.

    Examples
    --------
    >>> validate_sparse_adjacency(sparse.csr_array([[0.0, 1.0], [1.0, 0.0]])).nnz
    2
    """
    a = sparse.csr_array(A, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
        raise ConsensusInputError(field, a.shape, "a square (n, n) matrix with n >= 1")
    a.eliminate_zeros()
    if not np.all(np.isfinite(a.data)):
        raise ConsensusInputError(field, "non-finite entries", "finite weights")
    if a.data.size and a.data.min() < 0:
        raise ConsensusInputError(field, float(a.data.min()), "non-negative weights")
    if np.any(a.diagonal() != 0):
        raise ConsensusInputError(field, "non-zero diagonal", "a zero diagonal (no self loops)")
    scale = max(1.0, float(np.abs(a.data).max(initial=0.0)))
    diff = a - a.T
    if diff.nnz and float(np.abs(diff.data).max()) > _SYM_TOL * scale:
        raise ConsensusInputError(field, "an asymmetric matrix", "symmetric (undirected) weights")
    return a


def sparse_adjacency(
    n_followers: int,
    i: ArrayLike,
    j: ArrayLike,
    pinned_mask: ArrayLike,
    weights: ArrayLike | None = None,
) -> sparse.csr_array:
    """The (N + 1)-node adjacency (node 0 = leader) from follower pairs and leader links.

    Parameters
    ----------
    n_followers : int
    i, j : array_like of int
        Follower-follower edges with 0-based follower indices (node ``i + 1`` in the
        matrix), each unordered pair once.
    pinned_mask : array_like of bool, shape (N,)
        Followers the leader talks to (weight 1).
    weights : array_like, optional
        One weight per pair (default 1).

    Examples
    --------
    >>> A = sparse_adjacency(3, [0], [1], [True, False, False])
    >>> A.toarray().astype(int).tolist()
    [[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 0]]
    """
    n = int(n_followers)
    ii = np.asarray(i, dtype=np.intp) + 1
    jj = np.asarray(j, dtype=np.intp) + 1
    w = np.ones(ii.size) if weights is None else np.asarray(weights, dtype=float)
    pin = np.flatnonzero(np.asarray(pinned_mask, dtype=bool)) + 1
    rows = np.concatenate([ii, jj, np.zeros(pin.size, np.intp), pin])
    cols = np.concatenate([jj, ii, pin, np.zeros(pin.size, np.intp)])
    data = np.concatenate([w, w, np.ones(2 * pin.size)])
    return sparse.csr_array((data, (rows, cols)), shape=(n + 1, n + 1))


def grounded_laplacian_sparse(A: ArrayLike | sparse.sparray) -> sparse.csr_array:
    """``H = L[1:, 1:]`` as a ``scipy.sparse`` matrix from a dense or sparse adjacency.

    Examples
    --------
    >>> H = grounded_laplacian_sparse([[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    >>> H.toarray().tolist()
    [[2.0, -1.0], [-1.0, 1.0]]
    """
    a = validate_sparse_adjacency(A)
    if a.shape[0] < 2:
        raise ConsensusInputError("adjacency", a.shape, "a leader and at least one follower")
    deg = np.asarray(a.sum(axis=1)).ravel()
    lap = sparse.diags_array(deg) - a
    return sparse.csr_array(lap[1:, 1:])


def grounded_from_pairs(
    n_followers: int, i: ArrayLike, j: ArrayLike, pinned_mask: ArrayLike, *, dense: bool = False
) -> sparse.csr_array | NDArray[np.float64]:
    """H of a 0/1 graph straight from follower pairs and the leader-link mask.

    Sparse (CSR) by default; ``dense=True`` returns an ndarray (cheaper for a few followers).

    Examples
    --------
    >>> grounded_from_pairs(2, [0], [1], [True, False]).toarray().tolist()
    [[2.0, -1.0], [-1.0, 1.0]]
    >>> grounded_from_pairs(2, [0], [1], [True, False], dense=True).tolist()
    [[2.0, -1.0], [-1.0, 1.0]]
    """
    n = int(n_followers)
    ii = np.asarray(i, dtype=np.intp)
    jj = np.asarray(j, dtype=np.intp)
    pin = np.asarray(pinned_mask, dtype=float)
    diag = np.bincount(ii, minlength=n) + np.bincount(jj, minlength=n) + pin
    if dense:
        h = np.zeros((n, n))
        h[ii, jj] = h[jj, ii] = -1.0
        h[np.arange(n), np.arange(n)] = diag
        return h
    rows = np.concatenate([ii, jj, np.arange(n)])
    cols = np.concatenate([jj, ii, np.arange(n)])
    data = np.concatenate([-np.ones(2 * ii.size), diag])
    return sparse.csr_array((data, (rows, cols)), shape=(n, n))


def gershgorin_bound(n_followers: int, i: ArrayLike, j: ArrayLike, pinned_mask: ArrayLike) -> float:
    """``max_i (2 deg_i + a_i0) >= lambda_max(H)`` for a 0/1 graph, in O(N + edges).

    Row i of H has diagonal ``deg_i + a_i0`` (``deg_i`` = follower neighbours) and
    off-diagonal absolute sum ``deg_i``; Gershgorin's discs give the bound. Pure and
    vectorised (``numpy.bincount``) over the neighbour pairs a step already has.

    Parameters
    ----------
    n_followers : int
    i, j : array_like of int
        Follower-follower edges, 0-based, each pair once.
    pinned_mask : array_like of bool, shape (N,)

    Examples
    --------
    >>> gershgorin_bound(4, [0, 1, 2], [1, 2, 3], [True, False, False, False])  # pinned path
    4.0
    >>> round(lambda_max(grounded_from_pairs(4, [0, 1, 2], [1, 2, 3], [1, 0, 0, 0]).toarray()), 4)
    3.5321
    """
    n = int(n_followers)
    if n < 1:
        return 0.0
    ii = np.asarray(i, dtype=np.intp)
    jj = np.asarray(j, dtype=np.intp)
    deg = np.bincount(ii, minlength=n) + np.bincount(jj, minlength=n)
    return float(np.max(2 * deg + np.asarray(pinned_mask, dtype=float)))


def graph_change_bound(
    n_followers: int,
    old: tuple[ArrayLike, ArrayLike, ArrayLike],
    new: tuple[ArrayLike, ArrayLike, ArrayLike],
) -> float:
    """``||H_new - H_old||_2 <= max_i (2 c_i + |a_i0 change|)``, c_i = changed edges at i.

    With Weyl's inequality, ``lambda_max(H_new) <= lambda_max(H_old) + graph_change_bound``:
    an exact lambda_max computed once keeps bounding the graphs that differ from it by a few
    edges. ``old`` and ``new`` are ``(i, j, pinned_mask)`` of 0/1 graphs (0-based follower
    pairs, each once). The difference ``H_new - H_old`` is the signed Laplacian of the edges
    added or removed plus the change of the pinning diagonal; Gershgorin bounds its norm.

    Examples
    --------
    >>> graph_change_bound(3, ([0], [1], [1, 0, 0]), ([0, 1], [1, 2], [1, 0, 0]))  # +edge 1-2
    2.0
    """
    n = int(n_followers)
    if n < 1:
        return 0.0
    i0, j0, p0 = (np.asarray(v) for v in old)
    i1, j1, p1 = (np.asarray(v) for v in new)
    lo0, hi0 = np.minimum(i0, j0).astype(np.int64), np.maximum(i0, j0).astype(np.int64)
    lo1, hi1 = np.minimum(i1, j1).astype(np.int64), np.maximum(i1, j1).astype(np.int64)
    changed = np.setxor1d(lo0 * n + hi0, lo1 * n + hi1, assume_unique=True)
    c = np.bincount(changed // n, minlength=n) + np.bincount(changed % n, minlength=n)
    dp = np.abs(np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float))
    return float(np.max(2 * c + dp))


@dataclass(frozen=True)
class ExtremeEigenvalues:
    """The extreme eigenvalues of a grounded Laplacian H, and how they were obtained.

    Attributes
    ----------
    lambda_min, lambda_max : float
    method : str
        ``"dense"`` (``eigvalsh``, every eigenvalue exact to rounding), ``"lanczos"``
        (``eigsh``: exact to ``residual``) or ``"gershgorin"`` (Lanczos failed:
        ``lambda_max`` is the Gershgorin *upper bound*, ``lambda_min`` a lower bound, 0).
    exact : bool
        False only for ``"gershgorin"``.
    gershgorin : float
        ``max_i sum_j |H_ij|``, a guaranteed upper bound on ``lambda_max``.
    residual : float
        ``||H v - lambda_max v||`` of the computed unit eigenvector (0 for dense).
    eigenvalues : ndarray or None
        Every eigenvalue, ascending, when dense; None otherwise.
    lambda_min_exact : bool
        False when ``lambda_min`` is only the lower bound 0: its sparse solves failed, it was
        not asked for (``smallest=False``), or Lanczos failed for ``lambda_max``. True when
        dense, solved, or 0 because H is singular (known).
    """

    lambda_min: float
    lambda_max: float
    method: str
    exact: bool
    gershgorin: float
    residual: float
    eigenvalues: NDArray[np.float64] | None = None
    lambda_min_exact: bool = True


def extreme_eigenvalues(
    H: ArrayLike | sparse.sparray,
    *,
    singular: bool | None = None,
    dense_limit: int | None = None,
    smallest: bool = True,
) -> ExtremeEigenvalues:
    """``lambda_min(H)`` and ``lambda_max(H)``: dense for small H, sparse solvers for large.

    Parameters
    ----------
    H : array_like or scipy.sparse matrix, shape (N, N)
        A grounded Laplacian (symmetric positive semidefinite).
    singular : bool, optional
        Known singular (some follower group unpinned): lambda_min is then 0 without a solve.
    dense_limit : int, optional
        Default :data:`DENSE_LIMIT`.
    smallest : bool
        Also compute lambda_min (large H: one more sparse solve); False reports 0.

    Notes
    -----
    Large: ``eigsh(H, k=1, which="LA")`` (Lanczos, deterministic start vector, tolerance
    1e-10) for lambda_max, clipped to the Gershgorin bound; LOBPCG preconditioned by algebraic
    multigrid (``pyamg``) for lambda_min, with shift-invert Lanczos on a sparse LU factor as its
    fallback. Both are O(edges) per iteration, no dense N x N.

    Examples
    --------
    >>> H = grounded_from_pairs(4, [0, 1, 2], [1, 2, 3], [True, False, False, False])
    >>> e = extreme_eigenvalues(H, dense_limit=2)
    >>> e.method, round(e.lambda_max, 5), round(e.lambda_min, 5), e.gershgorin
    ('lanczos', 3.53209, 0.12061, 4.0)
    >>> extreme_eigenvalues(H).method
    'dense'
    """
    limit = DENSE_LIMIT if dense_limit is None else int(dense_limit)
    h = sparse.csr_array(H, dtype=float)
    n = h.shape[0]
    if h.ndim != 2 or n != h.shape[1] or n < 1:
        raise ConsensusInputError("H", h.shape, "a square (N, N) matrix with N >= 1")
    if not np.all(np.isfinite(h.data)):
        raise ConsensusInputError("H", "non-finite entries", "finite entries")
    gersh = float(np.max(np.asarray(abs(h).sum(axis=1)).ravel(), initial=0.0))
    if n <= max(limit, 2):
        eig = np.linalg.eigvalsh(h.toarray())
        return ExtremeEigenvalues(
            float(eig[0]), float(eig[-1]), "dense", True, gersh, 0.0, eigenvalues=eig
        )
    v0 = np.random.default_rng(0).standard_normal(n)  # deterministic, not orthogonal to 1
    lam, resid, method, exact = _largest_sparse(h, v0, gersh)
    lam_min, min_exact = 0.0, bool(singular)  # singular: 0 is the value
    if smallest and not singular and exact:
        lam_min, min_exact = _smallest_sparse(h, v0, gersh)
    return ExtremeEigenvalues(lam_min, lam, method, exact, gersh, resid, lambda_min_exact=min_exact)


def _largest_sparse(
    h: sparse.csr_array, v0: NDArray[np.float64], gersh: float
) -> tuple[float, float, str, bool]:
    """lambda_max by Lanczos (clipped to the Gershgorin bound), its residual, the method and
    whether it is exact; the Gershgorin bound itself when Lanczos does not converge."""
    try:
        vals, vecs = eigsh(h, k=1, which="LA", tol=1e-10, v0=v0, maxiter=max(1000, 10 * len(v0)))
    except (ArpackNoConvergence, ArpackError):
        return gersh, math.inf, "gershgorin", False
    lam = float(vals[0])
    v = vecs[:, 0] / np.linalg.norm(vecs[:, 0])
    resid = float(np.linalg.norm(h @ v - lam * v))
    return min(lam, gersh), resid, "lanczos", True


def _smallest_sparse(
    h: sparse.csr_array, v0: NDArray[np.float64], gersh: float
) -> tuple[float, bool]:
    """lambda_min and whether it was solved: LOBPCG preconditioned by algebraic multigrid,
    checked by its residual; else shift-invert Lanczos on a sparse LU factor; ``(0, False)``
    (a lower bound) when both fail.

    H is symmetric positive definite here (every follower group pinned). LOBPCG (``scipy``)
    iterates on H itself, preconditioned by one V-cycle of ``pyamg``'s smoothed-aggregation
    multigrid for H: no factor, memory O(edges), a dozen iterations whatever N is. The result
    is taken when the unit vector's residual ``|H v - lambda v|`` is at most ``1e-9 *
    gershgorin``; the eigenvalue's error is then at most that residual (Weyl), and in practice
    its square over the spectral gap. On a 1 000 000-node rho-graph of a grid it takes about 20 s
    and 2.6 GB; the LU below did not finish in 10 minutes. Shift-invert is kept as the fallback
    for a graph on which LOBPCG stalls: its LU is the one for a symmetric matrix (minimum degree
    on ``H + H^T``, the diagonal as pivots).
    """
    import pyamg  # here: its import takes ~0.5 s, and only large graphs need it

    n = h.shape[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-convergence is judged by the residual below
        try:
            ml = pyamg.smoothed_aggregation_solver(h, symmetry="hermitian", max_coarse=500)
            vals, vecs = lobpcg(
                h,
                v0.reshape(n, 1),
                M=ml.aspreconditioner(cycle="V"),
                tol=1e-10 * gersh,
                largest=False,
                maxiter=200,
            )
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            vals = None
    if vals is not None and np.all(np.isfinite(vecs)):
        lam = float(vals[0])
        v = vecs[:, 0] / np.linalg.norm(vecs[:, 0])
        if np.linalg.norm(h @ v - lam * v) <= 1e-9 * gersh:
            return max(0.0, lam), True
    try:
        lu = splu(
            h.tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        op = LinearOperator(h.shape, matvec=lu.solve, dtype=np.float64)
        vals = eigsh(h, k=1, sigma=0.0, which="LM", v0=v0, tol=1e-10, OPinv=op)[0]
    except (ArpackNoConvergence, ArpackError, RuntimeError):
        return 0.0, False
    return max(0.0, float(vals[0])), True


def spectrum_bounds(
    n_followers: int, w_min: float = 1.0, w_max: float = 1.0
) -> tuple[float, float]:
    """``(lambda_lo, lambda_hi)`` bracketing the spectrum of H for every connected pinned graph.

    ``lambda_lo = w_min (2 - 2 cos(pi / (2N + 1)))`` (path pinned at one end) and
    ``lambda_hi = (N + 1) w_max`` (see the module docstring for the proofs).

    Examples
    --------
    >>> lo, hi = spectrum_bounds(4)
    >>> round(lo, 6), hi
    (0.120615, 5.0)
    """
    if (
        isinstance(n_followers, bool)
        or not isinstance(n_followers, numbers.Integral)
        or n_followers < 1
    ):
        raise ConsensusInputError("n_followers", n_followers, "an integer >= 1")
    for name, w in (("w_min", w_min), ("w_max", w_max)):
        if isinstance(w, bool) or not isinstance(w, numbers.Real) or not (0 < w < math.inf):
            raise ConsensusInputError(name, w, "a positive finite weight")
    if w_min > w_max:
        raise ConsensusInputError("w_min", w_min, f"<= w_max = {w_max}")
    n = int(n_followers)
    return w_min * (2.0 - 2.0 * math.cos(math.pi / (2 * n + 1))), (n + 1) * w_max
