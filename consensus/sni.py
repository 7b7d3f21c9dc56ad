"""Exact strict-negative-imaginary (SNI) test for a SISO transfer function C(s) = n(s)/d(s).

Theorem 1 needs C SNI with C(0) > 0. For a proper real-rational SISO C, SNI means: no pole in
Re s >= 0 and ``j[C(jw) - C(jw)*] > 0``, i.e. ``Im C(jw) < 0``, for every ``w > 0``.
Everything here is decided with exact rational arithmetic (``fractions.Fraction``; a float
coefficient is converted exactly; the toolkit is ``leadfollow.consensus.polynomials``), never by
sampling frequencies:

* **proper**: ``deg n <= deg d``.
* **Hurwitz**: exact Routh array of d. A zero pivot or a row of zeros means "not Hurwitz";
  the reason then says *unstable* (a root with Re s > 0) or *marginal* (roots on the imaginary
  axis, none to the right). The split is exact: roots symmetric about the origin are those of
  ``gcd(d(s), d(-s))``; the imaginary-axis ones are the real roots ``w`` of
  ``gcd(Re d(jw), Im d(jw))`` (counted with a Sturm sequence); the rest of d, with those
  factors divided out, has no symmetric roots and is Hurwitz iff Routh says so.
* **C(0) > 0**.
* **Im C(jw) < 0 for all w > 0**: ``Im C(jw) = Im[n(jw) d(-jw)] / |d(jw)|^2`` and
  ``Im[n(jw) d(-jw)] = w q(w^2)`` for a real polynomial q. The condition holds iff ``q != 0``,
  q has no root in (0, inf) (a double root touches zero: negative imaginary but not strictly)
  and q < 0 somewhere there. Roots in (0, inf) are counted with a Sturm sequence.

Example: ``(2s^2 + s + 1)/(s + 1)^3`` has ``q(x) = -2 (x - 1)^2``: ``Im C(j1) = 0``, so it is
NI but not SNI, which a frequency sweep would not see.

Examples
--------
>>> sni_test([1], [1, 2, 1]).is_sni
True
>>> r = sni_test([2, 1, 1], [1, 3, 3, 1])
>>> r.is_sni, r.touch_frequencies
(False, (1.0,))
>>> print(r.reason)
Im C(jw) touches zero at w = 1 (negative imaginary, not strictly)
>>> sni_test([1], [1, -1]).reason
'unstable pole (Re s > 0) at s = 1; C(0) = -1 <= 0'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import control
import numpy as np
from leadfollow.consensus.controller import (
    Controller,
    normalise_coefficients,
    validate_coefficients,
)
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.polynomials import (
    Poly,
    frequency_polys,
    from_high,
    isolate_roots,
    jw_parts,
    midpoint,
    monic,
    negate_argument,
    poly_divmod,
    poly_gcd,
    positive_roots,
    refine_root,
    root_bound,
    routh_hurwitz,
    sign_at,
    square_free,
    to_high_float,
)

__all__ = ["SNIResult", "hurwitz_test", "is_hurwitz", "sni_test"]


@dataclass(frozen=True)
class _Stability:
    hurwitz: bool
    marginal: bool  # roots on the imaginary axis, none with Re s > 0
    axis_frequencies: tuple[float, ...]  # w >= 0 with d(jw) = 0
    reason: str


def _stability(den: Poly) -> _Stability:
    if routh_hurwitz(den):
        return _Stability(True, False, (), "")
    # Imaginary-axis roots: real roots of gcd(Re d(jw), Im d(jw)).
    re, im = jw_parts(den)
    axis = poly_gcd(re, im) if (re and im) else monic(re or im)
    axis_sf = square_free(axis)
    freqs: list[float] = []
    n_symmetric_off_axis = 0
    if axis_sf and axis_sf[0] == 0:  # d(0) = 0: a pole at s = 0 (simple root w = 0)
        freqs.append(0.0)
        axis_sf = axis_sf[1:]
    if len(axis_sf) > 1:
        bound = root_bound(axis_sf)
        ivs = isolate_roots(axis_sf, -bound, bound)
        freqs = sorted(
            {*freqs, *(abs(float(midpoint(refine_root(axis_sf, a, b)))) for a, b in ivs)}
        )
        n_symmetric_off_axis = (len(axis_sf) - 1) - len(ivs)
    # Remove every root symmetric about the origin and Routh-test the rest.
    sym = square_free(poly_gcd(den, negate_argument(den)))
    rest = list(den)
    if len(sym) > 1:
        while True:
            quo, rem = poly_divmod(rest, sym)
            if rem:
                break
            rest = quo
    unstable = n_symmetric_off_axis > 0 or not routh_hurwitz(rest)
    if unstable:
        roots = np.roots(to_high_float(den))
        worst = roots[np.argmax(roots.real)]
        return _Stability(
            False, False, tuple(freqs), f"unstable pole (Re s > 0) at s = {_fmt_complex(worst)}"
        )
    where = ", ".join("s = 0" if w == 0 else f"s = ±{w:.6g}j" for w in freqs)
    return _Stability(False, True, tuple(freqs), f"marginal pole on the imaginary axis at {where}")


def _fmt_complex(z: complex) -> str:
    if abs(z.imag) <= 1e-12 * max(1.0, abs(z.real)):
        return f"{z.real:.6g}"
    return f"{z.real:.6g} ± {abs(z.imag):.6g}j"


def _check_den(den: Sequence[float]) -> tuple[float, ...]:
    coeffs = validate_coefficients(den, "den")
    if coeffs[0] == 0.0:
        raise ConsensusInputError("den", coeffs, "a nonzero leading (highest power) coefficient")
    return coeffs


def is_hurwitz(den: Sequence[float]) -> bool:
    """Exact Routh-Hurwitz test: every root of ``den`` (highest power first) has Re s < 0.

    Examples
    --------
    >>> is_hurwitz([1, 2, 1]), is_hurwitz([1, 0, 1]), is_hurwitz([1, 1, -1])
    (True, False, False)
    """
    return routh_hurwitz(from_high(_check_den(den)))


def hurwitz_test(den: Sequence[float]) -> tuple[bool, bool, str]:
    """Exact stability class of a polynomial: ``(hurwitz, marginal, reason)``.

    ``marginal`` means roots on the imaginary axis and none with Re s > 0.

    Examples
    --------
    >>> hurwitz_test([1, 0, 4])
    (False, True, 'marginal pole on the imaginary axis at s = ±2j')
    >>> hurwitz_test([1, 1, 0])
    (False, True, 'marginal pole on the imaginary axis at s = 0')
    """
    st = _stability(from_high(_check_den(den)))
    return st.hurwitz, st.marginal, st.reason


# ---------------------------------------------------------------------------------------
# SNI test
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SNIResult:
    """Verdict of :func:`sni_test`.

    Attributes
    ----------
    is_sni : bool
        SNI **and** C(0) > 0 (what Theorem 1 requires).
    reason : str
        Why (every failing condition, joined by ``"; "``), or a summary when SNI.
    proper, hurwitz : bool
    marginal : bool
        Denominator roots on the imaginary axis and none with Re s > 0.
    dc_gain : float
        C(0) (``±inf`` for an uncancelled pole at 0).
    imag_negative : bool
        ``Im C(jw) < 0`` for every ``w > 0``.
    strictly_negative_imaginary : bool
        proper, Hurwitz and ``imag_negative`` (SNI in the literature's sense, no DC condition).
    touch_frequencies : tuple of float
        Every ``w > 0`` with ``Im C(jw) = 0`` (the roots of q in (0, inf), as ``sqrt(x)``).
    positive_imag_frequency : float or None
        A witness ``w > 0`` with ``Im C(jw) > 0``, if any.
    q : tuple of float
        q(x), highest power first, with ``Im[n(jw) d(-jw)] = w q(w^2)``.
    """

    is_sni: bool
    reason: str
    hurwitz: bool
    proper: bool
    dc_gain: float
    touch_frequencies: tuple[float, ...]
    marginal: bool
    imag_negative: bool
    strictly_negative_imaginary: bool
    positive_imag_frequency: float | None
    q: tuple[float, ...]


def _coefficients(controller_or_num: Any, den: Any) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if isinstance(controller_or_num, Controller):
        if den is not None:
            raise ConsensusInputError("den", den, "None when a Controller is given")
        return controller_or_num.num, controller_or_num.den
    if isinstance(controller_or_num, control.TransferFunction):
        c = Controller.from_tf(controller_or_num)
        return c.num, c.den
    if den is None:
        raise ConsensusInputError("controller.den", den, "denominator coefficients")
    return normalise_coefficients(controller_or_num, den)


def _dc_gain(num: Poly, den: Poly) -> float:
    n, d = list(num), list(den)
    while n and d and n[0] == 0 and d[0] == 0:
        n, d = n[1:], d[1:]
    if not n:
        return 0.0
    if d[0] == 0:
        lowest = next(c for c in d if c != 0)
        return math.copysign(math.inf, float(n[0] * lowest))
    return float(n[0] / d[0])


def _fmt_w(w: float) -> str:
    return f"{w:.6g}"


def _nice_point(a: Fraction, b: Fraction | None) -> Fraction:
    """A simple rational x in (a, b) (b None = unbounded), preferring perfect squares."""
    squares = [Fraction(k * k) for k in range(1, 100)] + [Fraction(1, k * k) for k in range(2, 100)]
    for cand in squares:
        if a < cand and (b is None or cand < b):
            return cand
    return (a + b) / 2 if b is not None else Fraction(math.floor(a) + 1)


@dataclass(frozen=True)
class _ImagSign:
    """The sign of ``Im C(jw)`` (of ``q(w^2)``) over ``w > 0``."""

    negative: bool  # Im C(jw) < 0 for every w > 0
    touch: tuple[float, ...]  # the w > 0 where q vanishes
    witness: float | None  # a w with Im C(jw) > 0
    failure: str  # why not strictly negative ("" when it is)


def _imag_sign(q: Poly) -> _ImagSign:
    """Exact: Sturm roots of q, and the sign of q at a rational in each gap between them."""
    if not q:
        return _ImagSign(False, (), None, "Im C(jw) = 0 for every w (q is identically zero)")
    roots = positive_roots(q)
    touch = tuple(math.sqrt(float(midpoint(iv))) for iv in roots)
    ends: list[Fraction] = [Fraction(0)]
    for a, b in roots:
        ends += [a, b]
    gaps: list[tuple[Fraction, Fraction | None]] = [
        (ends[2 * i], ends[2 * i + 1]) for i in range(len(roots))
    ]
    gaps.append((ends[-1], None))
    for left, right in gaps:
        pt = _nice_point(left, right)
        if sign_at(q, pt) > 0:
            witness = math.sqrt(float(pt))
            return _ImagSign(False, touch, witness, f"Im C(jw) > 0 at w = {_fmt_w(witness)}")
    if roots:
        ws = ", ".join(_fmt_w(w) for w in touch)
        why = f"Im C(jw) touches zero at w = {ws} (negative imaginary, not strictly)"
        return _ImagSign(False, touch, None, why)
    return _ImagSign(True, (), None, "")


def sni_test(controller_or_num: Any, den: Sequence[float] | None = None) -> SNIResult:
    """Exact SNI verdict (with the C(0) > 0 condition of Theorem 1); no frequency sweep.

    Parameters
    ----------
    controller_or_num : Controller, control.TransferFunction or sequence of float
        A controller, or the numerator coefficients (highest power first).
    den : sequence of float, optional
        Denominator coefficients when ``controller_or_num`` is a numerator. Improper pairs
        are allowed here (the verdict is "improper"); a ``Controller`` rejects them.

    Returns
    -------
    SNIResult

    Raises
    ------
    ConsensusInputError
        Empty, non-numeric or non-finite coefficients, ``den[0] = 0``, a zero numerator.

    Examples
    --------
    >>> sni_test([0.1, 1], [1, 0.2, 1]).is_sni
    True
    >>> sni_test([1, 1], [0.1, 1]).reason
    'Im C(jw) > 0 at w = 1'
    >>> sni_test([1, 0, 0], [1, 1]).reason
    'improper: deg n = 2 > deg d = 1; C(0) = 0 <= 0; Im C(jw) > 0 at w = 1'
    """
    num_f, den_f = _coefficients(controller_or_num, den)
    num, dpoly = from_high(num_f), from_high(den_f)
    proper = len(num) <= len(dpoly)
    st, dc = _stability(dpoly), _dc_gain(num, dpoly)
    q = frequency_polys(num, dpoly)[1]
    im = _imag_sign(q)
    failures = [
        "" if proper else f"improper: deg n = {len(num) - 1} > deg d = {len(dpoly) - 1}",
        "" if st.hurwitz else st.reason,
        "" if dc > 0 else f"C(0) = {dc:.6g} <= 0",
        im.failure,
    ]
    strict = proper and st.hurwitz and im.negative
    is_sni = strict and dc > 0
    if is_sni:
        reason = f"SNI: proper, Hurwitz, C(0) = {dc:.6g} > 0, Im C(jw) < 0 for all w > 0"
    else:
        reason = "; ".join(f for f in failures if f)
    return SNIResult(
        is_sni=is_sni,
        reason=reason,
        hurwitz=st.hurwitz,
        proper=proper,
        dc_gain=dc,
        touch_frequencies=im.touch,
        marginal=st.marginal,
        imag_negative=im.negative,
        strictly_negative_imaginary=strict,
        positive_imag_frequency=im.witness,
        q=to_high_float(q),
    )
