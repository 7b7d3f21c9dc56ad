"""Delay margins of the consensus loop: exact crossover polynomials, a guaranteed bound from
a bound on lambda_max, and the "neighbors" (transmission-delay) model.

**The "all" model.** Every position in the consensus term arrives ``tau`` late (the follower's
own and the leader's too): with the error ``e = x - 1 x_0`` (leader at rest),
``s E = -k C(s) e^{-s tau} H E``, and with ``H = U Lambda U^T`` the loop splits into one
scalar loop per eigenvalue lambda of the grounded Laplacian H,

    L_K(s) = K C(s) e^{-s tau} / s,   K = k lambda,   characteristic  s d(s) + K n(s) e^{-s tau}.

**Crossover polynomial.** A root reaches ``s = j w`` (w > 0) only where ``|L_K(jw)| = 1``:

    P_K(x) = K^2 |n(jw)|^2 - x |d(jw)|^2 = 0,   x = w^2,

an exact polynomial in x (:func:`leadfollow.consensus.polynomials.frequency_polys`), whose
positive roots are isolated by Sturm sequences in rational arithmetic (K converts exactly from
its float). At a crossover ``w_c`` the loop phase without delay is
``phi = arg C(jw_c) - pi/2`` and the roots sit on the axis for
``tau = ((pi + phi) mod 2 pi + 2 pi m) / w_c``, m = 0, 1, ...; the delay margin of the mode is
the smallest of those over every crossover (several exist for conditionally stable loops).
If the loop is not stable without delay (K outside the stabilising gain intervals of
:func:`leadfollow.consensus.gain.gain_margin`, checked by an exact Routh test) the margin is 0;
if there is no crossover it is infinite (stable for every delay; impossible for C(0) != 0,
since ``|L_K(jw)| -> inf`` as ``w -> 0`` and ``-> 0`` as ``w -> inf``). The crossing direction
is the sign of ``dF/dx`` with ``F = -P_K`` (Cooke & van den Driessche): the first crossing of
a loop stable at tau = 0 is necessarily destabilising. The graph's margin is

    tau*(graph) = min over the eigenvalues lambda of H of tau(k lambda).

Static limit: ``C = 1`` gives ``P = K^2 - x``, ``w_c = K``, ``phi = -pi/2`` and
``tau = pi / (2 K)``, i.e. Olfati-Saber & Murray's ``tau* = pi / (2 k lambda_max)``.

**How the margin behaves as K = k lambda grows.** Let ``theta(w) = pi/2 + arg C(jw)`` (the
phase margin the loop would have if its crossover were at w) and ``h(w) = (theta(w) mod 2 pi)/w``
(the delay margin contributed by a crossover at w). The crossovers of every ``K' <= K`` fill

    Omega(K) = {w > 0 : w / |C(jw)| <= K}   (increasing with K),

so ``T(K) = inf over 0 < K' <= K of tau(K') = inf over Omega(K) of h``: non-increasing by
construction. ``tau(K)`` itself equals T(K) iff h attains its infimum over Omega(K) on the
boundary (the crossovers at K). A sufficient condition: ``w / |C(jw)|`` increasing (one
crossover, moving right as K grows) and h decreasing, which holds when theta is non-increasing
(``h' = (theta' w - theta) / w^2 < 0`` whenever ``theta > 0``, and theta > 0 on Omega for K
below the gain margin). Any lag ``prod 1/(T_i s + 1)`` (the paper's ``1/(0.05 s + 1)^2``)
satisfies both, so its tau(K) decreases strictly with K and ``tau*(graph) = tau(k lambda_max)``.
For an SNI C it is *not* monotone in general: a lightly damped pole pair gives
``|C(jw)|/w`` a resonant bump, so a second crossover band appears inside (0, K) and tau(K) jumps
down; a lead-lag can make theta rise. SNI alone fixes only ``theta in (-pi/2, pi/2)``.
:func:`delay_margin_bound` therefore returns the guaranteed ``T(k Lambda)`` for a bound
``Lambda >= lambda_max`` (``tau*(graph) >= T(k lambda_max) >= T(k Lambda)``) by branch and
bound over Omega with a Lipschitz bound on theta (each pole or zero ``r`` of C
adds at most ``|Re r| / ((w - Im r)^2 + Re r^2)`` to ``|theta'|``), and says whether it is
attained at the endpoint (``monotone``). Because T is non-increasing, a delay tau is safe on
every graph whose lambda_max is below ``K_tau / k`` (:func:`critical_gain_for_delay`): one
number per (C, tau) serves the runtime guard for every visited graph.

**Margin at k = k*.** At ``k = k* = GM / lambda_max`` the mode lambda_max is the loop
``GM C(s)/s``, the same for every graph, and it has a pole on the imaginary axis already at
tau = 0: ``tau*(k*) = 0`` for every graph and N. The useful graph-independent form is
``tau*(alpha k*) = tau(alpha GM)`` for ``0 < alpha < 1`` when tau(K) is monotone (it is a lower
bound through T otherwise): it depends on C and alpha only (:func:`graph_independent_margin`).

**The "neighbors" model.** The follower uses its own *current* position and its neighbours'
and the leader's delayed ones:
``s E = -k C(s) [Delta E - e^{-s tau} A_f E]``, ``Delta = diag(deg_i + a_i0)``, A_f the
followers' adjacency. The modes separate only when Delta is a multiple of I (every follower has
the same ``deg + a_0``), e.g. a d-regular graph with every follower pinned: for each
eigenvalue mu of A_f the characteristic is ``s + k C(s) (d + 1 - mu e^{-s tau}) = 0``, i.e.
``p(s) + q(s) e^{-s tau}`` with ``p = s d(s) + k (d + 1) n(s)``, ``q = -k mu n(s)``; its
crossovers are the positive roots of ``|p(jw)|^2 - |q(jw)|^2`` (exact, as above) and the delay
at a crossover is ``(-arg(-p/q) mod 2 pi) / w`` (:func:`neighbors_modal_margin`). For a general
graph :func:`neighbors_delay_independent` checks a *sufficient* condition (a bound; failing it
certifies nothing): write the characteristic as
``det(M(s)) det(I - k C(s) e^{-s tau} M(s)^{-1} A_f)`` with ``M = diag(s + k C(s) delta_i)``.
If every ``s d + k delta_i n`` is Hurwitz and, with ``rho = rho(Delta^{-1} A_f) < 1`` (true iff
H is nonsingular) and its Perron vector v > 0 as scaling,

    rho |k C(jw)| delta_i < |jw + k C(jw) delta_i|   for every follower i and every w >= 0,

then for ``Re s >= 0`` and every tau >= 0,
``rho(G) <= rho(|G|) <= max_i (|A_f v|_i / v_i) |k C / m_i| = max_i rho delta_i |k C/m_i| < 1``
(Perron-Frobenius; each ``k C/m_i = k n/(s d + k delta_i n)`` is stable and strictly proper, so
its modulus peaks on the imaginary axis), and ``det(I - G) != 0``: stable for *every* delay.
Each inequality is a polynomial in ``x = w^2`` positive on ``[0, inf)``, decided exactly. On a
d-regular graph with every follower pinned ``rho = d / (d + 1)`` and the condition is the
exact modal test's "no crossover for |mu| = d": there it is tight.

Examples
--------
>>> m = mode_delay_margin(([1], [1]), 2.0)  # C = 1: tau = pi / (2 K)
>>> round(m.tau, 12) == round(math.pi / 4, 12), m.frequency
(True, 2.0)
>>> paper = ([1.0], [0.0025, 0.1, 1.0])
>>> round(mode_delay_margin(paper, 1.5 * 3.5).tau, 4)
0.2195
>>> r = delay_margin(paper, 1.5, [0.5, 2.0, 3.5])
>>> r.lambda_binding, round(r.tau, 4)
(3.5, 0.2195)
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Any

import numpy as np
from leadfollow.consensus.closed_loop import as_controller, check_gain_value
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import gain_margin
from leadfollow.consensus.graph import (
    DENSE_LIMIT,
    adjacency_from_grounded,
    extreme_eigenvalues,
    grounded_laplacian,
    validate_adjacency,
)
from leadfollow.consensus.polynomials import (
    Poly,
    derivative,
    frequency_polys,
    from_high,
    jw_parts,
    midpoint,
    poly_add,
    poly_scale,
    poly_sub,
    positive_roots,
    routh_hurwitz,
    sign_at,
)
from leadfollow.consensus.sni import sni_test
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

__all__ = [
    "Crossover",
    "DelayBound",
    "DelayMargin",
    "ModeDelayMargin",
    "NeighborsCertificate",
    "NeighborsModalMargin",
    "check_delay",
    "critical_gain_for_delay",
    "delay_margin",
    "delay_margin_bound",
    "graph_independent_margin",
    "max_gain_for_delay",
    "mode_delay_margin",
    "neighbors_delay_independent",
    "neighbors_modal_margin",
]

_TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------
def check_delay(tau: Any, field: str = "tau") -> float:
    """A delay: a finite real number >= 0 (not a bool), as float.

    Examples
    --------
    >>> check_delay(0.1)
    0.1
    >>> check_delay(-1)
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: tau: got -1; expected a finite delay >= 0 \
(seconds)
    """
    if (
        isinstance(tau, bool)
        or not isinstance(tau, numbers.Real)
        or not (0 <= float(tau) < math.inf)
    ):
        raise ConsensusInputError(field, tau, "a finite delay >= 0 (seconds)")
    return float(tau)


def _sni_controller(controller: Any) -> Controller:
    c = as_controller(controller)
    verdict = sni_test(c)
    if not verdict.is_sni:
        raise ConsensusInputError(
            "controller", str(c), f"an SNI C(s) with C(0) > 0 ({verdict.reason})"
        )
    return c


def _eigenvalues(H_or_eigs: Any) -> tuple[NDArray[np.float64], str]:
    """All eigenvalues of H (1-D input: taken as the eigenvalues), or the extremes."""
    if sparse.issparse(H_or_eigs):
        h = sparse.csr_array(H_or_eigs, dtype=float)
        if h.shape[0] <= DENSE_LIMIT:
            return _eigenvalues(h.toarray())
        spec = extreme_eigenvalues(h)
        return np.array([spec.lambda_min, spec.lambda_max]), "extremes"
    try:
        arr = None if isinstance(H_or_eigs, str) else np.asarray(H_or_eigs, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim not in (1, 2) or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ConsensusInputError(
            "H", H_or_eigs, "eigenvalues of H (1-D) or a grounded Laplacian H (square)"
        )
    if arr.ndim == 1:
        if np.any(arr < 0):
            raise ConsensusInputError("eigenvalues", arr.tolist(), "eigenvalues of H, all >= 0")
        return np.sort(arr), "given"
    h = grounded_laplacian(adjacency_from_grounded(arr))
    return np.asarray(np.linalg.eigvalsh(h), dtype=np.float64), "dense"


# ---------------------------------------------------------------------------------------
# one quasi-polynomial p(s) + q(s) e^{-s tau}
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Crossover:
    """One gain crossover ``|q(jw)| = |p(jw)|`` of ``p(s) + q(s) e^{-s tau}``.

    Attributes
    ----------
    frequency : float
        ``w_c > 0`` (rad/s).
    phase : float
        The delay-free loop phase at w_c, ``arg(q/p)(jw_c)`` in (-2 pi, 0] for the "all" model
        this is ``arg L_K(jw_c)`` with ``tau = 0``.
    delay : float
        Smallest ``tau >= 0`` putting a root at ``j w_c`` (the next ones add ``2 pi / w_c``).
    destabilising : bool
        Roots cross into ``Re s > 0`` as tau increases through ``delay`` (``dF/dx > 0``,
        ``F = |p|^2 - |q|^2``); False also for a tangency (``dF/dx = 0``).
    slope : int
        Sign of ``dF/dx`` at the crossover (+1: ``|q/p|`` falls through 1 as w grows, the end
        of a band where ``|q/p| >= 1``; -1: the start of one; 0: a tangency).
    """

    frequency: float
    phase: float
    delay: float
    destabilising: bool
    slope: int


def _mag2(p: Poly) -> Poly:
    """``|p(jw)|^2`` as a polynomial in ``x = w^2``."""
    return frequency_polys([Fraction(1)], p)[2]


def _eval_jw(p: Poly, w: float) -> complex:
    re, im = jw_parts(p)
    return complex(
        float(np.polyval([float(c) for c in reversed(re)], w)) if re else 0.0,
        float(np.polyval([float(c) for c in reversed(im)], w)) if im else 0.0,
    )


def _quasi_crossovers(p: Poly, q: Poly) -> tuple[Crossover, ...]:
    """Every crossover of the retarded quasi-polynomial ``p + q e^{-s tau}`` (deg q < deg p)."""
    F = poly_sub(_mag2(p), _mag2(q))
    dF = derivative(F)
    out: list[Crossover] = []
    for iv in positive_roots(F):
        x = midpoint(iv)
        w = math.sqrt(float(x))
        pj, qj = _eval_jw(p, w), _eval_jw(q, w)
        if abs(qj) == 0.0 or abs(pj) == 0.0:
            continue  # a common root on the axis: no delay moves it
        phase = math.atan2((qj / pj).imag, (qj / pj).real)  # arg(q/p) in (-pi, pi]
        phase = phase - _TWO_PI if phase > 0 else phase
        # root at jw iff e^{-jw tau} = -p/q, i.e. w tau = arg(q/p) + pi (mod 2 pi)
        delay = ((phase + math.pi) % _TWO_PI) / w
        slope = sign_at(dF, iv[0]) if iv[0] == iv[1] else sign_at(dF, x)
        out.append(Crossover(w, phase, delay, slope > 0, slope))
    return tuple(sorted(out, key=lambda c: c.frequency))


# ---------------------------------------------------------------------------------------
# the "all" model, one mode
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModeDelayMargin:
    """Delay margin of one mode, the loop ``K C(s) e^{-s tau}/s`` (:func:`mode_delay_margin`).

    Attributes
    ----------
    gain : float
        ``K = k lambda``.
    tau : float
        The delay margin: stable for ``0 <= tau < tau``; ``inf`` when no crossover exists
        (stable for every delay), ``0.0`` when the loop is unstable without delay.
    frequency : float or None
        The crossover ``w_c`` at which stability is lost (None if tau is 0 or inf).
    crossovers : tuple of Crossover
        Every gain crossover, by frequency (several for conditionally stable loops).
    delay_free_stable : bool
        ``s d(s) + K n(s)`` is Hurwitz (exact Routh).
    reason : str
    """

    gain: float
    tau: float
    frequency: float | None
    crossovers: tuple[Crossover, ...]
    delay_free_stable: bool
    reason: str


def _mode(c: Controller, gain: float) -> ModeDelayMargin:
    num, den = from_high(c.num), from_high(c.den)
    kk = Fraction(gain)
    p = [Fraction(0), *den]  # s d(s)
    q = poly_scale(num, kk)
    stable = routh_hurwitz(poly_add(p, q))
    cross = _quasi_crossovers(p, q)
    if not stable:
        return ModeDelayMargin(gain, 0.0, None, cross, False, "unstable without delay")
    if not cross:
        return ModeDelayMargin(
            gain, math.inf, None, cross, True, "no gain crossover: stable for every delay"
        )
    best = min(cross, key=lambda cr: cr.delay)
    return ModeDelayMargin(
        gain,
        best.delay,
        best.frequency,
        cross,
        True,
        f"loses stability at tau = {best.delay:.6g} s, w = {best.frequency:.6g} rad/s",
    )


def mode_delay_margin(controller: Any, gain: float) -> ModeDelayMargin:
    """Exact delay margin of the loop ``K C(s) e^{-s tau}/s`` (one mode, ``K = k lambda``).

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
        Any proper C(s) (SNI is not required here).
    gain : float
        ``K > 0``.

    Returns
    -------
    ModeDelayMargin

    Examples
    --------
    >>> m = mode_delay_margin(([1], [1, 1]), 1.0)  # 1/(s+1): w_c^2 (1 + w_c^2) = 1
    >>> round(m.frequency, 6), round(m.tau, 6)
    (0.786151, 1.150614)
    >>> mode_delay_margin(([1], [1, 2, 1]), 3.0).reason  # GM = 2
    'unstable without delay'
    """
    return _mode(as_controller(controller), check_gain_value(gain, "gain"))


# ---------------------------------------------------------------------------------------
# T(K) = inf over Omega(K) of h: the guaranteed bound
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DelayBound:
    """Delay margin guaranteed for every graph with ``lambda_max <= lambda_max_bound``.

    Attributes
    ----------
    k, lambda_max_bound : float
    gain : float
        ``K = k lambda_max_bound``.
    tau_bound : float
        Guaranteed lower bound on ``inf over 0 < K' <= K of tau(K')``, hence on tau*(graph)
        for every such graph (0.0 if some ``K' <= K`` is unstable without delay).
    tau_upper : float
        A value of h actually attained on Omega(K): ``T(K)`` lies in ``[tau_bound, tau_upper]``.
    tau_at_bound : float
        The exact mode margin at K (:func:`mode_delay_margin`), ``>= T(K)``.
    monotone : bool
        ``T(K)`` is attained at K: ``tau_bound >= tau_at_bound (1 - rtol)``, so the margin of
        the mode ``lambda_max_bound`` is the graph's (up to rtol).
    rtol : float
    """

    k: float
    lambda_max_bound: float
    gain: float
    tau_bound: float
    tau_upper: float
    tau_at_bound: float
    monotone: bool
    rtol: float


def _roots_for_lipschitz(c: Controller) -> NDArray[np.complex128]:
    roots = [np.roots(c.den)]
    if len(c.num) > 1:
        roots.append(np.roots(c.num))
    return np.concatenate(roots).astype(np.complex128)


def _theta_mod(c: Controller, w: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(pi/2 + arg C(jw)) mod 2 pi``."""
    return np.mod(0.5 * math.pi + np.angle(np.asarray(c.evaluate(1j * w))), _TWO_PI)


def _lipschitz(
    roots: NDArray[np.complex128], w0: NDArray[np.float64], w1: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Upper bound of ``|d arg C(jw) / dw|`` on each cell ``[w0, w1]``."""
    a = np.abs(roots.real)[None, :]
    b = roots.imag[None, :]
    dist = np.maximum(0.0, np.maximum(w0[:, None] - b, b - w1[:, None]))
    den = dist**2 + a**2
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(den > 0, a / den, np.where(a > 0, 0.0, math.inf))
    # a = 0 and the cell misses Im r: the phase is piecewise constant there (a jump at Im r)
    terms = np.where((a == 0) & (dist > 0), 0.0, terms)
    return terms.sum(axis=1) * (1.0 + 1e-9)


def _omega_components(crossovers: tuple[Crossover, ...]) -> list[tuple[float, float]]:
    """The closed bands (in w) of ``Omega = {w : K |C(jw)| >= w}`` from the crossovers at K.

    ``|L| -> inf`` as ``w -> 0`` (C(0) > 0) and ``-> 0`` as ``w -> inf``, so Omega starts at
    0; it ends at each crossover with slope +1 and starts again at each with slope -1 (a
    tangency, slope 0, leaves it unchanged).
    """
    bands: list[tuple[float, float]] = []
    start: float | None = 0.0
    for cr in crossovers:
        if cr.slope > 0 and start is not None:
            bands.append((start, cr.frequency))
            start = None
        elif cr.slope < 0 and start is None:
            start = cr.frequency
    return bands


def _inf_h(
    c: Controller,
    crossovers: tuple[Crossover, ...],
    rtol: float,
    max_iter: int = 80,
    max_cells: int = 20_000,
) -> tuple[float, float]:
    """``(lower, upper)`` bounds of ``inf over Omega of h`` by branch and bound."""
    roots = _roots_for_lipschitz(c)
    w0s: list[float] = []
    w1s: list[float] = []
    for a, b in _omega_components(crossovers):
        lo = a if a > 0 else b * 1e-6
        grid = np.geomspace(lo, b, 33)
        if a == 0:
            w0s.append(0.0)
            w1s.append(float(grid[0]))
        w0s += grid[:-1].tolist()
        w1s += grid[1:].tolist()
    if not w0s:
        return math.inf, math.inf
    w0 = np.array(w0s)
    w1 = np.array(w1s)
    pts = np.unique(np.concatenate([w0[w0 > 0], w1]))
    upper = float(np.min(_theta_mod(c, pts) / pts))
    lower_done = math.inf  # smallest lower bound among pruned cells
    for _ in range(max_iter):
        phi0 = np.where(w0 > 0, _theta_mod(c, np.where(w0 > 0, w0, 1.0)), np.nan)
        phi1 = _theta_mod(c, w1)
        lip = _lipschitz(roots, w0, w1)
        span = w1 - w0
        both = (phi0 + phi1 - lip * span) / 2
        phi_lo = np.where(w0 > 0, both, phi1 - lip * span)
        lb = np.maximum(phi_lo, 0.0) / w1
        upper = min(upper, float(np.min(phi1 / w1)))
        keep = lb < upper * (1 - rtol)
        if np.any(~keep):
            lower_done = min(lower_done, float(np.min(lb[~keep])))
        if not np.any(keep):
            return min(lower_done, upper), upper
        w0, w1 = w0[keep], w1[keep]
        if w0.size > max_cells:
            break
        mid = np.where(w0 > 0, np.sqrt(w0 * w1), 0.5 * w1)
        w0, w1 = np.concatenate([w0, mid]), np.concatenate([mid, w1])
    phi0 = np.where(w0 > 0, _theta_mod(c, np.where(w0 > 0, w0, 1.0)), np.nan)
    phi1 = _theta_mod(c, w1)
    span = w1 - w0
    lip = _lipschitz(roots, w0, w1)
    phi_lo = np.where(w0 > 0, (phi0 + phi1 - lip * span) / 2, phi1 - lip * span)
    lb = np.maximum(phi_lo, 0.0) / w1
    return min(lower_done, float(np.min(lb)), upper), upper


def _bound(
    c: Controller, k: float, lam: float, rtol: float, at: ModeDelayMargin | None = None
) -> DelayBound:
    gain = k * lam
    if at is None:
        at = _mode(c, gain)
    gm = gain_margin(c)
    if not (gm.small_gain_stable and gain < gm.gm):
        return DelayBound(k, lam, gain, 0.0, 0.0, at.tau, at.tau == 0.0, rtol)
    lower, upper = _inf_h(c, at.crossovers, rtol)
    upper = min(upper, at.tau)
    return DelayBound(k, lam, gain, lower, upper, at.tau, lower >= at.tau * (1 - rtol), rtol)


def delay_margin_bound(
    controller: Any, k: float, lam_max_bound: float, *, rtol: float = 1e-6
) -> DelayBound:
    """A delay margin guaranteed for every graph whose ``lambda_max(H)`` is at most a bound.

    ``tau*(graph) = min over lambda of tau(k lambda) >= T(k lambda_max) >= T(k Lambda)``
    with ``T(K) = inf over 0 < K' <= K of tau(K')`` non-increasing (module docstring):
    branch and bound over the crossover band ``Omega(K)``, whose ends are exact polynomial
    roots, with a Lipschitz bound on the phase (rigorous up to floating-point rounding in
    evaluating arg C).

    Parameters
    ----------
    controller : SNI C(s) with C(0) > 0
    k : float
        Positive gain.
    lam_max_bound : float
        ``Lambda > 0``, an upper bound on ``lambda_max(H)`` (e.g. Gershgorin's).
    rtol : float
        Relative gap between the bound and the attained value at which the search stops.

    Examples
    --------
    >>> b = delay_margin_bound(([1.0], [0.0025, 0.1, 1.0]), 1.5, 3.5)
    >>> b.monotone, round(b.tau_bound, 4), round(b.tau_at_bound, 4)
    (True, 0.2195, 0.2195)
    """
    c = _sni_controller(controller)
    kk = check_gain_value(k)
    lam = check_gain_value(lam_max_bound, "lam_max_bound")
    if not (0 < rtol < 0.1):
        raise ConsensusInputError("rtol", rtol, "a relative tolerance in (0, 0.1)")
    return _bound(c, kk, lam, rtol)


def critical_gain_for_delay(controller: Any, tau: float, *, rtol: float = 1e-9) -> float:
    """``K_tau``: every mode with ``k lambda < K_tau`` keeps delay tau stable (guaranteed).

    The largest K (to rtol, from below) with ``T(K) > tau``; ``T`` is non-increasing, so a
    graph is safe for delay tau whenever ``k lambda_max < K_tau``, and the first k at which
    any graph's mode loses stability is ``K_tau / lambda_max`` (:func:`max_gain_for_delay`).
    ``K_tau = GM`` for tau = 0.

    Examples
    --------
    >>> K = critical_gain_for_delay(([1.0], [0.0025, 0.1, 1.0]), 0.2)
    >>> round(K, 4), round(mode_delay_margin(([1.0], [0.0025, 0.1, 1.0]), K).tau, 6)
    (5.6421, 0.2)
    """
    c = _sni_controller(controller)
    t = check_delay(tau)
    gm = gain_margin(c).gm
    if t == 0.0:
        return gm
    hi = gm if gm < math.inf else 1.0
    if gm == math.inf:
        while _mode(c, hi).tau > t:
            hi *= 2.0
    # fast path: bisection on the exact mode margin, then one guaranteed check of T
    lo, up = 0.0, hi
    while up - lo > rtol * up:
        mid = 0.5 * (lo + up)
        if _mode(c, mid).tau > t:
            lo = mid
        else:
            up = mid
    if lo > 0 and _bound(c, 1.0, lo, 1e-6).tau_bound > t:
        return lo
    # tau(K) is not monotone up to lo: bisection on the guaranteed bound of T itself
    lo, up = 0.0, min(hi, up)
    while up - lo > 1e-6 * up:
        mid = 0.5 * (lo + up)
        if _bound(c, 1.0, mid, 1e-6).tau_bound > t:
            lo = mid
        else:
            up = mid
    return lo


# ---------------------------------------------------------------------------------------
# the graph
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DelayMargin:
    """tau*(graph) of the "all" model for one C(s), gain k and graph (:func:`delay_margin`).

    Attributes
    ----------
    tau : float
        ``min over the eigenvalues lambda > 0 of H of tau(k lambda)``; a guaranteed lower bound
        (T(k lambda_max)) when only the extremes of the spectrum are known and the margin is
        not monotone (``exact`` False).
    lambda_binding : float or None
        The eigenvalue whose mode loses stability first (None when tau is only a bound).
    frequency : float or None
        Its crossover frequency (rad/s).
    lambda_max : float
    k : float
    k_star : float
        ``GM / lambda_max`` (the delay-free bound of Theorem 1).
    tau_at_k_star : float
        0.0: at k* the lambda_max mode sits on the imaginary axis already at tau = 0.
    tau_at_half_k_star : float
        ``tau*`` at ``k = k*/2``, i.e. ``tau(GM/2)`` when monotone: C only, same for all graphs.
    monotone : bool
        ``T(k lambda_max) = tau(k lambda_max)`` (to 1e-6 relative): the largest eigenvalue binds.
    exact : bool
        tau is the exact minimum over the spectrum (every eigenvalue known, or monotone).
    modes : tuple of ModeDelayMargin
        One per distinct eigenvalue evaluated (only lambda_max when monotone).
    method : str
        ``"given"``, ``"dense"`` or ``"extremes"`` (how the eigenvalues were obtained).
    """

    tau: float
    lambda_binding: float | None
    frequency: float | None
    lambda_max: float
    k: float
    k_star: float
    tau_at_k_star: float
    tau_at_half_k_star: float
    monotone: bool
    exact: bool
    modes: tuple[ModeDelayMargin, ...]
    method: str


def graph_independent_margin(controller: Any, fraction: float) -> DelayBound:
    """The margin at ``k = fraction k*`` on *every* graph: ``T(fraction GM)`` (C only).

    At ``k = alpha k*`` the lambda_max mode is the loop ``alpha GM C(s)/s`` whatever the
    graph; its delay margin, exact when ``monotone``, else a lower bound.

    Examples
    --------
    >>> b = graph_independent_margin(([1.0], [0.0025, 0.1, 1.0]), 0.5)  # K = GM/2 = 20
    >>> round(b.gain, 6), round(b.tau_bound, 5), b.monotone
    (20.0, 0.02735, True)
    """
    c = _sni_controller(controller)
    a = (
        float(fraction)
        if isinstance(fraction, numbers.Real) and not isinstance(fraction, bool)
        else math.nan
    )
    if not (0 < a < 1):
        raise ConsensusInputError("fraction", fraction, "a fraction of k* in (0, 1)")
    gm = gain_margin(c).gm
    if gm == math.inf:
        raise ConsensusInputError("controller", str(c), "a finite gain margin (k* < inf)")
    return _bound(c, 1.0, a * gm, 1e-6)


@lru_cache(maxsize=256)
def _half_k_star_margin(c: Controller) -> float:
    gm = gain_margin(c).gm
    return _bound(c, 1.0, 0.5 * gm, 1e-6).tau_bound if gm < math.inf else math.inf


def delay_margin(controller: Any, k: float, H_or_eigenvalues: Any) -> DelayMargin:
    """``tau*(graph)`` for the "all" model: min over the eigenvalues of H of the mode margins.

    Parameters
    ----------
    controller : SNI C(s) with C(0) > 0
    k : float
        Positive gain.
    H_or_eigenvalues : array_like or scipy.sparse matrix
        The eigenvalues of H (1-D), or the grounded Laplacian H (square; sparse above
        ``DENSE_LIMIT`` followers: only its extremes are computed).

    Returns
    -------
    DelayMargin

    Examples
    --------
    >>> from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian
    >>> H = grounded_laplacian(adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)]))
    >>> r = delay_margin(([1.0], [0.0025, 0.1, 1.0]), 1.5, H)
    >>> round(r.tau, 5), round(r.lambda_binding, 5), r.monotone, r.tau_at_k_star
    (0.21692, 3.53209, True, 0.0)
    """
    c = _sni_controller(controller)
    kk = check_gain_value(k)
    lams, method = _eigenvalues(H_or_eigenvalues)
    gm = gain_margin(c).gm
    lam_max = float(lams.max())
    if lam_max <= 0:
        raise ConsensusInputError(
            "H", lams.tolist(), "a nonzero grounded Laplacian (lambda_max > 0)"
        )
    k_star = gm / lam_max
    half = _half_k_star_margin(c)
    if float(lams.min()) <= 1e-12 * lam_max:
        mode0 = ModeDelayMargin(0.0, 0.0, None, (), False, "H is singular: a pole stays at s = 0")
        return DelayMargin(
            0.0, 0.0, None, lam_max, kk, 0.0, 0.0, half, False, True, (mode0,), method
        )
    at = _mode(c, kk * lam_max)
    top = _bound(c, kk, lam_max, 1e-6, at)
    if top.monotone or method == "extremes":
        tau = at.tau if top.monotone else top.tau_bound
        return DelayMargin(
            tau,
            lam_max if top.monotone else None,
            at.frequency if top.monotone else None,
            lam_max,
            kk,
            k_star,
            0.0,
            half,
            top.monotone,
            top.monotone,
            (at,),
            method,
        )
    distinct = np.unique(np.round(lams, 12))
    modes = tuple(_mode(c, kk * float(lam)) for lam in distinct)
    i = int(np.argmin([m.tau for m in modes]))
    return DelayMargin(
        modes[i].tau,
        float(distinct[i]),
        modes[i].frequency,
        lam_max,
        kk,
        k_star,
        0.0,
        half,
        False,
        True,
        modes,
        method,
    )


def max_gain_for_delay(controller: Any, tau: float, H_or_eigenvalues: Any) -> float:
    """The largest k (from below) for which delay tau is stable on the graph ("all" model).

    ``K_tau / lambda_max`` (:func:`critical_gain_for_delay`): the first k at which any mode
    reaches its margin; exact for the first loss of stability in k whatever the shape of tau(K)
    (T non-increasing), to 1e-9 relative (1e-6 where tau(K) is not monotone).

    Examples
    --------
    >>> k = max_gain_for_delay(([1.0], [0.0025, 0.1, 1.0]), 0.2, [1.0, 3.5])
    >>> round(k, 5), round(delay_margin(([1.0], [0.0025, 0.1, 1.0]), k, [1.0, 3.5]).tau, 6)
    (1.61203, 0.2)
    """
    c = _sni_controller(controller)
    t = check_delay(tau)
    lams, _ = _eigenvalues(H_or_eigenvalues)
    lam_max = float(lams.max())
    if lam_max <= 0:
        raise ConsensusInputError(
            "H", lams.tolist(), "a nonzero grounded Laplacian (lambda_max > 0)"
        )
    return critical_gain_for_delay(c, t) / lam_max


# ---------------------------------------------------------------------------------------
# the "neighbors" model
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NeighborsModalMargin:
    """Exact delay margin of the "neighbors" model on a regular graph, every follower pinned.

    Attributes
    ----------
    tau : float
        Min over the adjacency eigenvalues mu of the mode margins (``inf``: every delay).
    mu_binding : float or None
    frequency : float or None
    degree : float
        The common ``deg_i`` (weighted).
    pin : float
        The common pinning weight ``a_i0``.
    mus : tuple of float
        Distinct eigenvalues of the followers' adjacency.
    taus : tuple of float
        Their margins.
    delay_free_stable : bool
    """

    tau: float
    mu_binding: float | None
    frequency: float | None
    degree: float
    pin: float
    mus: tuple[float, ...]
    taus: tuple[float, ...]
    delay_free_stable: bool


def _split(
    A: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(A_f, deg, a_0)`` from an (N + 1)-node adjacency."""
    af = A[1:, 1:]
    return af, af.sum(axis=1), A[1:, 0]


def _neighbors_inputs(
    controller: Any, k: float, adjacency: ArrayLike
) -> tuple[Controller, float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The checked controller and gain, and the graph split into (follower adjacency,
    follower degrees, leader links) of the "neighbors" model's tests."""
    c = _sni_controller(controller)
    kk = check_gain_value(k)
    A = validate_adjacency(adjacency)
    if A.shape[0] < 2:
        raise ConsensusInputError("adjacency", A.shape, "a leader and at least one follower")
    af, deg, pin = _split(A)
    return c, kk, af, deg, pin


def neighbors_modal_margin(controller: Any, k: float, adjacency: ArrayLike) -> NeighborsModalMargin:
    """Exact "neighbors"-model margin for a regular graph whose followers are all pinned alike.

    Each eigenvalue mu of the followers' adjacency gives ``p + q e^{-s tau}`` with
    ``p = s d + k (deg + a_0) n`` and ``q = -k mu n`` (module docstring).

    Examples
    --------
    >>> from leadfollow.consensus.graph import adjacency_from_edges
    >>> ring = [(0, i) for i in range(1, 5)] + [(1, 2), (2, 3), (3, 4), (4, 1)]
    >>> r = neighbors_modal_margin(([1.0], [0.0025, 0.1, 1.0]), 1.5, adjacency_from_edges(5, ring))
    >>> r.degree, r.mus, r.tau
    (2.0, (-2.0, 0.0, 2.0), inf)
    >>> r = neighbors_modal_margin(([1.0], [0.0025, 0.1, 1.0]), 7.0, adjacency_from_edges(5, ring))
    >>> round(r.tau, 6), r.mu_binding, r.taus[1]
    (0.009356, -2.0, inf)
    """
    c, kk, af, deg, pin = _neighbors_inputs(controller, k, adjacency)
    if np.ptp(deg) > 1e-12 * max(1.0, float(deg.max())) or np.ptp(pin) > 1e-12 or pin[0] <= 0:
        raise ConsensusInputError(
            "adjacency",
            f"degrees {sorted(set(deg.round(12).tolist()))}, "
            f"pins {sorted(set(pin.round(12).tolist()))}",
            "a regular follower graph with every follower pinned with the same weight "
            "(else the modes do not separate: use neighbors_delay_independent)",
        )
    d0, a0 = float(deg[0]), float(pin[0])
    mus = np.unique(np.round(np.linalg.eigvalsh(af), 10))
    num, den = from_high(c.num), from_high(c.den)
    p = poly_add([Fraction(0), *den], poly_scale(num, Fraction(kk) * Fraction(d0 + a0)))
    taus: list[float] = []
    freqs: list[float | None] = []
    all_stable = True
    for mu in mus:
        q = poly_scale(num, -Fraction(kk) * Fraction(float(mu)))
        stable = routh_hurwitz(poly_add(p, q))
        all_stable = all_stable and stable
        cross = _quasi_crossovers(p, q) if q else ()
        if not stable:
            taus.append(0.0)
            freqs.append(None)
        elif not cross:
            taus.append(math.inf)
            freqs.append(None)
        else:
            best = min(cross, key=lambda cr: cr.delay)
            taus.append(best.delay)
            freqs.append(best.frequency)
    i = int(np.argmin(taus))
    finite = taus[i] < math.inf
    return NeighborsModalMargin(
        tau=taus[i],
        mu_binding=float(mus[i]) if finite else None,
        frequency=freqs[i],
        degree=d0,
        pin=a0,
        mus=tuple(float(m) for m in mus),
        taus=tuple(taus),
        delay_free_stable=all_stable,
    )


@dataclass(frozen=True)
class NeighborsCertificate:
    """Sufficient condition for the "neighbors" model: stable for every delay tau >= 0.

    A *bound*: ``certified`` False certifies nothing (the system may still be stable).

    Attributes
    ----------
    certified : bool
    rho : float
        ``rho(Delta^{-1} A_f)`` (< 1 iff H is nonsingular), inflated by 1e-12 relative.
    worst_delta : float or None
        The ``delta_i = deg_i + a_i0`` whose inequality fails first (None when certified).
    reason : str
    """

    certified: bool
    rho: float
    worst_delta: float | None
    reason: str


def neighbors_delay_independent(
    controller: Any, k: float, adjacency: ArrayLike
) -> NeighborsCertificate:
    """Scaled small-gain (Perron-Frobenius) test of the "neighbors" model for any graph.

    Checks, exactly in ``x = w^2``, that ``|jw d + k delta n|^2 - rho^2 k^2 delta^2 |n|^2 > 0``
    on ``[0, inf)`` and ``s d + k delta n`` is Hurwitz for every distinct
    ``delta_i = deg_i + a_i0`` (module docstring for the derivation).

    Examples
    --------
    >>> from leadfollow.consensus.graph import adjacency_from_edges
    >>> A = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])  # pinned path
    >>> r = neighbors_delay_independent(([1.0], [0.0025, 0.1, 1.0]), 1.5, A)
    >>> r.certified, round(r.rho, 4)
    (True, 0.9239)
    >>> neighbors_delay_independent(([1.0], [0.0025, 0.1, 1.0]), 15.0, A).certified
    False
    """
    c, kk, af, deg, pin = _neighbors_inputs(controller, k, adjacency)
    delta = deg + pin
    if np.any(delta <= 0):
        who = int(np.argmax(delta <= 0)) + 1
        return NeighborsCertificate(False, math.inf, 0.0, f"follower {who} has no neighbour")
    scale = 1.0 / np.sqrt(delta)
    sym = scale[:, None] * af * scale[None, :]
    rho = float(np.max(np.abs(np.linalg.eigvalsh(sym)))) * (1 + 1e-12)
    if rho >= 1:
        return NeighborsCertificate(
            False, rho, None, f"rho(Delta^-1 A_f) = {rho:.6g} >= 1: H is singular"
        )
    num, den = from_high(c.num), from_high(c.den)
    n2 = _mag2(num)
    r2 = Fraction(rho) ** 2
    for dl in np.unique(delta):
        g = Fraction(kk) * Fraction(float(dl))
        p = poly_add([Fraction(0), *den], poly_scale(num, g))
        if not routh_hurwitz(p):
            return NeighborsCertificate(
                False, rho, float(dl), f"s d + k delta n is not Hurwitz for delta = {dl:g}"
            )
        F = poly_sub(_mag2(p), poly_scale(n2, r2 * g * g))
        if sign_at(F, 0) <= 0 or positive_roots(F):
            return NeighborsCertificate(
                False,
                rho,
                float(dl),
                f"rho |k C| delta >= |jw + k C delta| somewhere for delta = {dl:g}",
            )
    return NeighborsCertificate(
        True, rho, None, "stable for every delay tau >= 0 (sufficient condition, a bound)"
    )
