"""The gain bound k* of Theorem 1: exact gain margin of C(s)/s, k* = GM / lambda_max(H).

Model. Followers ``x_i' = u_i``, leader ``x_0`` (constant for the analysis), and the protocol

    u = -k C(s) [ L x + D_0 (x - 1 x_0) ],   D_0 = diag(a_i0),   C(s) = n(s)/d(s).

**Sign.** The paper prints eq. (4) with ``+``: ``u = +k C(s) [...]``. Then every loop below reads
``s d(s) - k lambda n(s)``, which is negative at s = 0 (when C(0) > 0) and positive for large
real s, so it has a positive real root: unstable for *every* k > 0. The working law is the
negative-feedback one above. The proof's claims "asymptotically stable for all
k in (0, inf)" and "k in (0, k*]" are also wrong: k* is finite whenever GM is, and at
k = k* there are closed-loop poles on the imaginary axis, so the interval is open.

**Splitting.** ``L 1 = 0``, so the error ``e = x - 1 x_0`` obeys ``s E = -k C(s) H E`` with the
grounded Laplacian ``H = L_f + D_0`` (:func:`leadfollow.consensus.graph.grounded_laplacian`). With
``H = U Lambda U^T`` the loop splits into N scalar loops ``1 + k lambda_m C(s)/s = 0``, i.e.

    s d(s) + K n(s) = 0,   K = k lambda_m.

A root crosses the imaginary axis at ``s = jw`` (w > 0) iff ``K = -jw / C(jw)`` is real and
positive, i.e. ``Re C(jw) = 0`` and ``Im C(jw) < 0``, at ``K = w / |C(jw)|``. With
``n(jw) d(-jw) = Pr(x) + j w q(x)`` and ``|d(jw)|^2 = D(x)`` (``x = w^2``) this is: x a positive
root of Pr with ``q(x) < 0``, and ``K = D(x) / (-q(x))``. Roots at s = 0 need ``n(0) = 0``.
Between consecutive critical gains the number of unstable roots is constant, so the exact
set of stabilising K is found by one exact Routh test per gap (:class:`GainMargin`).

The loop is stable for small K > 0 when d is Hurwitz and C(0) > 0 (the root leaving s = 0 is
``s ~ -K C(0)``); it can also be when d has imaginary-axis poles (e.g. a PI controller), which
the Routh tests decide. The gain margin GM is the end of the stable interval ``(0, GM)``
(``inf`` if the loop never loses stability, 0 if it is not stable for small K), and for one
fixed graph

    the network is stable for every 0 < k < k* = GM / lambda_max(H);  at k = k* it is not.

For ``k > k*`` it is unstable too unless the loop is *conditionally* stable (stabilising K
beyond GM, :attr:`GainMargin.stable_intervals`); :attr:`GainReport.closed_loop_stable` checks
the actual k. H singular (some follower group unpinned) leaves a pole at s = 0 for every k:
consensus to the leader is impossible.

Worked values (Routh on ``s d + K n``): ``1/(s+1)``: never unstable, GM = inf.
``1/(s+1)^2``: ``s^3 + 2 s^2 + s + K``, GM = 2. ``wn^2/(s^2 + 2 zeta wn s + wn^2)``: GM = 2 zeta wn.
``(0.1 s + 1)/(s^2 + 0.2 s + 1)``: ``s^3 + 0.2 s^2 + (1 + 0.1 K) s + K``, GM = 10/49.

Examples
--------
>>> from leadfollow.consensus.controller import Controller
>>> from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian
>>> c = Controller([1], [1, 2, 1])
>>> gain_margin(c).gm
2.0
>>> H = grounded_laplacian(adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)]))
>>> round(k_star(c, H), 6)
0.566237
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Any

import control
import numpy as np
from leadfollow.consensus.closed_loop import as_controller, check_gain_value, closed_loop_matrix
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.graph import (
    DENSE_LIMIT,
    ExtremeEigenvalues,
    adjacency_from_grounded,
    extreme_eigenvalues,
    grounded_laplacian,
    grounded_laplacian_sparse,
    lambda_max,
    spectrum_bounds,
    unpinned_components,
    validate_adjacency,
    validate_sparse_adjacency,
)
from leadfollow.consensus.polynomials import (
    Poly,
    count_roots,
    evaluate,
    frequency_polys,
    from_high,
    poly_gcd,
    positive_roots,
    routh_hurwitz,
    sign_at,
    square_free,
)
from leadfollow.consensus.sni import sni_test
from leadfollow.consensus.switching import certified_gain, certify
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

__all__ = [
    "GainMargin",
    "GainReport",
    "analyse",
    "as_controller",
    "closed_loop_matrix",
    "gain_margin",
    "k_star",
]


@dataclass(frozen=True)
class GainMargin:
    """Exact gain analysis of the loop ``G(s) = C(s)/s`` under gain K > 0.

    Attributes
    ----------
    gm : float
        End of the stable interval ``(0, gm)``; ``math.inf`` when the loop never loses
        stability; ``0.0`` when it is not stable for small K.
    crossover_frequency : float or None
        The w where the loop loses stability at K = gm (phase crossover), None if gm is 0/inf.
    critical_gains : tuple of float
        Every K > 0 with a closed-loop pole at ``s = jw``, w > 0, ascending.
    critical_frequencies : tuple of float
        The matching w.
    stable_intervals : tuple of (float, float)
        Open intervals of K > 0 with a Hurwitz closed loop (``inf`` allowed as right end).
    small_gain_stable : bool
        The first stable interval starts at K = 0.
    gm_control : float
        Smallest gain margin among all negative-real-axis crossings reported by
        ``control.stability_margins(C/s, returnall=True)`` (inf if none): a floating-point
        cross-check of ``critical_gains[0]``. (Its default return is the margin *closest to
        1 in log scale*, not the smallest, hence ``returnall``.)
    """

    gm: float
    crossover_frequency: float | None
    critical_gains: tuple[float, ...]
    critical_frequencies: tuple[float, ...]
    stable_intervals: tuple[tuple[float, float], ...]
    small_gain_stable: bool
    gm_control: float


def _closed_loop_hurwitz(num: Poly, den: Poly, gain: Fraction) -> bool:
    """Exact Routh test of ``s d(s) + K n(s)``."""
    sd = [Fraction(0), *den]
    poly = [a + gain * (num[i] if i < len(num) else 0) for i, a in enumerate(sd)]
    return routh_hurwitz(poly)


def _crossings(num: Poly, den: Poly) -> list[tuple[float, float]]:
    """``(K, w)`` for every imaginary-axis crossing ``s = jw``, w > 0, K > 0; ascending K."""
    pr, q, dmag = frequency_polys(num, den)
    if not pr or not q:
        return []
    pr_sf = square_free(pr)
    common = poly_gcd(pr_sf, q)
    out: list[tuple[float, float]] = []
    for a, b in positive_roots(pr):
        if a == b:
            x = a
            if evaluate(q, x) == 0:
                continue
        else:
            if len(common) > 1 and count_roots(common, a, b) > 0:
                continue  # C(jw) = 0 there: K would be infinite
            # shrink (a, b) until q keeps one sign on it
            while sign_at(q, a) == 0 or sign_at(q, b) == 0 or count_roots(q, a, b) > 0:
                m = (a + b) / 2
                if evaluate(pr_sf, m) == 0:
                    a = b = m
                    break
                if sign_at(pr_sf, m) == sign_at(pr_sf, a):
                    a = m
                else:
                    b = m
            x = (a + b) / 2
        qx = evaluate(q, x)
        if qx >= 0:
            continue
        gain = float(evaluate(dmag, x) / -qx)
        out.append((gain, math.sqrt(float(x))))
    return sorted(out)


def _control_gm(c: Controller) -> float:
    loop = c.tf * control.tf([1], [1, 0])
    try:
        gms = np.atleast_1d(control.stability_margins(loop, returnall=True)[0])
    except Exception:  # pragma: no cover - the cross-check must never break the analysis
        return math.nan
    gms = gms[np.isfinite(gms) & (gms > 0)]
    return float(gms.min()) if gms.size else math.inf


@lru_cache(maxsize=256)
def _gain_margin_cached(c: Controller) -> GainMargin:
    num, den = from_high(c.num), from_high(c.den)
    cross = _crossings(num, den)
    gains: list[float] = []
    freqs: list[float] = []
    for kk, w in cross:
        if gains and math.isclose(kk, gains[-1], rel_tol=1e-12):
            continue
        gains.append(kk)
        freqs.append(w)
    edges = [0.0, *gains, math.inf]
    intervals: list[tuple[float, float]] = []
    for lo, hi in itertools.pairwise(edges):
        if hi == math.inf:
            test = Fraction(2 * lo) if lo > 0 else Fraction(1)
        else:
            test = (Fraction(lo) + Fraction(hi)) / 2
        if _closed_loop_hurwitz(num, den, test):
            intervals.append((lo, hi))
    small = bool(intervals) and intervals[0][0] == 0.0
    gm = intervals[0][1] if small else 0.0
    wc = freqs[gains.index(gm)] if small and gm != math.inf else None
    return GainMargin(
        gm=gm,
        crossover_frequency=wc,
        critical_gains=tuple(gains),
        critical_frequencies=tuple(freqs),
        stable_intervals=tuple(intervals),
        small_gain_stable=small,
        gm_control=_control_gm(c),
    )


def gain_margin(controller: Any) -> GainMargin:
    """Exact gain margin of ``C(s)/s`` (Sturm root isolation and Routh tests in rationals).

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)

    Returns
    -------
    GainMargin

    Examples
    --------
    >>> gm = gain_margin(([0.1, 1], [1, 0.2, 1]))
    >>> round(gm.gm, 12) == round(10 / 49, 12), round(gm.crossover_frequency, 6)
    (True, 1.010153)
    >>> gain_margin(([1], [1, 1])).gm
    inf
    """
    return _gain_margin_cached(as_controller(controller))


def _grounded(H: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(A, H)`` from a grounded Laplacian, validated."""
    A = adjacency_from_grounded(H)
    return A, grounded_laplacian(A)


def k_star(controller: Any, H: ArrayLike) -> float:
    """``GM / lambda_max(H)``; ``inf`` if GM is; ``0.0`` if H is singular or GM = 0.

    H may be a ``scipy.sparse`` matrix (lambda_max by Lanczos for large H).

    Examples
    --------
    >>> k_star(([1], [1, 1]), [[1.0]])
    inf
    >>> k_star(([4], [1, 2, 4]), [[1.0, 0.0], [0.0, 1.0]])
    2.0
    >>> k_star(([4], [1, 2, 4]), sparse.csr_array([[1.0, 0.0], [0.0, 1.0]]))
    2.0
    """
    gm = gain_margin(controller).gm
    if sparse.issparse(H):
        h = sparse.csr_array(H, dtype=float)
        n = h.shape[0]
        off = -(h - sparse.diags_array(h.diagonal()))
        pin = np.asarray(h.sum(axis=1)).ravel()
        pin[np.abs(pin) <= 1e-12 * max(1.0, float(np.abs(h.data).max(initial=0.0)))] = 0.0
        if (off.nnz and off.data.min() < 0) or pin.min(initial=0.0) < 0:
            raise ConsensusInputError(
                "H", "positive off-diagonal or negative row sums", "a grounded Laplacian"
            )
        A = sparse.bmat(
            [[None, sparse.csr_array(pin[None, :])], [sparse.csr_array(pin[:, None]), off]]
        )
        A = sparse.csr_array(A, shape=(n + 1, n + 1))
        unpinned = unpinned_components(A)
    else:
        A, h = _grounded(H)
        unpinned = unpinned_components(A)
    if unpinned or gm == 0.0:
        return 0.0
    return gm / lambda_max(h)


def _json(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        f = float(v)
        return None if math.isinf(f) or math.isnan(f) else f
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, tuple | list):
        return [_json(x) for x in v]
    if isinstance(v, dict):
        return {k: _json(x) for k, x in v.items()}
    return v


@dataclass(frozen=True)
class GainReport:
    """Everything :func:`analyse` knows about one controller, graph and gain.

    Attributes
    ----------
    sni, sni_reason : bool, str
        Exact SNI verdict (with C(0) > 0), :func:`leadfollow.consensus.sni.sni_test`.
    lambda_max : float
        Largest eigenvalue of the grounded Laplacian H.
    gain_margin, crossover_frequency : float, float or None
        Of the loop C(s)/s (:func:`~leadfollow.consensus.gain.gain_margin`).
    k_star : float
        ``GM / lambda_max`` (``inf`` allowed; 0 when H is singular or the loop is not
        stable for small gains).
    k_star_all_graphs : float
        ``GM / ((N + 1) w_max)``: every connected pinned graph with weights <= w_max is
        stable on its own for k below it. Necessary, *not* sufficient, under switching.
    k_certified_switching : float or None
        Largest k certified for arbitrary switching among connected pinned graphs by a
        common quadratic Lyapunov function (:func:`leadfollow.consensus.switching.certified_gain`);
        None when not computed; 0.0 when nothing could be certified (large N: lambda_lo -> 0).
    k, k_ok, k_ok_all_graphs : float, bool, bool
        ``0 < k < k_star`` and ``0 < k < k_star_all_graphs`` (None when analysed without k).
    k_ok_switching : bool or None
        A common Lyapunov certificate exists at this k (None when not computed).
    unpinned : tuple of int
        Followers (1..N) with no path to the leader.
    n_followers : int
    closed_loop_stable : bool or None
        (None without k.) Every ``k lambda_m`` lies in a stabilising interval of the loop
        (exact in the loop, floating point in the eigenvalues of H); equals ``k_ok`` unless the loop
        is conditionally stable. For a large graph (only the extremes of the spectrum
        known) it asks that all of ``[k lambda_min, k lambda_max]`` lie in one stabilising
        interval, which is exact for a loop with one stable interval.
    reason : str
        Human-readable summary of k* and of the verdict at k.
    lambda_min : float
        Smallest eigenvalue of H (0 when H is singular).
    lambda_min_exact : bool
        False when ``lambda_min`` is only the lower bound 0 (its sparse solves failed).
    lambda_method : str
        How the spectrum was obtained (:func:`leadfollow.consensus.graph.extreme_eigenvalues`):
        ``"dense"`` (every eigenvalue, exact to rounding, N <= ``DENSE_LIMIT``), ``"lanczos"``
        (sparse ``eigsh``, exact to ``lambda_residual``) or ``"gershgorin"`` (a bound:
        ``lambda_max`` is then an upper bound and ``k_star`` a lower bound).
    lambda_gershgorin : float
        ``max_i sum_j |H_ij|``, a guaranteed upper bound on ``lambda_max``.
    lambda_residual : float
        ``||H v - lambda_max v||`` of the computed eigenvector (0 when dense).
    switching_search : tuple of float
        ``(k_floor, k_upper)``: the range the switching bisection searched (empty when not
        computed); ``k_certified_switching = 0`` means nothing in it was certified.
    switching_solves : int
        SDP solves the bisection spent (0 when not computed).

    Examples
    --------
    >>> from leadfollow.consensus.graph import adjacency_from_edges
    >>> A = adjacency_from_edges(3, [(0, 1), (1, 2)])  # leader - 1 - 2: a pinned path
    >>> r = analyse(([1.0], [1.0, 2.0, 1.0]), A, 0.5, switching=False)
    >>> r.sni, r.gain_margin, round(r.k_star, 4), r.k_ok
    (True, 2.0, 0.7639, True)
    """

    sni: bool
    sni_reason: str
    lambda_max: float
    gain_margin: float
    crossover_frequency: float | None
    k_star: float
    k_star_all_graphs: float
    k_certified_switching: float | None
    k: float | None
    k_ok: bool | None
    k_ok_all_graphs: bool | None
    k_ok_switching: bool | None
    unpinned: tuple[int, ...]
    n_followers: int
    closed_loop_stable: bool | None
    reason: str
    lambda_min: float = math.nan
    lambda_method: str = "dense"
    lambda_gershgorin: float = math.nan
    lambda_residual: float = 0.0
    lambda_min_exact: bool = True
    switching_search: tuple[float, ...] = ()
    switching_solves: int = 0

    @property
    def spectrum(self) -> ExtremeEigenvalues:
        """The extreme eigenvalues of H this report was computed from, for another analysis of
        the same graph instead of a solve (``leadfollow.consensus.leader_info.observer_analysis``'s
        ``spectrum``). Without the dense spectrum (``eigenvalues`` is None even when
        ``method`` is ``"dense"``), so not for :func:`analyse`'s ``spectrum``, whose stability
        test of a dense graph reads every eigenvalue.

        Examples
        --------
        >>> r = analyse(([1], [1, 1]), [[0, 1], [1, 0]], 1.0, switching=False)
        >>> s = r.spectrum
        >>> s.lambda_min, s.lambda_max, s.method, s.exact, s.gershgorin
        (1.0, 1.0, 'dense', True, 1.0)
        """
        return ExtremeEigenvalues(
            lambda_min=self.lambda_min,
            lambda_max=self.lambda_max,
            method=self.lambda_method,
            exact=self.lambda_method != "gershgorin",
            gershgorin=self.lambda_gershgorin,
            residual=self.lambda_residual,
            lambda_min_exact=self.lambda_min_exact,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly values: ``inf`` becomes None, tuples become lists.

        Examples
        --------
        >>> r = analyse(([1], [1, 1]), [[0, 1], [1, 0]], 1.0, switching=False)
        >>> r.to_dict()["k_star"] is None
        True
        """
        return _json(asdict(self))


def _fmt_nodes(nodes: tuple[int, ...]) -> str:
    return ", ".join(str(i) for i in nodes)


def _adjacency_of(graph: ArrayLike, grounded: bool) -> Any:
    """The validated (N + 1, N + 1) adjacency (dense or sparse) of ``graph``."""
    big = sparse.issparse(graph)
    if grounded:
        return adjacency_from_grounded(graph.toarray() if big else graph)  # type: ignore[union-attr]
    if big:
        return validate_sparse_adjacency(graph)
    return validate_adjacency(graph)


def _weight_range(A: Any, w_max: float | None, w_min: float | None) -> tuple[float, float]:
    """``(w_min, w_max)`` of the graphs a run may switch among (default: those of ``A``)."""
    positive: NDArray[np.float64] = np.asarray(A.data if sparse.issparse(A) else A[A > 0])
    positive = positive[positive > 0]
    wmax = w_max if w_max is not None else (float(positive.max()) if positive.size else 1.0)
    if w_min is not None:
        return w_min, wmax
    return min(float(positive.min()) if positive.size else 1.0, wmax), wmax


def _stable_at(
    k: float, gm: GainMargin, spec: ExtremeEigenvalues, unpinned: tuple[int, ...]
) -> bool:
    """Every mode ``k lambda_m`` inside a stabilising interval of the loop."""
    if unpinned:
        return False
    if spec.eigenvalues is not None:
        prods = k * spec.eigenvalues
        return all(any(lo < p < hi for lo, hi in gm.stable_intervals) for p in prods)
    a, b = k * spec.lambda_min, k * spec.lambda_max
    return any(lo < a and b < hi for lo, hi in gm.stable_intervals)


def _reason(
    gm: GainMargin,
    sni_reason: str,
    lam: float,
    ks: float,
    unpinned: tuple[int, ...],
    k: float | None,
    k_ok: bool | None,
) -> str:
    """The report's one-line summary: k*, and (with a k) whether k is inside (0, k*)."""
    if unpinned:
        who = "follower" if len(unpinned) == 1 else "followers"
        verb = "has" if len(unpinned) == 1 else "have"
        head = (
            f"consensus impossible for every k: {who} {_fmt_nodes(unpinned)} {verb} no path "
            "to the leader (H is singular)"
        )
    elif not gm.small_gain_stable:
        head = f"k* = 0: the loop C(s)/s is not stable for small gains ({sni_reason})"
    elif ks == math.inf:
        head = "k* = inf: the loop C(s)/s never loses stability, every k > 0 works"
    elif len(gm.stable_intervals) > 1:
        head = (
            f"stable for 0 < k < k* = GM / lambda_max = {gm.gm:.6g} / {lam:.6g} = {ks:.6g}; "
            "the loop is conditionally stable, so some k > k* are stable again "
            "(see closed_loop_stable)"
        )
    else:
        head = f"stable iff 0 < k < k* = GM / lambda_max = {gm.gm:.6g} / {lam:.6g} = {ks:.6g}"
    if k is None or unpinned or not gm.small_gain_stable:
        return head
    return f"{head}; k = {k:.6g} is {'inside' if k_ok else 'outside'} (0, k*)"


@dataclass(frozen=True)
class _Switching:
    k_cert: float | None = None
    k_ok: bool | None = None
    search: tuple[float, ...] = ()
    solves: int = 0


def _switching(
    c: Controller, k: float | None, n: int, gm: GainMargin, lam_lo: float, lam_hi: float
) -> _Switching:
    """The switching certificate: the largest certified k, and (with a k) its verdict."""
    k_upper = gm.gm / lam_hi if gm.small_gain_stable else 0.0
    cert = certified_gain(c, n, lam_lo=lam_lo, lam_hi=lam_hi, k_max=k_upper)
    ok = None if k is None else certify(c, k, n, lam_lo=lam_lo, lam_hi=lam_hi).feasible
    return _Switching(cert.k, ok, (cert.k_floor, cert.k_upper), cert.solves)


def analyse(
    controller: Any,
    graph: ArrayLike,
    k: float | None,
    *,
    grounded: bool = False,
    switching: bool = True,
    w_max: float | None = None,
    w_min: float | None = None,
    spectrum: ExtremeEigenvalues | None = None,
) -> GainReport:
    """Gain bounds for one controller and graph, and the verdicts at a gain k.

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
    graph : array_like
        The (N + 1, N + 1) adjacency matrix (node 0 = leader), or with ``grounded=True``
        the (N, N) grounded Laplacian H.
    k : float or None
        Positive gain; None: the k-free bounds only (the k verdicts are then None).
    switching : bool
        Also run the switching LMI (:mod:`leadfollow.consensus.switching`, ~0.1-1 s).
    w_max, w_min : float, optional
        Weight range of the graphs the run may switch among (default: the range of the
        given graph's positive weights, 1 for 0/1 graphs).
    spectrum : ExtremeEigenvalues, optional
        :func:`leadfollow.consensus.graph.extreme_eigenvalues` of H, if the caller has it.

    Returns
    -------
    GainReport

    Raises
    ------
    ConsensusInputError
        Bad controller, graph or ``k <= 0``.

    Examples
    --------
    >>> from leadfollow.consensus.graph import adjacency_from_edges
    >>> A = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
    >>> r = analyse(([1], [1, 2, 1]), A, 0.5, switching=False)
    >>> round(r.k_star, 6), r.k_ok, r.k_star_all_graphs, r.k_ok_all_graphs
    (0.566237, True, 0.4, False)
    >>> r = analyse(([1], [1, 2, 1]), adjacency_from_edges(4, [(0, 1), (2, 3)]), 0.1)
    >>> r.k_star, r.unpinned
    (0.0, (2, 3))
    >>> print(r.reason)
    consensus impossible for every k: followers 2, 3 have no path to the leader (H is singular)
    >>> analyse(([1], [1, 2, 1]), A, None, switching=False).k_ok is None
    True
    """
    c = as_controller(controller)
    kk = None if k is None else check_gain_value(k)
    A = _adjacency_of(graph, grounded)
    if A.shape[0] < 2:
        raise ConsensusInputError("graph", A.shape, "a leader and at least one follower")
    return _report(c, kk, A, switching, _weight_range(A, w_max, w_min), spectrum)


def _report(
    c: Controller,
    kk: float | None,
    A: Any,
    switching: bool,
    weights: tuple[float, float],
    spectrum: ExtremeEigenvalues | None,
) -> GainReport:
    """:func:`analyse` on validated inputs."""
    n = A.shape[0] - 1
    unpinned = tuple(i for group in unpinned_components(A) for i in group)
    if spectrum is None:
        dense = n <= DENSE_LIMIT and not sparse.issparse(A)
        h = grounded_laplacian(A) if dense else grounded_laplacian_sparse(A)
        spectrum = extreme_eigenvalues(h, singular=bool(unpinned))
    lam = spectrum.lambda_max
    gm = gain_margin(c)
    sni = sni_test(c)
    lam_lo, lam_hi = spectrum_bounds(n, *weights)  # validates w_min, w_max
    ks = 0.0 if unpinned or gm.gm == 0.0 else gm.gm / lam
    ks_all = gm.gm / lam_hi
    k_ok = None if kk is None else 0 < kk < ks
    sw = _switching(c, kk, n, gm, lam_lo, lam_hi) if switching else _Switching()
    return GainReport(
        sni=sni.is_sni,
        sni_reason=sni.reason,
        lambda_max=lam,
        gain_margin=gm.gm,
        crossover_frequency=gm.crossover_frequency,
        k_star=ks,
        k_star_all_graphs=ks_all,
        k_certified_switching=sw.k_cert,
        k=kk,
        k_ok=k_ok,
        k_ok_all_graphs=None if kk is None else 0 < kk < ks_all,
        k_ok_switching=sw.k_ok,
        unpinned=unpinned,
        n_followers=n,
        closed_loop_stable=None if kk is None else _stable_at(kk, gm, spectrum, unpinned),
        reason=_reason(gm, sni.reason, lam, ks, unpinned, kk, k_ok),
        lambda_min=spectrum.lambda_min,
        lambda_method=spectrum.method,
        lambda_gershgorin=spectrum.gershgorin,
        lambda_residual=spectrum.residual,
        lambda_min_exact=spectrum.lambda_min_exact,
        switching_search=sw.search,
        switching_solves=sw.solves,
    )
