"""Gain analysis of a scenario or of an ad-hoc edge list: C(s), graph, k -> the k* report.

This module composes :mod:`consensus` for the ``gain`` command, the ``figure gain`` plot and the
notebook; the CLI only parses its arguments and prints what is here.

* :func:`analyse_scenario`: the scenario's C(s) and k on its *initial* graph, the rho-disk graph
  of the leader's start and the followers' start positions (:func:`scenario_graph`), plus the
  bounds over every 0/1 graph on N followers (switching).
* :func:`analyse_edges`: C(s) from coefficients and a graph from an edge list, node 0 the
  leader and 1..N the followers (``"0-1,1-2"`` or pairs), optional weights.

Both return a :class:`GainAnalysis`: the :class:`leadfollow.consensus.gain.GainReport` plus what
the report
was computed from (controller, adjacency, eigenvalues of H, the closed-loop poles' largest
real part at k). Without a gain ``k`` the report holds the k-free bounds only and
:meth:`GainAnalysis.to_dict` gives ``null`` for every k verdict.

Scale. Up to :data:`leadfollow.consensus.graph.DENSE_LIMIT` followers everything is dense and
complete: every eigenvalue of H, and the closed-loop poles of every mode (the roots of
``s d(s) + k lambda n(s)``, :func:`leadfollow.consensus.closed_loop.modal_poles`). Above it the
graph is a ``scipy.sparse`` matrix (the initial disk graph from a KD-tree, never an N x N
array), only lambda_min and lambda_max of H are computed (sparse Lanczos, Gershgorin as the
check and fallback), the poles are those of the two extreme modes, and the stability verdict
covers every mode because all eigenvalues lie in ``[lambda_min, lambda_max]``.

Examples
--------
>>> a = analyse_edges([1], [1, 2, 1], "0-1,1-2,2-3,3-4", k=0.5, switching=False)
>>> round(a.report.lambda_max, 5), round(a.report.k_star, 6), a.report.k_ok
(3.53209, 0.566237, True)
>>> d = analyse_edges([1], [1, 1], [(0, 1)], switching=False).to_dict()
>>> d["k_star"], d["k"], d["k_ok"]
(None, None, None)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.closed_loop import modal_poles
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import GainReport, analyse, gain_margin
from leadfollow.consensus.graph import (
    DENSE_LIMIT,
    adjacency_from_edges,
    disk_adjacency,
    extreme_eigenvalues,
    grounded_laplacian,
    grounded_laplacian_sparse,
    sparse_adjacency,
    spectrum_bounds,
)
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from leadfollow.sim.scenario import Scenario, initial_positions
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

__all__ = [
    "MAX_MAGNITUDE",
    "GainAnalysis",
    "analyse_edges",
    "analyse_scenario",
    "check_conditioning",
    "check_magnitudes",
    "pole_loci",
    "reference_k",
    "scenario_graph",
    "stable_k_intervals",
]


# ---------------------------------------------------------------------------------------
# The analysis
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GainAnalysis:
    """A :class:`leadfollow.consensus.gain.GainReport` with what it was computed from.

    Attributes
    ----------
    report : GainReport
        Analysed without a gain when ``k`` is None (its k verdicts are then None).
    k : float or None
        The gain analysed (None: bounds only).
    controller : Controller
    adjacency : ndarray, shape (N + 1, N + 1)
        Node 0 is the leader.
    edges : tuple of (int, int)
        The graph's edges ``i < j``.
    weights : tuple of float
        One per edge.
    eigenvalues : ndarray, shape (N,) or (2,)
        Spectrum of the grounded Laplacian H, ascending; only ``(lambda_min, lambda_max)``
        when ``spectrum_complete`` is False (N above ``DENSE_LIMIT``).
    pinned : tuple of int
        Followers the leader talks to.
    switching_interval : (float, float)
        ``(lambda_lo, lambda_hi)`` covered by the switching certificate and by
        ``k_star_all_graphs`` (``lambda_hi = (N + 1) w_max``).
    max_real_pole : float or None
        Largest real part of the network's closed-loop poles at k (None without k): a
        floating-point cross-check of the exact verdicts, over every mode (complete
        spectrum) or over the modes at lambda_min and lambda_max.
    source : str
        ``"scenario"`` or ``"edges"``.
    scenario : str or None
        Scenario name.
    rho : float or None
        The scenario's communication radius.
    positions : ndarray or None, shape (N + 1, d)
        Leader start (row 0) and follower start positions in scenario mode.
    spectrum_complete : bool
        ``eigenvalues`` holds every eigenvalue of H (dense analysis).

    ``adjacency`` is a ``scipy.sparse`` array when N is above ``DENSE_LIMIT``.

    Examples
    --------
    >>> a = analyse_edges([1], [1, 2, 1], "0-1,1-2", k=0.5, switching=False)
    >>> a.edges, a.pinned, a.eigenvalues.round(3).tolist(), a.report.k_ok
    (((0, 1), (1, 2)), (1,), [0.382, 2.618], True)
    """

    report: GainReport
    k: float | None
    controller: Controller
    adjacency: NDArray[np.float64]
    edges: tuple[tuple[int, int], ...]
    weights: tuple[float, ...]
    eigenvalues: NDArray[np.float64]
    pinned: tuple[int, ...]
    switching_interval: tuple[float, float]
    max_real_pole: float | None
    source: str
    scenario: str | None = None
    rho: float | None = None
    positions: NDArray[np.float64] | None = None
    spectrum_complete: bool = True

    @property
    def H(self) -> Any:
        """The grounded Laplacian, shape (N, N) (``scipy.sparse`` when the adjacency is)."""
        if sparse.issparse(self.adjacency):
            return grounded_laplacian_sparse(self.adjacency)
        return grounded_laplacian(self.adjacency)

    @property
    def leader_nearest(self) -> float | None:
        """Distance from the leader's start to the nearest follower (scenario mode)."""
        if self.positions is None or len(self.positions) < 2:
            return None
        return float(np.min(np.linalg.norm(self.positions[1:] - self.positions[0], axis=1)))

    def to_dict(self) -> dict[str, Any]:
        """One JSON-ready object: the report's fields (``inf`` -> None) and the inputs.

        Without k, ``k``, ``k_ok``, ``k_ok_all_graphs``, ``k_ok_switching`` and
        ``closed_loop_stable`` are None and ``reason`` states the bounds only.

        Examples
        --------
        >>> d = analyse_edges([1], [1, 2, 1], "0-1,1-2", k=0.1, switching=False).to_dict()
        >>> d["sni"], d["k_ok"], d["edges"], d["pinned"]
        (True, True, [[0, 1], [1, 2]], [1])
        """
        d = self.report.to_dict()
        d.update(
            source=self.source,
            scenario=self.scenario,
            controller=str(self.controller),
            num=list(self.controller.num),
            den=list(self.controller.den),
            edges=[list(e) for e in self.edges],
            weights=list(self.weights),
            pinned=list(self.pinned),
            eigenvalues=[float(v) for v in self.eigenvalues],
            switching_interval=list(self.switching_interval),
            max_real_pole=self.max_real_pole,
            rho=self.rho,
            spectrum_complete=self.spectrum_complete,
        )
        return _finite(d)


def _finite(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def reference_k(report: GainReport) -> float:
    """A placeholder gain when none is given: ``k*/2`` if finite and positive, else 1.

    Examples
    --------
    >>> a = analyse_edges([1], [1, 2, 1], "0-1", switching=False)
    >>> reference_k(a.report)
    1.0
    """
    ks = report.k_star
    return ks / 2 if 0 < ks < math.inf else 1.0


def _edges_of(A: Any) -> tuple[tuple[tuple[int, int], ...], tuple[float, ...]]:
    if sparse.issparse(A):
        up = sparse.triu(sparse.coo_array(A), 1).tocoo()
        order = np.lexsort((up.col, up.row))
        iu, ju, w = up.row[order], up.col[order], up.data[order]
    else:
        iu, ju = np.nonzero(np.triu(A, 1))
        w = A[iu, ju]
    return (
        tuple(zip(iu.tolist(), ju.tolist(), strict=True)),
        tuple(float(v) for v in w.tolist()),
    )


#: Largest magnitude accepted for k, the edge weights and the coefficients of C(s) relative to
#: the leading denominator coefficient: beyond it the closed-loop matrices and the switching
#: SDP overflow or lose every digit (cvxpy "Problem data contains NaN or Inf").
MAX_MAGNITUDE = 1e12


def check_conditioning(
    num: Sequence[float],
    den: Sequence[float],
    k: float | None = None,
    *,
    prefix: str = "controller.",
    k_field: str = "k",
) -> None:
    """Refuse finite inputs whose arithmetic would not be: a C(s) whose coefficients, divided
    by the leading denominator coefficient, exceed :data:`MAX_MAGNITUDE`, or a k with
    ``k * max(1, |num| / |den[0]|)`` above it. The message names the input.

    Examples
    --------
    >>> check_conditioning([1e308], [1e-308, 1, 1])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: controller.den: got [1e-308, 1.0, 1.0]; ...
    >>> check_conditioning([1], [1, 1], k=1e308)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: k: got 1e+308; expected a gain with k ...
    """
    try:
        lead = float(den[0])
        nums = [abs(float(v)) for v in num]
        dens = [abs(float(v)) for v in den]
    except (TypeError, ValueError, IndexError):
        return  # malformed: the controller's own validation reports it
    if lead == 0 or not all(math.isfinite(v) for v in nums + dens):
        return
    for name, values, raw in (("den", dens, den), ("num", nums, num)):
        with np.errstate(over="ignore"):
            ratio = max(v / abs(lead) for v in values)
        if not ratio <= MAX_MAGNITUDE:
            raise ConsensusInputError(
                f"{prefix}{name}",
                [float(v) for v in raw],
                f"coefficients at most {MAX_MAGNITUDE:g} times the leading one "
                f"(|{name}[i] / den[0]| up to {ratio:.3g}: ill-conditioned)",
            )
    if k is not None and isinstance(k, int | float) and math.isfinite(k):
        scale = max(1.0, max(nums) / abs(lead))
        if abs(k) * scale > MAX_MAGNITUDE:
            raise ConsensusInputError(
                k_field,
                k,
                f"a gain with k * max(1, |num| / |den[0]|) at most {MAX_MAGNITUDE:g} "
                f"(here {abs(k) * scale:.3g}; larger gains overflow the closed-loop analysis)",
            )


def check_magnitudes(scenario: Scenario) -> None:
    """:func:`check_conditioning` for a scenario's C(s) and ``control.k``."""
    c = scenario.control
    check_conditioning(c.num, c.den, c.k, prefix="control.controller.", k_field="control.k")


def _check_optional_k(k: Any) -> float | None:
    if k is None:
        return None
    if isinstance(k, bool) or not isinstance(k, int | float) or not (0 < float(k) < math.inf):
        raise ConsensusInputError("k", k, "a positive finite gain")
    return float(k)


def _build(
    controller: Controller,
    A: NDArray[np.float64],
    k: float | None,
    *,
    switching: bool,
    source: str,
    scenario: str | None = None,
    rho: float | None = None,
    positions: NDArray[np.float64] | None = None,
) -> GainAnalysis:
    if not sparse.issparse(A) and A.shape[0] - 1 > DENSE_LIMIT:
        A = sparse.csr_array(A)
    big = sparse.issparse(A)
    eig: NDArray[np.float64]
    positive: NDArray[np.float64]
    pin: NDArray[np.float64]
    if big:
        report = analyse(controller, A, k, switching=switching)
        S: Any = A
        eig = np.array([report.lambda_min, report.lambda_max])
        positive = np.asarray(S.data[S.data > 0])
        pin = np.asarray(S[[0], :].toarray()).ravel()[1:]
    else:
        D = np.asarray(A)
        spec = extreme_eigenvalues(grounded_laplacian(D))  # once: the report uses it too
        report = analyse(controller, A, k, switching=switching, spectrum=spec)
        assert spec.eigenvalues is not None
        eig = spec.eigenvalues.copy()
        positive = D[D > 0]
        pin = D[0, 1:]
    eig[np.abs(eig) <= 1e-12 * max(1.0, float(np.abs(eig).max()))] = 0.0  # rounding of a zero
    w_max = float(positive.max()) if positive.size else 1.0
    w_min = float(positive.min()) if positive.size else 1.0
    interval = spectrum_bounds(A.shape[0] - 1, w_min, w_max)
    max_re = None
    if k is not None:
        max_re = float(np.max(modal_poles(controller, k, np.maximum(eig, 0.0)).real))
    edges, weights = _edges_of(A)
    return GainAnalysis(
        report=report,
        k=k,
        controller=controller,
        adjacency=A,
        edges=edges,
        weights=weights,
        eigenvalues=eig,
        pinned=tuple((np.flatnonzero(pin > 0) + 1).tolist()),
        switching_interval=(float(interval[0]), float(interval[1])),
        max_real_pole=max_re,
        source=source,
        scenario=scenario,
        rho=rho,
        positions=positions,
        spectrum_complete=not big,
    )


def scenario_graph(
    scenario: Scenario, positions: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], Any]:
    """The initial graph: ``(positions, adjacency)`` of the rho-disk graph at t = 0.

    ``positions`` stacks the leader's start (row 0) and the followers' start positions
    (:func:`leadfollow.sim.scenario.initial_positions`, or ``positions`` when given), shape
    (N + 1, d). The adjacency is dense up to ``DENSE_LIMIT`` followers, else a
    ``scipy.sparse`` array built from KD-tree neighbour pairs (O(N log N)).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> x, A = scenario_graph(load_scenario("paper"))
    >>> x.shape, A.shape
    ((5, 2), (5, 5))
    """
    followers = initial_positions(scenario) if positions is None else np.asarray(positions)
    leader = np.asarray(scenario.leader.start, dtype=float)
    pts = np.vstack([leader[None, :], followers])
    rho = scenario.control.rho
    if len(followers) <= DENSE_LIMIT:
        return pts, disk_adjacency(pts, rho)
    i, j = radius_pairs(followers, rho, method="tree")  # one query: no compiled kernels
    return pts, sparse_adjacency(len(followers), i, j, leader_links(followers, leader, rho))


def analyse_scenario(
    scenario: Scenario,
    k: float | None = None,
    *,
    switching: bool = True,
    positions: NDArray[np.float64] | None = None,
) -> GainAnalysis:
    """The scenario's C(s) and k (or ``k``) on its initial disk graph, and for switching.

    Parameters
    ----------
    scenario : Scenario
    k : float, optional
        Override the scenario's ``control.k``.
    switching : bool
        Run the switching certificate (an SDP bisection, ~0.1 s).
    positions : ndarray, shape (N, d), optional
        The followers' spawn, already drawn and with the scenario's magnitudes already
        checked (``leadfollow.sim.admission.admit``: each is done once there).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> a = analyse_scenario(load_scenario("paper"), switching=False)
    >>> a.report.sni, a.report.n_followers, a.source
    (True, 4, 'scenario')
    """
    from leadfollow.sim.budget import check_gain_size

    c = scenario.control
    kk: float | None = c.k if k is None else k
    if positions is None:
        check_conditioning(c.num, c.den, prefix="control.controller.")
        kk = _check_optional_k(kk)
        check_conditioning(c.num, c.den, kk, k_field="control.k" if k is None else "k")
    ctrl = Controller.from_coefficients(c.num, c.den)
    check_gain_size(scenario.followers.count, ctrl.A.shape[0], "followers.count")
    pts, A = scenario_graph(scenario, positions)
    return _build(
        ctrl,
        A,
        kk,
        switching=switching,
        source="scenario",
        scenario=scenario.name,
        rho=float(scenario.control.rho),
        positions=pts,
    )


def analyse_edges(
    num: ArrayLike,
    den: ArrayLike,
    edges: str | Sequence[Sequence[int]],
    *,
    k: float | None = None,
    weights: Sequence[float] | None = None,
    n_followers: int | None = None,
    switching: bool = True,
) -> GainAnalysis:
    """C(s) = num/den on the graph of an edge list (node 0 = leader, 1..N followers).

    Parameters
    ----------
    num, den : sequence of float
        Coefficients, highest power first.
    edges : str or sequence of (i, j)
        ``"0-1,1-2"`` or pairs.
    k : float, optional
        The gain to judge (None: bounds only).
    weights : sequence of float, optional
        One non-negative weight per edge (default 1).
    n_followers : int, optional
        N. Default: the largest node index; then every node 0..N must be in some edge (a gap
        is taken for a typo; pass ``n_followers`` to include isolated followers).
    switching : bool
        Also compute the switching certificate (an SDP bisection).

    Returns
    -------
    GainAnalysis

    Raises
    ------
    ConsensusInputError
        Bad coefficients or edges, edges naming missing nodes, negative weights, k <= 0.

    Examples
    --------
    >>> a = analyse_edges([1], [1, 2, 1], "0-1,2-3", n_followers=3, k=0.1, switching=False)
    >>> a.report.unpinned
    (2, 3)
    >>> analyse_edges([1], [1, 1], "0-1,1-3")
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: edges: got '0-1,1-3'; expected every node 0..3
    in \
some edge (node 2 is in none; give the number of followers to include isolated ones)
    """
    kk = _check_optional_k(k)
    check_conditioning(list(num), list(den), kk)  # type: ignore[arg-type]
    ctrl = Controller.from_coefficients(num, den)
    pairs = _edge_pairs(edges)
    if weights is not None:
        big = [w for w in weights if isinstance(w, int | float) and abs(w) > MAX_MAGNITUDE]
        if big:
            raise ConsensusInputError("weights", big[0], f"a weight at most {MAX_MAGNITUDE:g}")
    n_nodes = _node_count(edges, pairs, n_followers, ctrl.A.shape[0])
    A = adjacency_from_edges(n_nodes, pairs, weights)
    return _build(ctrl, A, kk, switching=switching, source="edges")


def _edge_pairs(edges: str | Sequence[Sequence[int]]) -> tuple[tuple[int, ...], ...]:
    """The edges as index pairs (``"0-1,1-2"`` parsed), at least one."""
    pairs: tuple[tuple[int, ...], ...]
    if isinstance(edges, str):
        from leadfollow.sim.commands.gain_args import parse_edges

        pairs = parse_edges(edges)
    else:
        pairs = tuple(tuple(e) for e in edges)
    if not pairs:
        raise ConsensusInputError("edges", edges, "at least one edge")
    return pairs


def _node_count(
    edges: str | Sequence[Sequence[int]],
    pairs: tuple[tuple[int, ...], ...],
    n_followers: int | None,
    order: int,
) -> int:
    """N + 1: from ``n_followers``, else the largest node of the edges (every node in one)."""
    from leadfollow.sim.budget import check_gain_size

    if n_followers is not None:
        if isinstance(n_followers, bool) or not isinstance(n_followers, int) or n_followers < 1:
            raise ConsensusInputError("followers", n_followers, "an integer >= 1")
        check_gain_size(n_followers, order, "followers", dense=True)
        return n_followers + 1
    flat = [v for e in pairs for v in e if isinstance(v, int)]
    top = max(flat, default=0)
    if top < 1:
        raise ConsensusInputError("edges", edges, "at least one follower (nodes 1..N)")
    check_gain_size(top, order, "edges", dense=True)
    named = set(flat)
    missing = [v for v in range(top + 1) if v not in named]
    if missing:
        who = ", ".join(str(v) for v in missing[:5])
        who += f", ... ({len(missing)} nodes)" if len(missing) > 5 else ""
        raise ConsensusInputError(
            "edges",
            edges if isinstance(edges, str) else [list(e) for e in pairs],
            f"every node 0..{top} in some edge (node {who} is in none; give the number of "
            "followers to include isolated ones)",
        )
    return top + 1


def pole_loci(
    analysis: GainAnalysis, k_max: float | None = None, n: int = 200
) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
    """Closed-loop poles against k, mode by mode
    (:func:`leadfollow.consensus.closed_loop.modal_poles` over ``analysis.eigenvalues``: the
    eigenvalues of the dense closed-loop matrix for a complete spectrum, the two extreme modes
    otherwise).

    The grid runs over ``(0, k_max]``; default ``k_max = 1.5 k*`` when k* is finite and
    positive, else 1.5 times the largest of k, ``k_star_all_graphs`` (if finite) and 1.

    Returns
    -------
    ks : ndarray, shape (n,)
    poles : ndarray, shape (n, N (order + 1))

    Examples
    --------
    >>> a = analyse_edges([1], [1, 2, 1], "0-1", switching=False)
    >>> ks, poles = pole_loci(a, n=5)
    >>> float(ks[-1]), poles.shape
    (3.0, (5, 3))
    """
    r = analysis.report
    if k_max is None:
        if 0 < r.k_star < math.inf:
            k_max = 1.5 * r.k_star
        else:
            cands = [1.0, analysis.k or 0.0]
            if math.isfinite(r.k_star_all_graphs):
                cands.append(r.k_star_all_graphs)
            k_max = 1.5 * max(cands)
    ks = np.linspace(k_max / n, k_max, n)
    lams = np.maximum(analysis.eigenvalues, 0.0)
    poles = np.array([modal_poles(analysis.controller, k, lams).ravel() for k in ks])
    return ks, poles


def stable_k_intervals(analysis: GainAnalysis) -> tuple[tuple[float, float], ...]:
    """Every k > 0 for which the network on this graph is stable, as open intervals.

    The network is stable at k iff every ``k lambda_i`` (eigenvalues of H) lies in a stable
    interval of the loop gain (:attr:`leadfollow.consensus.gain.GainMargin.stable_intervals`),
    so the set is the intersection over i of those intervals divided by ``lambda_i``. It is
    ``((0, k*),)`` for the usual loop; a conditionally stable loop adds or shifts intervals.
    Empty when H is singular.

    Examples
    --------
    >>> stable_k_intervals(analyse_edges([1], [1, 2, 1], "0-1", switching=False))
    ((0.0, 2.0),)
    >>> a = analyse_edges([1, 0.2, 0.01], [1, 1, 0, 0], "0-1", switching=False)
    >>> stable_k_intervals(a)
    ((0.0625, inf),)
    """
    eig = [float(v) for v in analysis.eigenvalues]
    if not eig or min(eig) <= 0:
        return ()
    loop = gain_margin(analysis.controller).stable_intervals
    current: list[tuple[float, float]] = [(0.0, math.inf)]
    for lam in eig:
        scaled = [(lo / lam, hi / lam) for lo, hi in loop]
        current = [
            (max(a, c), min(b, d)) for a, b in current for c, d in scaled if max(a, c) < min(b, d)
        ]
    return tuple(sorted(current))
