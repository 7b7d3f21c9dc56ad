"""Exact strict-negative-imaginary (SNI) test for a SISO transfer function C(s) = n(s)/d(s).

Theorem 1 needs C SNI with C(0) > 0. For a proper real-rational SISO C, SNI means: no pole in
Re s >= 0 and ``j[C(jw) - C(jw)*] > 0``, i.e. ``Im C(jw) < 0``, for every ``w > 0``.
Everything here is decided with exact rational arithmetic (``fractions.Fraction``; a float
coefficient is converted exactly), never by sampling frequencies:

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

import itertools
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

__all__ = ["SNIResult", "hurwitz_test", "is_hurwitz", "sni_test"]

# ---------------------------------------------------------------------------------------
# Exact polynomial arithmetic. Polynomials are lists of Fraction, LOWEST power first, with no
# trailing zeros (the zero polynomial is []). Shared with leadfollow.consensus.gain.
# ---------------------------------------------------------------------------------------
Poly = list[Fraction]


def _trim(p: Sequence[Fraction]) -> Poly:
    out = list(p)
    while out and out[-1] == 0:
        out.pop()
    return out


def _from_high(coeffs: Sequence[float]) -> Poly:
    """Exact polynomial from float coefficients, highest power first."""
    return _trim([Fraction(c) for c in reversed(coeffs)])


def _to_high_float(p: Poly) -> tuple[float, ...]:
    return tuple(float(c) for c in reversed(p)) if p else (0.0,)


def _add(p: Poly, q: Poly) -> Poly:
    n = max(len(p), len(q))
    zero = Fraction(0)
    return _trim(
        [(p[i] if i < len(p) else zero) + (q[i] if i < len(q) else zero) for i in range(n)]
    )


def _scale(p: Poly, c: Fraction | int) -> Poly:
    return _trim([c * a for a in p])


def _sub(p: Poly, q: Poly) -> Poly:
    return _add(p, _scale(q, -1))


def _mul(p: Poly, q: Poly) -> Poly:
    if not p or not q:
        return []
    out = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        if a:
            for j, b in enumerate(q):
                out[i + j] += a * b
    return _trim(out)


def _divmod(p: Poly, q: Poly) -> tuple[Poly, Poly]:
    if not q:
        raise ZeroDivisionError("polynomial division by zero")
    r = list(p)
    dq = len(q) - 1
    quo = [Fraction(0)] * max(len(p) - dq, 0)
    lead = q[-1]
    while len(r) - 1 >= dq and r:
        shift = len(r) - 1 - dq
        c = r[-1] / lead
        quo[shift] = c
        for i, b in enumerate(q):
            r[i + shift] -= c * b
        r = _trim(r)
    return _trim(quo), r


def _monic(p: Poly) -> Poly:
    return [c / p[-1] for c in p] if p else []


def _gcd(p: Poly, q: Poly) -> Poly:
    a, b = _trim(p), _trim(q)
    while b:
        a, b = b, _divmod(a, b)[1]
    return _monic(a)


def _deriv(p: Poly) -> Poly:
    return _trim([i * c for i, c in enumerate(p)][1:])


def _eval(p: Poly, x: Fraction) -> Fraction:
    acc = Fraction(0)
    for c in reversed(p):
        acc = acc * x + c
    return acc


def _sqfree(p: Poly) -> Poly:
    """Square-free part ``p / gcd(p, p')`` (same distinct roots, all simple)."""
    if len(p) <= 2:
        return list(p)
    return _divmod(p, _gcd(p, _deriv(p)))[0]


def _neg_arg(p: Poly) -> Poly:
    """``p(-s)``."""
    return [c if i % 2 == 0 else -c for i, c in enumerate(p)]


def _jw_parts(p: Poly) -> tuple[Poly, Poly]:
    """Real polynomials ``(R, I)`` in w with ``p(jw) = R(w) + j I(w)``."""
    re = [Fraction(0)] * len(p)
    im = [Fraction(0)] * len(p)
    for k, c in enumerate(p):
        sign = 1 if k % 4 in (0, 1) else -1
        (re if k % 2 == 0 else im)[k] = sign * c
    return _trim(re), _trim(im)


def _even_to_x(p: Poly) -> Poly:
    """``r`` with ``p(w) = r(w^2)`` for an even polynomial p."""
    return _trim(p[0::2])


def _odd_to_x(p: Poly) -> Poly:
    """``r`` with ``p(w) = w r(w^2)`` for an odd polynomial p."""
    return _trim(p[1::2])


def _frequency_polys(num: Poly, den: Poly) -> tuple[Poly, Poly, Poly]:
    """``(Pr, q, D)`` in ``x = w^2``: ``n(jw) d(-jw) = Pr(x) + j w q(x)``, ``|d(jw)|^2 = D(x)``.

    So ``Re C(jw) = Pr(x)/D(x)`` and ``Im C(jw) = w q(x)/D(x)``.
    """
    nr, ni = _jw_parts(num)
    dr, di = _jw_parts(den)  # d(-jw) = dr - j di
    re = _add(_mul(nr, dr), _mul(ni, di))
    im = _sub(_mul(ni, dr), _mul(nr, di))
    mag = _add(_mul(dr, dr), _mul(di, di))
    return _even_to_x(re), _odd_to_x(im), _even_to_x(mag)


def _sign(x: Fraction | float) -> int:
    return (x > 0) - (x < 0)


def _sign_at(p: Poly, x: Fraction | float) -> int:
    """Sign of p at a rational point or at ``±math.inf``."""
    if not p:
        return 0
    if x == math.inf:
        return _sign(p[-1])
    if x == -math.inf:
        return _sign(p[-1]) * (-1 if (len(p) - 1) % 2 else 1)
    return _sign(_eval(p, Fraction(x)))


def _sturm(p: Poly) -> list[Poly]:
    seq = [p, _deriv(p)]
    while seq[-1]:
        r = _divmod(seq[-2], seq[-1])[1]
        if not r:
            break
        seq.append(_scale(r, -1))
    return [s for s in seq if s]


def _variations(seq: list[Poly], x: Fraction | float) -> int:
    signs = [s for s in (_sign_at(p, x) for p in seq) if s != 0]
    return sum(1 for a, b in itertools.pairwise(signs) if a != b)


def _count_roots(p: Poly, lo: Fraction | float, hi: Fraction | float) -> int:
    """Distinct real roots of p in (lo, hi); lo and hi (possibly ±inf) must not be roots."""
    if len(p) <= 1:
        return 0
    seq = _sturm(p)
    return _variations(seq, lo) - _variations(seq, hi)


def _root_bound(p: Poly) -> Fraction:
    """Cauchy bound (plus one): every root has ``|r| < 2 + max |c_i / c_n|``."""
    lead = abs(p[-1])
    return 2 + max((abs(c) / lead for c in p[:-1]), default=Fraction(0))


def _nonroot_near(p: Poly, x: Fraction, lo: Fraction, hi: Fraction) -> Fraction:
    """A point of (lo, hi) close to x where p does not vanish."""
    if _eval(p, x) != 0:
        return x
    step = (hi - lo) / 7
    for k in range(1, 64):
        for cand in (x + step / k, x - step / k):
            if lo < cand < hi and _eval(p, cand) != 0:
                return cand
    raise RuntimeError("no non-root found")  # pragma: no cover - p has finitely many roots


def _isolate(p: Poly, lo: Fraction, hi: Fraction) -> list[tuple[Fraction, Fraction]]:
    """Disjoint intervals ``(a, b)``, each holding exactly one root of square-free p.

    ``lo`` and ``hi`` must not be roots; the intervals' ends are not roots either.
    """
    seq = _sturm(p)
    out: list[tuple[Fraction, Fraction]] = []
    stack = [(lo, hi, _variations(seq, lo) - _variations(seq, hi))]
    while stack:
        a, b, n = stack.pop()
        if n == 0:
            continue
        if n == 1:
            out.append((a, b))
            continue
        m = _nonroot_near(p, (a + b) / 2, a, b)
        vm = _variations(seq, m)
        stack.append((a, m, _variations(seq, a) - vm))
        stack.append((m, b, vm - _variations(seq, b)))
    return sorted(out)


def _refine(p: Poly, a: Fraction, b: Fraction, rel: float = 2.0**-70) -> tuple[Fraction, Fraction]:
    """Shrink an isolating interval of a simple root of p (sign change) by bisection."""
    sa = _sign_at(p, a)
    while b - a > rel * max(abs(a), abs(b), Fraction(1, 10**12)):
        m = (a + b) / 2
        sm = _sign_at(p, m)
        if sm == 0:
            return m, m
        if sm == sa:
            a = m
        else:
            b = m
    return a, b


def _positive_roots(p: Poly) -> list[tuple[Fraction, Fraction]]:
    """Isolating intervals of the distinct roots of p in (0, inf), refined to ~1e-21."""
    sf = _sqfree(p)
    while sf and sf[0] == 0:  # a root at 0 does not count
        sf = sf[1:]
    if len(sf) <= 1:
        return []
    bound = _root_bound(sf)
    return [_refine(sf, a, b) for a, b in _isolate(sf, Fraction(0), bound)]


def _mid(iv: tuple[Fraction, Fraction]) -> Fraction:
    return (iv[0] + iv[1]) / 2


# ---------------------------------------------------------------------------------------
# Routh-Hurwitz
# ---------------------------------------------------------------------------------------
def _routh_first_column(p: Poly) -> tuple[list[Fraction], str]:
    """First column of the exact Routh array of p (degree n >= 0).

    ``event`` is ``""`` when the array completes (n + 1 entries), ``"zero pivot"`` or
    ``"row of zeros"`` when it breaks down (either way p is not Hurwitz).
    """
    high = list(reversed(p))
    n = len(high) - 1
    if n == 0:
        return [high[0]], ""
    width = n // 2 + 1
    zero = Fraction(0)
    prev = high[0::2] + [zero] * (width - len(high[0::2]))
    cur = high[1::2] + [zero] * (width - len(high[1::2]))
    col = [prev[0]]
    for row in range(1, n + 1):
        if all(c == 0 for c in cur):
            return col, "row of zeros"
        if cur[0] == 0:
            return [*col, cur[0]], "zero pivot"
        col.append(cur[0])
        if row == n:
            break
        nxt = [(cur[0] * prev[j + 1] - prev[0] * cur[j + 1]) / cur[0] for j in range(width - 1)]
        prev, cur = cur, [*nxt, zero]
    return col, ""


def _routh_hurwitz(p: Poly) -> bool:
    """Exact: every root of p (degree >= 0, nonzero) has Re s < 0."""
    if not p:
        return False
    if len(p) == 1:
        return True
    col, event = _routh_first_column(p)
    if event or len(col) != len(p):
        return False
    return all(c > 0 for c in col) or all(c < 0 for c in col)


@dataclass(frozen=True)
class _Stability:
    hurwitz: bool
    marginal: bool  # roots on the imaginary axis, none with Re s > 0
    axis_frequencies: tuple[float, ...]  # w >= 0 with d(jw) = 0
    reason: str


def _stability(den: Poly) -> _Stability:
    if _routh_hurwitz(den):
        return _Stability(True, False, (), "")
    # Imaginary-axis roots: real roots of gcd(Re d(jw), Im d(jw)).
    re, im = _jw_parts(den)
    axis = _gcd(re, im) if (re and im) else _monic(re or im)
    axis_sf = _sqfree(axis)
    freqs: list[float] = []
    n_symmetric_off_axis = 0
    if axis_sf and axis_sf[0] == 0:  # d(0) = 0: a pole at s = 0 (simple root w = 0)
        freqs.append(0.0)
        axis_sf = axis_sf[1:]
    if len(axis_sf) > 1:
        bound = _root_bound(axis_sf)
        ivs = _isolate(axis_sf, -bound, bound)
        freqs = sorted({*freqs, *(abs(float(_mid(_refine(axis_sf, a, b)))) for a, b in ivs)})
        n_symmetric_off_axis = (len(axis_sf) - 1) - len(ivs)
    # Remove every root symmetric about the origin and Routh-test the rest.
    sym = _sqfree(_gcd(den, _neg_arg(den)))
    rest = list(den)
    if len(sym) > 1:
        while True:
            quo, rem = _divmod(rest, sym)
            if rem:
                break
            rest = quo
    unstable = n_symmetric_off_axis > 0 or not _routh_hurwitz(rest)
    if unstable:
        roots = np.roots(_to_high_float(den))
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
    return _routh_hurwitz(_from_high(_check_den(den)))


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
    st = _stability(_from_high(_check_den(den)))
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
        Empty, non-numeric or non-finite coefficients, a zero leading denominator
        coefficient, a zero numerator.

    Examples
    --------
    >>> sni_test([0.1, 1], [1, 0.2, 1]).is_sni
    True
    >>> sni_test([1, 1], [0.1, 1]).reason
    'Im C(jw) > 0 at w = 1'
    >>> sni_test([-1], [1, 1]).reason
    'C(0) = -1 <= 0; Im C(jw) > 0 at w = 1'
    >>> sni_test([1, 0, 0], [1, 1]).reason
    'improper: deg n = 2 > deg d = 1; C(0) = 0 <= 0; Im C(jw) > 0 at w = 1'
    """
    num_f, den_f = _coefficients(controller_or_num, den)
    num, dpoly = _from_high(num_f), _from_high(den_f)
    failures: list[str] = []

    proper = len(num) <= len(dpoly)
    if not proper:
        failures.append(f"improper: deg n = {len(num) - 1} > deg d = {len(dpoly) - 1}")

    st = _stability(dpoly)
    if not st.hurwitz:
        failures.append(st.reason)

    dc = _dc_gain(num, dpoly)
    if not dc > 0:
        failures.append(f"C(0) = {dc:.6g} <= 0")

    _, q, _ = _frequency_polys(num, dpoly)
    touch: tuple[float, ...] = ()
    witness: float | None = None
    if not q:
        imag_negative = False
        failures.append("Im C(jw) = 0 for every w (q is identically zero)")
    else:
        roots = _positive_roots(q)
        touch = tuple(math.sqrt(float(_mid(iv))) for iv in roots)
        # Sign of q on each gap between consecutive positive roots (exact, at rationals).
        ends: list[Fraction] = [Fraction(0)]
        for a, b in roots:
            ends += [a, b]
        gaps = [(ends[2 * i], ends[2 * i + 1]) for i in range(len(roots))]
        gaps.append((ends[-1], None))  # type: ignore[arg-type]
        positive_at: Fraction | None = None
        for a, b in gaps:
            pt = _nice_point(a, b)
            if _sign_at(q, pt) > 0:
                positive_at = pt
                break
        imag_negative = not roots and positive_at is None
        if positive_at is not None:
            witness = math.sqrt(float(positive_at))
            failures.append(f"Im C(jw) > 0 at w = {_fmt_w(witness)}")
        elif roots:
            ws = ", ".join(_fmt_w(w) for w in touch)
            failures.append(f"Im C(jw) touches zero at w = {ws} (negative imaginary, not strictly)")

    strict = proper and st.hurwitz and imag_negative
    is_sni = strict and dc > 0
    if is_sni:
        reason = f"SNI: proper, Hurwitz, C(0) = {dc:.6g} > 0, Im C(jw) < 0 for all w > 0"
    else:
        reason = "; ".join(failures)
    return SNIResult(
        is_sni=is_sni,
        reason=reason,
        hurwitz=st.hurwitz,
        proper=proper,
        dc_gain=dc,
        touch_frequencies=touch,
        marginal=st.marginal,
        imag_negative=imag_negative,
        strictly_negative_imaginary=strict,
        positive_imag_frequency=witness,
        q=_to_high_float(q),
    )
