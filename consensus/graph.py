"""Dense graph tools for small leader-follower networks (node 0 is the leader).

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
from collections.abc import Iterable, Sequence

import numpy as np
from leadfollow.consensus.errors import ConsensusInputError
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist

__all__ = [
    "adjacency_from_edges",
    "adjacency_from_grounded",
    "disk_adjacency",
    "grounded_laplacian",
    "lambda_max",
    "laplacian",
    "pinned",
    "spectrum_bounds",
    "unpinned_components",
    "validate_adjacency",
]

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


def unpinned_components(A: ArrayLike) -> tuple[tuple[int, ...], ...]:
    """Connected groups of followers with no pinned member (no path to the leader).

    Each group is a sorted tuple of node indices (1..N); groups are sorted by first member.
    Empty iff the grounded Laplacian is nonsingular.

    Examples
    --------
    >>> A = adjacency_from_edges(5, [(0, 1), (2, 3)])
    >>> unpinned_components(A)
    ((2, 3), (4,))
    """
    arr = validate_adjacency(A)
    _, labels = connected_components(arr > 0, directed=False)
    groups: dict[int, list[int]] = {}
    for node in range(1, arr.shape[0]):
        if labels[node] != labels[0]:
            groups.setdefault(int(labels[node]), []).append(node)
    return tuple(sorted(tuple(g) for g in groups.values()))


def lambda_max(H: ArrayLike) -> float:
    """Largest eigenvalue of a symmetric matrix (``numpy.linalg.eigvalsh``).

    Examples
    --------
    >>> lambda_max([[2.0, -1.0], [-1.0, 2.0]])
    3.0
    """
    h = np.asarray(H, dtype=float)
    if h.ndim != 2 or h.shape[0] != h.shape[1] or h.shape[0] < 1:
        raise ConsensusInputError("H", np.shape(h), "a square (N, N) matrix with N >= 1")
    if not np.all(np.isfinite(h)):
        raise ConsensusInputError("H", "non-finite entries", "finite entries")
    return float(np.linalg.eigvalsh(h)[-1])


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
