"""Terms of the control laws (paper section III, eqs. 4, 7-10) as pure vectorised functions.

* eq. (4), the consensus input through ``C(s)``: :func:`consensus_error` (the error ``e`` that
  ``C(s)`` filters), :func:`controller_output` (``y = C z + D e``) and
  :func:`controller_derivative` (``dz/dt = A z + B e``);
* eqs. (7) and (9), inter-agent repulsion with ``b_ij``: :func:`pairwise_repulsion`;
* eqs. (8) and (10), obstacle repulsion with ``c_ik``: :func:`obstacle_repulsion`;
* the shared magnitude ``mu (1/delta - 1/cutoff) / delta`` with the cut-off test of eqs. (9) and
  (10): :func:`repulsion_magnitude`.

``leadfollow.consensus.protocol`` composes them into the follower law (eq. 11) and the leader
law (eq. 12), the closed loop; ``leadfollow.consensus.kernels`` computes the same terms with
compiled (numba) loops for large groups.

Positions are ``(N, d)`` float arrays (``d`` = 2 or 3 from the data), the leader ``x0`` is
``(d,)``, an undirected graph is given by its edge list ``pairs = (i, j)`` with ``i < j`` (see
``leadfollow.consensus.neighbors``) and the leader links by a boolean mask ``a_i0`` of shape
``(N,)``.
Nothing here loops over agents in Python; sums over edges are :func:`numpy.bincount` scatters.
The validated functions (``consensus_error``, ``pairwise_repulsion``, ``obstacle_repulsion``,
``controller_*``) check their arguments; the ``*_sum`` kernels trust them (hot path).

Sign convention (the project's theory notes): the follower consensus input is *negative*
feedback,

    u_a,i = -k * y_i,    y = C(s) e,    e_i = sum_j a_ij (x_i - x_j) + a_i0 (x_i - x_0),

so that ``e = (H kron I_d)(x - 1 x_0)`` with ``H`` the grounded Laplacian. The paper prints a
"+" in eq. (4); with it the loop is unstable for every ``k > 0``.

Dynamic controller layout: ``C(s)`` is realised as ``(A, B, C, D)`` with shapes ``(nc, nc)``,
``(nc, 1)``, ``(1, nc)``, ``(1, 1)``. Every follower runs one copy *per axis*, fed by that
axis of its consensus error, so the controller state is ``Z`` of shape ``(N, d, nc)``:
``Z[i, a]`` is the state of follower ``i``'s filter on axis ``a``. Then

    dZ/dt = Z A^T + e[..., None] B^T,      y = Z C^T + D e.

The leader is not filtered by ``C(s)`` (its law, eq. 12, is in ``leadfollow.consensus.protocol``).

Repulsion (eqs. 7 and 9 between agents, eqs. 8 and 10 from obstacles) has the form
``mu (1/delta - 1/cutoff) * n / delta`` with ``n`` the unit vector away from the source and
``delta`` the distance, active iff ``delta <= cutoff``. Below ``min_distance`` (default
``1e-3 * cutoff``) the distance is clamped, so coincident agents or an agent inside an obstacle
get a large *finite* push, never NaN (see :func:`obstacle_repulsion`).

Obstacle distance (:func:`obstacle_repulsion`, ``measure``)
    ``"surface"`` (default) measures the clearance ``delta = |x - w| - r`` to the obstacle's
    boundary: ``u = mu_c (1/delta - 1/d_c) n / delta`` along the outward normal
    ``n = (x - w)/|x - w|``, active iff ``delta <= d_c``; this is eq. (8) with the distance to
    the centre replaced by the distance to the boundary (eq. 8's ``(x - w)/|x - w|^2`` is
    ``n / |x - w|``, hence ``n / delta`` here, not ``n / delta^2``: only then do the two
    measures agree for ``r = 0``). An agent *inside* an obstacle (``delta <= 0``) is a
    collision the law failed to prevent: it is pushed outward with the large finite magnitude
    at ``delta = min_distance`` (default ``1e-3 * d_c``) instead of a NaN or a sign flip, and
    the integrator's ``check_finite`` reports the blow-up if it is one. At the exact centre the
    normal is undefined and the first axis is used. With zero radii the two measures coincide.

    ``"center"`` is the paper's literal reading, the distance from the centre:
    ``u = mu_c (1/|x - w| - 1/d_c) (x - w)/|x - w|^2``, active iff ``|x - w| <= d_c``. It
    ignores the radius, so an obstacle with ``r >= d_c`` repels only points inside it: an agent
    outside never feels it and drives straight into it. It is meaningful only for ``r`` much
    smaller than ``d_c`` (near-point obstacles).

Gains ``mu_b`` and ``mu_c`` are finite and ``>= 0`` (0 turns that repulsion off); cut-offs are
positive (``leadfollow.consensus.params.check_parameter``, the validator of
``ProtocolParams`` too). The compiled kernels compute the magnitude with one helper of the same
operations in the same order; :func:`repulsion_magnitude` is its reference.

Examples
--------
>>> import numpy as np
>>> x = np.array([[0.0, 0.0], [1.0, 0.0]])
>>> pairs = (np.array([0]), np.array([1]))
>>> consensus_error(x, np.array([0.0, 0.0]), pairs, np.array([True, False])).tolist()
[[-1.0, 0.0], [1.0, 0.0]]
>>> f = pairwise_repulsion(x, pairs, mu_b=1.0, d_b=2.0)
>>> f.tolist()  # (1/1 - 1/2) / 1 = 0.5, pushing the two apart
[[-0.5, 0.0], [0.5, 0.0]]
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from leadfollow.consensus.checks import (
    check_obstacles,
    check_pairs,
    check_positions,
    check_positive,
    check_vector,
)
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.numerics import MIN_DISTANCE_FRACTION, TREE_OBSTACLES, Measure
from leadfollow.consensus.params import check_parameter
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "consensus_error",
    "controller_derivative",
    "controller_output",
    "delayed_consensus_error",
    "leader_repulsion",
    "obstacle_repulsion",
    "obstacle_repulsion_sum",
    "pair_repulsion_sum",
    "pair_sum",
    "pairwise_repulsion",
    "repulsion_magnitude",
    "wall_repulsion",
]

Array = NDArray[np.float64]


def pair_sum(i: NDArray[np.intp], j: NDArray[np.intp], values: Array, n: int) -> Array:
    """Antisymmetric edge scatter: ``out[i] += values``, ``out[j] -= values`` for each edge.

    This is the sum ``sum_j a_ij v_ij`` for any antisymmetric edge quantity ``v_ij = -v_ji``
    (``x_i - x_j``, a pairwise force). One :func:`numpy.bincount` per axis and endpoint, which is
    several times faster than :func:`numpy.add.at`. The result is an ``(n, d)`` view of an
    axis-major ``(d, n)`` array; the per-axis columns of ``values`` are read fastest when
    ``values`` is itself such a view (``values = vt.T`` for a C-contiguous ``vt`` of shape
    ``(d, m)``).

    Parameters
    ----------
    i, j : ndarray of intp, shape (m,)
    values : ndarray, shape (m, d)
    n : int
        Number of nodes.

    Returns
    -------
    ndarray, shape (n, d)

    Examples
    --------
    >>> pair_sum(np.array([0, 0]), np.array([1, 2]), np.array([[1.0], [2.0]]), 3).ravel().tolist()
    [3.0, -1.0, -2.0]
    """
    d = values.shape[1]
    out = np.empty((d, n))  # axis-major, returned as an (n, d) view
    for a in range(d):  # loop over 2 or 3 axes, not over agents
        w = values[:, a]  # contiguous when ``values`` is the transpose of a (d, m) array
        np.subtract(
            np.bincount(i, weights=w, minlength=n),
            np.bincount(j, weights=w, minlength=n),
            out=out[a],
        )
    return out.T


def consensus_error(
    x: ArrayLike, x0: ArrayLike, pairs: tuple[ArrayLike, ArrayLike], leader_mask: ArrayLike
) -> Array:
    """Consensus error ``e_i = sum_j a_ij (x_i - x_j) + a_i0 (x_i - x_0)`` (inside eq. 4).

    Parameters
    ----------
    x : array_like, shape (N, d)
        Follower positions.
    x0 : array_like, shape (d,)
        Leader position.
    pairs : (i, j) index arrays
        Follower-follower edges (each once, any orientation).
    leader_mask : array_like of bool, shape (N,)
        ``a_i0``.

    Returns
    -------
    ndarray, shape (N, d)
        Equal to ``(H kron I_d) (x - 1 x0)`` with ``H = L + diag(a_i0)``.

    Examples
    --------
    >>> x = np.array([[1.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    >>> e = consensus_error(x, [0.0, 0.0], ([0, 1], [1, 2]), [True, False, False])
    >>> e[:, 0].tolist()
    [0.0, -1.0, 2.0]
    """
    xa = check_positions(x)
    n, d = xa.shape
    xl = check_vector(x0, d, "x0")
    i, j = check_pairs(pairs, n)
    mask = np.asarray(leader_mask, dtype=bool)
    if mask.shape != (n,):
        raise ConsensusInputError("leader_mask", mask.shape, f"shape ({n},)")
    diff = np.empty((d, len(i)))
    for a in range(d):
        col = np.ascontiguousarray(xa[:, a])
        np.subtract(col.take(i), col.take(j), out=diff[a])
    e = pair_sum(i, j, diff.T, n)
    e[mask] += xa[mask] - xl
    return e


def delayed_consensus_error(
    x: Array,
    x0: Array,
    x_delayed: Array,
    x0_delayed: Array,
    pairs: tuple[NDArray[np.intp], NDArray[np.intp]],
    rho: float,
    model: str,
    offsets: Array | None = None,
    *,
    values: Array | None = None,
    anchor: Array | None = None,
    pinned: NDArray[np.bool_] | None = None,
) -> Array:
    """The consensus error of a delayed link, on the graph of the current positions.

    ``e_i = sum_j a_ij ((s_i - delta_i) - (xd_j - delta_j)) + a_i0 ((s_i - delta_i) - xd_0)``
    with ``a_ij``, ``a_i0`` from the *current* positions ``x``, ``x0`` (who is in range now)
    and ``xd = x(t - tau)``; ``s = xd`` for ``model="all"`` (every position delayed, the
    classical ``e = H x(t - tau)``) and ``s = x`` for ``"neighbors"`` (the follower knows its
    own position now: ``e = Delta x(t) - A_f x(t - tau) - a_0 x_0(t - tau)``). No validation
    (the closed loop's reference, called with checked arrays).

    Parameters
    ----------
    x, x_delayed : ndarray, shape (N, d)
        Follower positions now and at ``t - tau``.
    x0, x0_delayed : ndarray, shape (d,)
        The leader now and at ``t - tau``.
    pairs : (i, j)
        Candidate edges; those longer than ``rho`` now are left out.
    rho : float
    model : {"all", "neighbors"}
    offsets : ndarray, shape (N, d), optional
        Formation offsets ``delta``.
    values : ndarray, shape (N, d), optional
        The current quantity the links carry, when it is not the positions (the observer's
        estimates ``v_hat``; ``x_delayed`` and ``x0_delayed`` are then that quantity's delayed
        values, the leader's velocity for the leader): ``s = values`` for "neighbors". The
        graph stays on ``x``.
    anchor, pinned : ndarray, shapes (N, d) and (N,), optional
        The relay's leader term: each ``pinned`` follower on its own ``anchor`` (its estimate
        ``x0_hat``) in place of ``a_i0`` and ``xd_0``.

    Returns
    -------
    ndarray, shape (N, d)

    Examples
    --------
    >>> x = np.array([[1.0, 0.0], [2.0, 0.0]])  # 1 - 2, follower 1 pinned
    >>> xd = np.array([[0.5, 0.0], [3.0, 0.0]])  # where they were tau ago
    >>> pairs = (np.array([0]), np.array([1]))
    >>> e = delayed_consensus_error(x, np.zeros(2), xd, np.zeros(2), pairs, 1.5, "all")
    >>> e[:, 0].tolist()  # (0.5 - 3) + (0.5 - 0), (3 - 0.5)
    [-2.0, 2.5]
    >>> e = delayed_consensus_error(x, np.zeros(2), xd, np.zeros(2), pairs, 1.5, "neighbors")
    >>> e[:, 0].tolist()  # (1 - 3) + (1 - 0), (2 - 0.5)
    [-1.0, 1.5]
    >>> e = delayed_consensus_error(x, np.zeros(2), xd, np.zeros(2), pairs, 1.5, "neighbors",
    ...     anchor=np.full((2, 2), 1.5), pinned=np.array([False, True]))
    >>> e[:, 0].tolist()  # (1 - 3), (2 - 0.5) + (2 - 1.5): the relay pins follower 2
    [-2.0, 2.0]
    """
    i, j = pairs
    n, d = x.shape
    own = x_delayed if model == "all" else (x if values is None else values)
    o = np.zeros((n, d)) if offsets is None else offsets
    src = own - o  # s_i - delta_i
    far = x_delayed - o  # xd_j - delta_j
    near = np.einsum("md,md->m", x[i] - x[j], x[i] - x[j]) <= rho * rho
    ii, jj = i[near], j[near]
    e = np.empty((d, n))
    for a in range(d):
        e[a] = np.bincount(ii, weights=src[ii, a] - far[jj, a], minlength=n)
        e[a] += np.bincount(jj, weights=src[jj, a] - far[ii, a], minlength=n)
    if pinned is None:
        lead = x - x0
        pinned = np.einsum("nd,nd->n", lead, lead) <= rho * rho
    target = x0_delayed if anchor is None else anchor
    e += ((src - target) * pinned[:, None]).T
    return e.T


def repulsion_magnitude(
    delta: Array, mu: float, cutoff: float, min_distance: float | None = None
) -> Array:
    """``mu (1/delta - 1/cutoff) / delta`` where ``delta <= cutoff``, else 0 (eqs. 7-10).

    The cut-off test is the indicator ``b_ij`` of eq. (9) (``delta = |x_i - x_j|``,
    ``cutoff = d_b``) or ``c_ik`` of eq. (10) (``delta`` the obstacle distance, ``cutoff = d_c``).

    ``delta`` is clamped below at ``min_distance`` (default ``MIN_DISTANCE_FRACTION * cutoff``),
    so the result is finite for ``delta <= 0``. The magnitude decreases continuously to 0 at
    ``delta = cutoff``.

    Examples
    --------
    >>> repulsion_magnitude(np.array([0.5, 1.0, 2.0, 3.0]), 1.0, 2.0).tolist()
    [3.0, 0.5, 0.0, 0.0]
    """
    dmin = MIN_DISTANCE_FRACTION * cutoff if min_distance is None else min_distance
    de = np.maximum(delta, dmin)
    mag = 1.0 / de
    mag -= 1.0 / cutoff
    mag /= de
    mag *= mu
    mag[delta > cutoff] = 0.0
    return mag


def _scale_by_distance(mag: Array, dist: Array) -> Array:
    """``mag / dist`` with 0 where ``dist == 0`` (in place on ``mag``)."""
    np.divide(mag, dist, out=mag, where=dist > 0)
    mag[dist == 0] = 0.0
    return mag


def pair_repulsion_sum(
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    diff: Array,
    dist2: Array,
    mu_b: float,
    d_b: float,
    n: int,
    *,
    min_distance: float | None = None,
) -> Array:
    """Kernel of eqs. (7) and (9) from precomputed edge data; no validation (hot path).

    Parameters
    ----------
    i, j : ndarray of intp, shape (m,)
        Candidate edges (``a_ij = 1``).
    diff : ndarray, shape (m, d)
        ``x_i - x_j`` (fastest as the transpose of a C-contiguous ``(d, m)`` array).
    dist2 : ndarray, shape (m,)
        ``|x_i - x_j|^2``.
    mu_b, d_b : float
    n : int

    Returns
    -------
    ndarray, shape (n, d)
        The repulsion of every agent; only edges with ``dist2 <= d_b^2`` contribute.

    Examples
    --------
    >>> diff = np.array([[0.0, -1.0]])
    >>> pair_repulsion_sum(np.array([0]), np.array([1]), diff, np.array([1.0]), 2.0, 2.0, 2)
    array([[ 0., -1.],
           [ 0.,  1.]])
    """
    act = np.flatnonzero(dist2 <= d_b * d_b)
    d = diff.shape[1]
    if len(act) == 0:
        return np.zeros((d, n)).T
    dist = np.sqrt(dist2.take(act))
    scale = _scale_by_distance(repulsion_magnitude(dist, mu_b, d_b, min_distance), dist)
    f = np.empty((d, len(act)))
    for a in range(d):
        np.multiply(diff[:, a].take(act), scale, out=f[a])
    return pair_sum(i.take(act), j.take(act), f.T, n)


def leader_repulsion(
    x: Array,
    x0: Array,
    mu_b: float,
    d_b: float,
    rho: float,
    *,
    min_distance: float | None = None,
) -> Array:
    """Eq. (7) with the leader as neighbour ``j = 0``: the push of the leader on every follower.

    ``u_b,i0 = mu_b (1/|x_i - x_0| - 1/d_b) (x_i - x_0) / |x_i - x_0|^2`` where
    ``|x_i - x_0| <= min(d_b, rho)`` (``b_i0`` of eq. 9, on the leader link ``a_i0``), else 0.
    The leader gets no such term (eq. 12 has no ``u_b``): it is not pushed back. No validation
    (hot path).

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Follower positions.
    x0 : ndarray, shape (d,)
        Leader position.
    mu_b, d_b : float
        Repulsion gain and range (eqs. 7, 9).
    rho : float
        Communication radius (``a_i0``).
    min_distance : float, optional
        Clamp of the distance (default ``MIN_DISTANCE_FRACTION * d_b``).

    Returns
    -------
    ndarray, shape (N, d)

    Examples
    --------
    >>> leader_repulsion(np.array([[1.0, 0.0], [0.0, 5.0]]), np.zeros(2), 1.0, 2.0, 6.0).tolist()
    [[0.5, 0.0], [0.0, 0.0]]
    """
    diff = x - x0
    dist = np.sqrt(np.einsum("nd,nd->n", diff, diff))
    mag = repulsion_magnitude(dist, mu_b, d_b, min_distance)
    mag[dist > rho] = 0.0
    return diff * _scale_by_distance(mag, dist)[:, None]


def wall_repulsion(
    x: Array,
    lower: Array,
    upper: Array,
    mu: float,
    cutoff: float,
    *,
    min_distance: float | None = None,
) -> Array:
    """The box faces as repelling surfaces: eqs. (8) and (10) with a face as the obstacle.

    For every axis ``a`` the lower face pushes along ``+e_a`` with
    ``mu (1/delta - 1/cutoff) / delta`` at ``delta = x_a - lower_a`` and the upper face along
    ``-e_a`` at ``delta = upper_a - x_a``, each only within ``cutoff`` (``c_ik`` of eq. 10).
    Outside the box ``delta <= 0`` is clamped at ``min_distance`` (default
    ``MIN_DISTANCE_FRACTION * cutoff``): a large finite push back in. The faces are independent,
    so near a corner the two pushes add. No validation (hot path).

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Follower positions.
    lower, upper : ndarray, shape (d,)
        The box corners.
    mu, cutoff : float
        Gain and range (``mu_c``, ``d_c``).
    min_distance : float, optional
        Clamp of the distance (default ``MIN_DISTANCE_FRACTION * cutoff``).

    Returns
    -------
    ndarray, shape (N, d)

    Examples
    --------
    >>> x = np.array([[1.0, 5.0], [5.0, 9.5], [5.0, 5.0]])
    >>> wall_repulsion(x, np.zeros(2), np.full(2, 10.0), 1.0, 2.0).tolist()
    [[0.5, 0.0], [0.0, -3.0], [0.0, 0.0]]
    """
    lo = x - lower
    hi = upper - x
    shape = lo.shape
    push = repulsion_magnitude(lo.ravel(), mu, cutoff, min_distance).reshape(shape)
    push -= repulsion_magnitude(hi.ravel(), mu, cutoff, min_distance).reshape(shape)
    return push


def pairwise_repulsion(
    x: ArrayLike,
    pairs: tuple[ArrayLike, ArrayLike],
    mu_b: float,
    d_b: float,
    *,
    min_distance: float | None = None,
) -> Array:
    """Inter-agent repulsion ``u_b`` of eq. (7), with ``b_ij`` of eq. (9), over candidate edges.

    ``u_b,i = sum_j mu_b b_ij a_ij (1/|x_i - x_j| - 1/d_b) (x_i - x_j) / |x_i - x_j|^2``.
    ``pairs`` are the edges with ``a_ij = 1`` (normally the radius-``rho`` graph); ``b_ij`` is
    evaluated here (``|x_i - x_j| <= d_b``), so both conditions hold for every ``d_b`` and ``rho``
    (with ``d_b > rho`` a pair between ``rho`` and ``d_b`` is not repelled: it does not see
    its neighbour). Passing only the pairs within ``d_b`` gives the same result.

    The forces are antisymmetric: the total over all agents is zero. Coincident agents get no
    force (their direction is undefined); distances below ``min_distance`` (default
    ``1e-3 * d_b``) are clamped.

    Returns
    -------
    ndarray, shape (N, d)

    Examples
    --------
    >>> x = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 5.0]])
    >>> pairwise_repulsion(x, ([0, 1], [1, 2]), 2.0, 2.0)[:, 1].tolist()
    [-1.0, 1.0, 0.0]
    """
    xa = check_positions(x)
    n, d = xa.shape
    i, j = check_pairs(pairs, n)
    mu_b = check_parameter("mu_b", mu_b, zero=True)
    d_b = check_positive(d_b, "d_b")
    diff = np.empty((d, len(i)))
    for a in range(d):
        col = np.ascontiguousarray(xa[:, a])
        np.subtract(col.take(i), col.take(j), out=diff[a])
    dist2 = np.einsum("am,am->m", diff, diff)
    return pair_repulsion_sum(i, j, diff.T, dist2, mu_b, d_b, n, min_distance=min_distance)


def obstacle_repulsion(
    x: ArrayLike,
    centers: ArrayLike,
    radii: ArrayLike,
    mu_c: float,
    d_c: float,
    measure: Measure = "surface",
    *,
    min_distance: float | None = None,
    method: Literal["auto", "dense", "tree"] = "auto",
    tree: cKDTree | None = None,
) -> Array:
    """Obstacle repulsion ``u_c`` of eq. (8), with ``c_ik`` of eq. (10), summed over obstacles.

    The distance is the clearance to the boundary (``measure="surface"``) or to the centre
    (``"center"``, the paper's literal reading): see the module docstring, "Obstacle distance".

    Parameters
    ----------
    x : array_like, shape (N, d)
    centers : array_like, shape (M, d); radii : array_like, shape (M,)
        ``M = 0`` is allowed (returns zeros).
    mu_c, d_c : float
        Gain (``>= 0``) and cut-off (positive).
    measure : {"surface", "center"}
    method : {"auto", "dense", "tree"}
        ``dense`` computes all ``N M`` distances (per axis, ``(M, N)`` arrays) and keeps the few
        within reach — fast for few obstacles; ``tree`` asks a KD-tree of the agents for the
        agents within ``r_k + d_c`` of each centre (``O(M log N + hits)``, for many obstacles).
        ``auto`` uses ``tree`` above ``TREE_OBSTACLES`` obstacles. Both give the same result.
    tree : cKDTree, optional
        A tree already built on ``x`` (used by the ``tree`` method).

    Returns
    -------
    ndarray, shape (N, d)

    Examples
    --------
    >>> u = obstacle_repulsion([[3.0, 0.0]], [[0.0, 0.0]], [2.0], mu_c=1.0, d_c=2.0)
    >>> u.tolist()  # clearance 1: (1/1 - 1/2) / 1 along +x
    [[0.5, 0.0]]
    >>> obstacle_repulsion([[3.0, 0.0]], [[0.0, 0.0]], [2.0], 1.0, 2.0, "center").tolist()
    [[0.0, 0.0]]
    """
    xa = check_positions(x)
    d = xa.shape[1]
    c, r = check_obstacles(centers, radii, d)
    mu_c = check_parameter("mu_c", mu_c, zero=True)
    d_c = check_positive(d_c, "d_c")
    if measure not in ("surface", "center"):
        raise ConsensusInputError("measure", measure, "'surface' or 'center'")
    if method not in ("auto", "dense", "tree"):
        raise ConsensusInputError("method", method, "'auto', 'dense' or 'tree'")
    return obstacle_repulsion_sum(
        xa, c, r, mu_c, d_c, measure, min_distance=min_distance, method=method, tree=tree
    )


def obstacle_repulsion_sum(
    x: Array,
    centers: Array,
    radii: Array,
    mu_c: float,
    d_c: float,
    measure: str = "surface",
    *,
    min_distance: float | None = None,
    method: str = "auto",
    tree: cKDTree | None = None,
) -> Array:
    """Kernel of :func:`obstacle_repulsion` (eqs. 8 and 10) without validation (hot path).

    ``x`` (N, d) float64 (fastest with contiguous columns), ``centers`` (M, d), ``radii`` (M,).

    Examples
    --------
    >>> obstacle_repulsion_sum(np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.array([2.0]),
    ...                        1.0, 2.0).tolist()
    [[0.5, 0.0]]
    """
    n, d = x.shape
    c, r = centers, radii
    m = len(c)
    out = np.zeros((d, n))
    if m == 0 or n == 0:
        return out.T
    reach = d_c + r if measure == "surface" else np.full(m, d_c)
    cols = [np.ascontiguousarray(x[:, a]) for a in range(d)]
    if method == "dense" or (method == "auto" and m <= TREE_OBSTACLES):
        d2 = np.subtract.outer(c[:, 0], cols[0])  # (M, N)
        d2 *= d2
        for a in range(1, d):
            da = np.subtract.outer(c[:, a], cols[a])
            da *= da
            d2 += da
        hit = np.flatnonzero(d2 <= (reach * reach)[:, None])
        ok, ai = np.divmod(hit, n)
    else:
        t = tree if tree is not None else cKDTree(x)
        lists = t.query_ball_point(c, reach, return_sorted=False)
        counts = np.fromiter((len(h) for h in lists), dtype=np.intp, count=m)
        ai = np.fromiter((k for h in lists for k in h), dtype=np.intp, count=int(counts.sum()))
        ok = np.repeat(np.arange(m), counts)
    if len(ai) == 0:
        return out.T
    diff = [cols[a].take(ai) - c[ok, a] for a in range(d)]
    dist = np.sqrt(sum(v * v for v in diff))
    delta = dist - r.take(ok) if measure == "surface" else dist
    mag = repulsion_magnitude(delta, mu_c, d_c, min_distance)
    at_centre = (dist == 0) & (mag > 0)
    full = mag[at_centre]
    scale = _scale_by_distance(mag, dist)
    for a in range(d):
        f = diff[a] * scale
        if a == 0 and len(full):  # direction undefined at the centre: push along axis 0
            f[at_centre] = full
        out[a] = np.bincount(ai, weights=f, minlength=n)
    return out.T


def controller_derivative(z: ArrayLike, e: ArrayLike, a: ArrayLike, b: ArrayLike) -> Array:
    """``dZ/dt = Z A^T + e B^T`` for every follower and axis of the realised ``C(s)`` (eq. 4).

    Parameters
    ----------
    z : array_like, shape (N, d, nc)
        Controller states (layout: module docstring). Fastest when ``z`` is the transpose of a
        C-contiguous ``(nc, d, N)`` array, as in ``leadfollow.sim.dynamics.State``.
    e : array_like, shape (N, d)
        Consensus errors.
    a : array_like, shape (nc, nc); b : array_like, shape (nc, 1)

    Returns
    -------
    ndarray, shape (N, d, nc)
        A view of a C-contiguous ``(nc, d, N)`` array.

    Examples
    --------
    >>> z = np.zeros((1, 2, 1))
    >>> controller_derivative(z, [[1.0, 2.0]], [[-1.0]], [[1.0]])[0, :, 0].tolist()
    [1.0, 2.0]
    """
    za = np.asarray(z, dtype=np.float64)
    ea = np.asarray(e, dtype=np.float64)
    am = np.asarray(a, dtype=np.float64)
    bm = np.asarray(b, dtype=np.float64)
    n, d, nc = za.shape
    if ea.shape != (n, d) or am.shape != (nc, nc) or bm.shape != (nc, 1):
        raise ConsensusInputError(
            "controller", (za.shape, ea.shape, am.shape, bm.shape), "Z (N,d,nc), e (N,d), A, B"
        )
    zt = za.T.reshape(nc, d * n)  # free when za.T is C-contiguous
    out = (am @ zt).reshape(nc, d, n)
    et = ea.T
    for r in range(nc):  # controller order, not agents
        if bm[r, 0] != 0.0:
            out[r] += bm[r, 0] * et
    return out.T


def controller_output(z: ArrayLike, e: ArrayLike, c: ArrayLike, d_mat: ArrayLike) -> Array:
    """``y = Z C^T + D e``, the filtered consensus error; the follower input is ``-k y`` (eq. 4).

    Returns an ``(N, d)`` view of a C-contiguous ``(d, N)`` array.

    Examples
    --------
    >>> controller_output(np.ones((1, 2, 1)), [[1.0, 2.0]], [[3.0]], [[0.5]]).tolist()
    [[3.5, 4.0]]
    """
    za = np.asarray(z, dtype=np.float64)
    ea = np.asarray(e, dtype=np.float64)
    cm = np.asarray(c, dtype=np.float64)
    dm = np.asarray(d_mat, dtype=np.float64)
    n, d, nc = za.shape
    if ea.shape != (n, d) or cm.shape != (1, nc) or dm.shape != (1, 1):
        raise ConsensusInputError(
            "controller", (za.shape, ea.shape, cm.shape, dm.shape), "Z (N,d,nc), e (N,d), C, D"
        )
    zt = za.T  # (nc, d, N)
    y = np.zeros((d, n))
    for r in range(nc):
        if cm[0, r] != 0.0:
            y += cm[0, r] * zt[r]
    if dm[0, 0] != 0.0:
        y += dm[0, 0] * ea.T
    return y.T
