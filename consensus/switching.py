"""Switching radius graphs: a common quadratic Lyapunov certificate, and a counterexample.

The radius graph changes as the agents move, so H = H_sigma(t) switches. Stability of every
frozen graph (``k < GM / lambda_max`` for each) does **not** imply stability of the switched
system: :func:`switching_counterexample` alternates, every 0.5 s, between two graphs that are
each stable for *every* k (C = 1/(s+1), N = 3, k = 20) and the error grows by a factor
~1.3056 per 1 s period (spectral radius of the monodromy matrix,
:func:`periodic_growth`).

Sufficient for arbitrary switching. Realise ``G(s) = C(s)/s`` as ``(A, B, Cg)``
(:meth:`leadfollow.consensus.controller.Controller.loop_state_space`); the switched closed loop is
``A_sigma = I (x) A - k H_sigma (x) (B Cg)``. With ``V = sum_i z_i^T P z_i`` and
``H = U Lambda U^T``,

    dV/dt = sum_m  y_m^T [ (A - k lambda_m B Cg)^T P + P (A - k lambda_m B Cg) ] y_m,

so one ``P = P^T > 0`` with ``M(lambda) = (A - k lambda B Cg)^T P + P (A - k lambda B Cg) < 0``
for every lambda in ``[lambda_lo, lambda_hi]`` makes V decrease under *any* switching among
graphs whose H has its spectrum there. M is affine in lambda, so the two end points suffice.
For connected pinned 0/1 graphs on N followers ``lambda_lo = 2 - 2cos(pi/(2N+1))`` and
``lambda_hi = N + 1`` (:func:`leadfollow.consensus.graph.spectrum_bounds`). A graph that
disconnects a
follower from the leader (H singular) is not covered.

The SDP (cvxpy, CLARABEL, falling back to SCS) is homogeneous in P, so it is normalised by
``trace P = n`` and solved for the largest margin t with ``P >= t I`` and
``M(lambda_lo), M(lambda_hi) <= -t I``; the certificate counts only if t > 0 *and* an
independent ``numpy.linalg.eigvalsh`` check of P and both M confirms strict definiteness.
:func:`certified_gain` bisects on k below ``GM / lambda_hi`` (every graph stable on its own,
passed in as ``k_max`` by :func:`leadfollow.consensus.gain.analyse`; found by doubling/halving
otherwise). The bisection is bounded: it first halves k from the upper end, down to a floor
``tol * k_upper``; if nothing is certified there it stops and says so (this happens for large N:
``lambda_lo = 2 - 2cos(pi/(2N+1)) ~ pi^2/(4N^2) -> 0`` puts the slow mode's closed-loop pole
next to the integrator's s = 0, so no common P has a margin). Otherwise it bisects between
the certified and the uncertified k to the relative tolerance ``tol``. Either way it costs
O(log 1/tol) SDP solves, whatever N is (each solve has the size of one agent's loop).

Examples
--------
>>> from leadfollow.consensus.controller import Controller
>>> c = Controller([1], [1, 2, 1])
>>> certify(c, 0.1, 4).feasible, certify(c, 0.2, 4).feasible
(True, False)
>>> round(switching_counterexample().growth, 4)
1.3056
"""

from __future__ import annotations

import math
import numbers
import threading
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from leadfollow.consensus.closed_loop import as_controller, check_gain_value, closed_loop_matrix
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian, spectrum_bounds
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

__all__ = [
    "Certificate",
    "CertifiedGain",
    "SwitchingCounterexample",
    "certified_gain",
    "certify",
    "max_certified_k",
    "monodromy",
    "periodic_growth",
    "switched_error_norms",
    "switching_counterexample",
]

_MARGIN_MIN = 1e-9  # t* below this (relative to the problem's scale) is "not certified"


@dataclass(frozen=True, eq=False)
class Certificate:
    """Result of :func:`certify`.

    Attributes
    ----------
    feasible : bool
        A common quadratic Lyapunov function exists (solver *and* eigenvalue check).
    P : ndarray or None
        The certificate, shape (order + 1, order + 1), ``trace P = order + 1``.
    margin : float
        The SDP's optimal t (``P >= t I``, ``M <= -t I`` at both ends); <= 0 if infeasible.
    lam_lo, lam_hi : float
        The eigenvalue interval covered.
    k : float
    max_eig : float
        Largest eigenvalue of ``M(lambda_lo)`` and ``M(lambda_hi)`` for the returned P
        (negative when feasible; nan when the solver failed).
    solver : str
    """

    feasible: bool
    P: NDArray[np.float64] | None
    margin: float
    lam_lo: float
    lam_hi: float
    k: float
    max_eig: float
    solver: str


def _bounds(
    n_followers: Any, lam_lo: float | None, lam_hi: float | None
) -> tuple[int, float, float]:
    lo, hi = spectrum_bounds(n_followers)
    lo = lo if lam_lo is None else float(lam_lo)
    hi = hi if lam_hi is None else float(lam_hi)
    if not (0 < lo <= hi < math.inf):
        raise ConsensusInputError("lam_lo, lam_hi", (lo, hi), "0 < lam_lo <= lam_hi < inf")
    return int(n_followers), lo, hi


class _LMI:
    """The SDP for one controller and interval, built once with k as a cvxpy Parameter."""

    def __init__(self, c: Controller, lam_lo: float, lam_hi: float) -> None:
        import cvxpy as cp  # on use: importing cvxpy costs ~1 s that analyses without it skip

        a, b, cg = c.loop_state_space()
        n = a.shape[0]
        self.n = n
        self.a, self.bc = a, b @ cg
        self.lams = (lam_lo, lam_hi)
        self.k = cp.Parameter(nonneg=True)
        self.P = cp.Variable((n, n), symmetric=True)
        self.t = cp.Variable()
        eye = np.eye(n)
        cons = [self.P >> self.t * eye, cp.trace(self.P) == n]
        for lam in self.lams:
            base = a.T @ self.P + self.P @ a
            coup = self.bc.T @ self.P + self.P @ self.bc
            m = base - (self.k * lam) * coup
            cons.append((m + m.T) / 2 << -self.t * eye)
        self.problem = cp.Problem(cp.Maximize(self.t), cons)
        self.lock = threading.Lock()  # the Parameter is shared state of this cached problem

    def lyap(self, P: NDArray[np.float64], k: float, lam: float) -> NDArray[np.float64]:
        acl = self.a - k * lam * self.bc
        m = acl.T @ P + P @ acl
        return (m + m.T) / 2

    def solve(self, k: float) -> Certificate:
        with self.lock:
            return self._solve(k)

    def _solve(self, k: float) -> Certificate:
        import cvxpy as cp

        self.k.value = k
        status, solver = "not solved", ""
        for name in ("CLARABEL", "SCS"):
            try:
                with warnings.catch_warnings():  # an inaccurate solve is verified below
                    warnings.filterwarnings("ignore", "Solution may be inaccurate", UserWarning)
                    self.problem.solve(solver=name)
            except cp.error.SolverError:
                continue
            status, solver = self.problem.status, name
            if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.INFEASIBLE, cp.UNBOUNDED):
                break
        lo, hi = self.lams
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.P.value is None:
            return Certificate(False, None, -math.inf, lo, hi, k, math.nan, solver or status)
        P = (self.P.value + self.P.value.T) / 2
        t = float(np.asarray(self.t.value))
        eig_p = float(np.linalg.eigvalsh(P)[0])
        max_eig = max(float(np.linalg.eigvalsh(self.lyap(P, k, lam))[-1]) for lam in self.lams)
        ok = t > _MARGIN_MIN and eig_p > 0 and max_eig < 0
        return Certificate(ok, P if ok else None, t, lo, hi, k, max_eig, solver)


@lru_cache(maxsize=64)
def _lmi(c: Controller, lam_lo: float, lam_hi: float) -> _LMI:
    return _LMI(c, lam_lo, lam_hi)


def certify(
    controller: Any,
    k: float,
    n_followers: int,
    *,
    lam_lo: float | None = None,
    lam_hi: float | None = None,
) -> Certificate:
    """Search a common quadratic Lyapunov function for gain k and all graphs on N followers.

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
    k : float
        Positive gain.
    n_followers : int
    lam_lo, lam_hi : float, optional
        Override the eigenvalue interval (default
        :func:`leadfollow.consensus.graph.spectrum_bounds`).

    Returns
    -------
    Certificate

    Examples
    --------
    >>> cert = certify(([1], [1, 1]), 0.2, 3)
    >>> cert.feasible, cert.P.shape
    (True, (2, 2))
    """
    c = as_controller(controller)
    kk = check_gain_value(k)
    _, lo, hi = _bounds(n_followers, lam_lo, lam_hi)
    return _lmi(c, lo, hi).solve(kk)


@dataclass(frozen=True)
class CertifiedGain:
    """Result of :func:`certified_gain`.

    Attributes
    ----------
    k : float
        Largest k that *was* certified (0.0 if none was).
    certified : bool
        ``k > 0``.
    k_floor, k_upper : float
        The searched range: nothing below ``k_floor`` was tried, ``k_upper`` is the upper end
        (``GM / lambda_hi`` when given, else found by doubling).
    solves : int
        SDP solves spent.
    reason : str
        One sentence: the bound, or why nothing was certified.
    """

    k: float
    certified: bool
    k_floor: float
    k_upper: float
    solves: int
    reason: str


def certified_gain(
    controller: Any,
    n_followers: int,
    tol: float = 1e-3,
    *,
    lam_lo: float | None = None,
    lam_hi: float | None = None,
    k_max: float | None = None,
    k_cap: float = 1e6,
    max_solves: int = 200,
) -> CertifiedGain:
    """Largest k certified for arbitrary switching: a bounded bisection on :func:`certify`.

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
    n_followers : int
    tol : float
        Relative tolerance of the bisection, and the floor ``tol * k_upper`` of the search.
    lam_lo, lam_hi : float, optional
        The eigenvalue interval (default :func:`leadfollow.consensus.graph.spectrum_bounds`).
    k_max : float, optional
        Upper end of the search, normally ``GM / lambda_hi`` (beyond it no certificate
        exists; ``inf`` for GM = inf, 0 when the loop is not stable for small gains). Without
        it (or ``inf``): doubling from 1 while certified, up to ``k_cap``, else halving.
    k_cap, max_solves : float, int
        Largest k tried on an infinite upper end; hard cap on the SDP solves.

    Returns
    -------
    CertifiedGain

    Examples
    --------
    >>> r = certified_gain(([1], [1, 2, 1]), 4, tol=1e-2, k_max=0.4)
    >>> round(r.k, 2), r.certified, r.solves <= 2 * 7 + 2
    (0.12, True, True)
    >>> r = certified_gain(([1], [0.0025, 0.1, 1]), 1000, k_max=40 / 1001)
    >>> r.certified, r.solves <= 12
    (False, True)
    """
    if not (isinstance(tol, numbers.Real) and 0 < tol < 1):
        raise ConsensusInputError("tol", tol, "a relative tolerance in (0, 1)")
    if k_max is not None and (isinstance(k_max, bool) or not _nonneg(k_max)):
        raise ConsensusInputError("k_max", k_max, "a non-negative upper gain or inf")
    c = as_controller(controller)
    _, lo_lam, hi_lam = _bounds(n_followers, lam_lo, lam_hi)
    lmi = _Solves(_lmi(c, lo_lam, hi_lam))
    if k_max is not None and k_max == 0:
        reason = "k_max = 0 (the loop is not stable for small gains): nothing to certify"
        return CertifiedGain(0.0, False, 0.0, 0.0, 0, reason)
    best, hi = 0.0, float(k_max) if k_max is not None else math.inf
    if hi == math.inf:
        best, hi = _upper_end(lmi, k_cap, max_solves)
        if best > 0 and hi >= k_cap:
            reason = f"certified up to the cap k = {best:g}"
            return CertifiedGain(best, True, best, k_cap, lmi.solves, reason)
    best = _bisect(lmi, best, hi, tol, tol * hi, max_solves)
    return _certified(best, tol, hi, lmi.solves, (int(n_followers), lo_lam, hi_lam))


def _certified(
    best: float, tol: float, upper: float, solves: int, where: tuple[int, float, float]
) -> CertifiedGain:
    """The bisection's result over ``[tol * upper, upper)`` (``where``: N and the interval)."""
    floor = tol * upper
    if best > 0:
        reason = f"certified k = {best:.6g} (bisection to {tol:g} relative, below {upper:.6g})"
    else:
        n, lo_lam, hi_lam = where
        reason = (
            f"nothing certified for k in [{floor:.3g}, {upper:.3g}) at N = {n} "
            f"(lambda in [{lo_lam:.3g}, {hi_lam:.3g}]; lambda_lo shrinks like 1/N^2)"
        )
    return CertifiedGain(best, best > 0, floor, upper, solves, reason)


def _nonneg(v: object) -> bool:
    return isinstance(v, numbers.Real) and float(v) >= 0


class _Solves:
    """The switching LMI, counting its SDP solves."""

    def __init__(self, lmi: Any) -> None:
        self.lmi, self.solves = lmi, 0

    def ok(self, k: float) -> bool:
        self.solves += 1
        return bool(self.lmi.solve(k).feasible)


def _upper_end(lmi: _Solves, k_cap: float, max_solves: int) -> tuple[float, float]:
    """``(best, hi)`` for an unbounded search: doubling from 1 while certified (stopping at
    ``k_cap``), else ``(0, 1)`` (the bisection then halves below 1)."""
    best, hi = 0.0, 1.0
    if lmi.ok(hi):
        while True:
            best, hi = hi, 2 * hi
            if hi >= k_cap or lmi.solves >= max_solves or not lmi.ok(hi):
                break
    return best, hi


def _bisect(lmi: _Solves, lo: float, hi: float, tol: float, floor: float, max_solves: int) -> float:
    """The largest certified k found in ``[lo, hi)`` to ``tol`` relative (0: none above
    ``floor``)."""
    best = lo
    while hi - lo > tol * hi and lmi.solves < max_solves:
        if lo == 0 and hi < floor:
            break  # nothing certified in [floor, upper): stop rather than halve to underflow
        mid = (lo + hi) / 2
        if lmi.ok(mid):
            lo = best = mid
        else:
            hi = mid
    return best


def max_certified_k(
    controller: Any,
    n_followers: int,
    tol: float = 1e-3,
    *,
    lam_lo: float | None = None,
    lam_hi: float | None = None,
    k_cap: float = 1e6,
    k_max: float | None = None,
) -> float:
    """Largest certified k for arbitrary switching (0.0 if none): :func:`certified_gain`'s k.

    Examples
    --------
    >>> round(max_certified_k(([1], [1, 2, 1]), 4, tol=1e-2), 2)
    0.12
    """
    return certified_gain(
        controller, n_followers, tol, lam_lo=lam_lo, lam_hi=lam_hi, k_cap=k_cap, k_max=k_max
    ).k


# ---------------------------------------------------------------------------------------
# Counterexample: per-graph stability does not give switched stability
# ---------------------------------------------------------------------------------------
def monodromy(
    controller: Any, adjacencies: tuple[ArrayLike, ...], k: float, dwell: float
) -> NDArray[np.float64]:
    """State transition over one period ``prod_i expm(A_cl(H_i) dwell)`` (last graph left).

    Examples
    --------
    >>> M = monodromy(([1], [1, 1]), ([[0, 1], [1, 0]],), 1.0, 0.5)
    >>> M.shape
    (2, 2)
    """
    if not (isinstance(dwell, numbers.Real) and 0 < dwell < math.inf):
        raise ConsensusInputError("dwell", dwell, "a positive finite time")
    c = as_controller(controller)
    mats = [expm(closed_loop_matrix(c, grounded_laplacian(a), k) * dwell) for a in adjacencies]
    out = np.eye(mats[0].shape[0])
    for m in mats:
        out = m @ out
    return out


def periodic_growth(
    controller: Any, adjacencies: tuple[ArrayLike, ...], k: float, dwell: float
) -> float:
    """Asymptotic error growth per period: spectral radius of :func:`monodromy`.

    > 1 means the periodically switched network diverges.

    Examples
    --------
    >>> ce = switching_counterexample()
    >>> round(periodic_growth(ce.controller, ce.adjacencies, ce.k, ce.dwell), 4)
    1.3056
    """
    return float(np.max(np.abs(np.linalg.eigvals(monodromy(controller, adjacencies, k, dwell)))))


def switched_error_norms(
    controller: Any,
    adjacencies: tuple[ArrayLike, ...],
    k: float,
    dwell: float,
    periods: int,
    z0: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Norm of the follower position error ``x - 1 x_0`` at the start of each period.

    ``z0`` stacks ``(x_i - x_0, xi_i)`` per follower; default: every follower 1 away from the
    leader, controller states 0.

    Returns
    -------
    ndarray, shape (periods + 1,)

    Examples
    --------
    >>> ce = switching_counterexample()
    >>> e = switched_error_norms(ce.controller, ce.adjacencies, ce.k, ce.dwell, 20)
    >>> bool(e[-1] > 10 * e[0])
    True
    """
    c = as_controller(controller)
    m = monodromy(c, adjacencies, k, dwell)
    size = c.order + 1
    if isinstance(periods, bool) or not isinstance(periods, numbers.Integral) or periods < 0:
        raise ConsensusInputError("periods", periods, "a non-negative integer")
    if z0 is None:
        z = np.zeros(m.shape[0])
        z[0::size] = 1.0
    else:
        z = np.asarray(z0, dtype=float).reshape(m.shape[0])
    out = [float(np.linalg.norm(z[0::size]))]
    for _ in range(int(periods)):
        z = m @ z
        out.append(float(np.linalg.norm(z[0::size])))
    return np.asarray(out)


@dataclass(frozen=True, eq=False)
class SwitchingCounterexample:
    """Two graphs, each stable for every k, whose periodic alternation diverges.

    Attributes
    ----------
    controller : Controller
        ``C = 1/(s + 1)`` (GM = inf: every connected pinned graph is stable for all k).
    k : float
        20.
    dwell : float
        0.5 s in each graph (period 1 s).
    adjacencies : tuple of ndarray
        ``(A_complete, A_path)``, shape (4, 4) each: the complete graph on leader + 3
        followers, and the path 3 - 1 - 0 - 2 (leader in the middle, pinning 1 and 2).
    growth : float
        Spectral radius of the monodromy matrix, ~1.3056 per period.
    """

    controller: Controller
    k: float
    dwell: float
    adjacencies: tuple[NDArray[np.float64], NDArray[np.float64]]
    growth: float


def switching_counterexample() -> SwitchingCounterexample:
    """The counterexample of the module docstring (found by enumerating all 38 connected
    4-node graphs; this pair attains the largest growth, 1.30556 per period).

    Examples
    --------
    >>> ce = switching_counterexample()
    >>> [a.shape for a in ce.adjacencies]
    [(4, 4), (4, 4)]
    """
    c = Controller((1.0,), (1.0, 1.0))
    complete = adjacency_from_edges(4, [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
    path = adjacency_from_edges(4, [(0, 1), (0, 2), (1, 3)])
    k, dwell = 20.0, 0.5
    growth = periodic_growth(c, (complete, path), k, dwell)
    return SwitchingCounterexample(c, k, dwell, (complete, path), growth)
