"""Exact polynomial toolkit in rational arithmetic: arithmetic, Sturm sequences, Routh arrays.

Polynomials are lists of :class:`fractions.Fraction`, **lowest** power first, with no trailing
zeros (the zero polynomial is ``[]``); a float coefficient converts exactly (:func:`from_high`).
Nothing here samples or rounds, so the verdicts are exact:

* arithmetic: :func:`poly_add`, :func:`poly_sub`, :func:`poly_scale`, :func:`poly_mul`,
  :func:`poly_divmod`, :func:`poly_gcd`, :func:`monic`, :func:`derivative`, :func:`evaluate`,
  :func:`square_free`, :func:`negate_argument`;
* on the imaginary axis: :func:`jw_parts`, :func:`even_to_x`, :func:`odd_to_x` and
  :func:`frequency_polys` (``Re C(jw)``, ``Im C(jw)`` as polynomials in ``x = w^2``);
* real roots: :func:`sign_at`, :func:`sturm_sequence`, :func:`sign_variations`,
  :func:`count_roots`, :func:`root_bound`, :func:`isolate_roots`, :func:`refine_root`,
  :func:`positive_roots`, :func:`midpoint`;
* stability: :func:`routh_first_column`, :func:`routh_hurwitz`.

Used by the SNI test (``leadfollow.consensus.sni``) and the gain margin of Theorem 1
(``leadfollow.consensus.gain``).

Examples
--------
>>> from fractions import Fraction as F
>>> p = poly_mul([F(-1), F(1)], [F(-2), F(1)])  # (s - 1)(s - 2)
>>> p
[Fraction(2, 1), Fraction(-3, 1), Fraction(1, 1)]
>>> count_roots(p, 0, math.inf), routh_hurwitz(p)
(2, False)
>>> routh_hurwitz(from_high([1.0, 3.0, 2.0]))  # (s + 1)(s + 2)
True
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from fractions import Fraction

__all__ = [
    "Poly",
    "count_roots",
    "derivative",
    "evaluate",
    "even_to_x",
    "frequency_polys",
    "from_high",
    "isolate_roots",
    "jw_parts",
    "midpoint",
    "monic",
    "negate_argument",
    "odd_to_x",
    "poly_add",
    "poly_divmod",
    "poly_gcd",
    "poly_mul",
    "poly_scale",
    "poly_sub",
    "positive_roots",
    "refine_root",
    "root_bound",
    "routh_first_column",
    "routh_hurwitz",
    "sign_at",
    "sign_variations",
    "square_free",
    "sturm_sequence",
    "to_high_float",
    "trim",
]

#: A polynomial: exact coefficients, lowest power first, no trailing zeros.
Poly = list[Fraction]


def trim(p: Sequence[Fraction]) -> Poly:
    """Drop trailing (highest-power) zeros: the canonical form of a polynomial.

    Examples
    --------
    >>> trim([Fraction(1), Fraction(0)])
    [Fraction(1, 1)]
    """
    out = list(p)
    while out and out[-1] == 0:
        out.pop()
    return out


def from_high(coeffs: Sequence[float]) -> Poly:
    """Exact polynomial from float coefficients, highest power first.

    Examples
    --------
    >>> from_high([1.0, 0.5])  # s + 1/2
    [Fraction(1, 2), Fraction(1, 1)]
    """
    return trim([Fraction(c) for c in reversed(coeffs)])


def to_high_float(p: Poly) -> tuple[float, ...]:
    """Float coefficients, highest power first (``(0.0,)`` for the zero polynomial).

    Examples
    --------
    >>> to_high_float([Fraction(1, 2), Fraction(1)])
    (1.0, 0.5)
    """
    return tuple(float(c) for c in reversed(p)) if p else (0.0,)


def poly_add(p: Poly, q: Poly) -> Poly:
    """``p + q``.

    Examples
    --------
    >>> poly_add([Fraction(1)], [Fraction(-1), Fraction(1)])
    [Fraction(0, 1), Fraction(1, 1)]
    """
    n = max(len(p), len(q))
    zero = Fraction(0)
    return trim([(p[i] if i < len(p) else zero) + (q[i] if i < len(q) else zero) for i in range(n)])


def poly_scale(p: Poly, c: Fraction | int) -> Poly:
    """``c p``.

    Examples
    --------
    >>> poly_scale([Fraction(1), Fraction(2)], 3)
    [Fraction(3, 1), Fraction(6, 1)]
    """
    return trim([c * a for a in p])


def poly_sub(p: Poly, q: Poly) -> Poly:
    """``p - q``.

    Examples
    --------
    >>> poly_sub([Fraction(1), Fraction(1)], [Fraction(1), Fraction(1)])
    []
    """
    return poly_add(p, poly_scale(q, -1))


def poly_mul(p: Poly, q: Poly) -> Poly:
    """``p q``.

    Examples
    --------
    >>> poly_mul([Fraction(1), Fraction(1)], [Fraction(-1), Fraction(1)])  # (s + 1)(s - 1)
    [Fraction(-1, 1), Fraction(0, 1), Fraction(1, 1)]
    """
    if not p or not q:
        return []
    out = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        if a:
            for j, b in enumerate(q):
                out[i + j] += a * b
    return trim(out)


def poly_divmod(p: Poly, q: Poly) -> tuple[Poly, Poly]:
    """Quotient and remainder of ``p / q`` (``ZeroDivisionError`` for ``q = 0``).

    Examples
    --------
    >>> poly_divmod([Fraction(-1), Fraction(0), Fraction(1)], [Fraction(-1), Fraction(1)])
    ([Fraction(1, 1), Fraction(1, 1)], [])
    """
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
        r = trim(r)
    return trim(quo), r


def monic(p: Poly) -> Poly:
    """``p`` divided by its leading coefficient (``[]`` stays ``[]``).

    Examples
    --------
    >>> monic([Fraction(2), Fraction(4)])
    [Fraction(1, 2), Fraction(1, 1)]
    """
    return [c / p[-1] for c in p] if p else []


def poly_gcd(p: Poly, q: Poly) -> Poly:
    """Monic greatest common divisor (Euclid, exact).

    Examples
    --------
    >>> poly_gcd([Fraction(-1), Fraction(0), Fraction(1)], [Fraction(1), Fraction(1)])
    [Fraction(1, 1), Fraction(1, 1)]
    """
    a, b = trim(p), trim(q)
    while b:
        a, b = b, poly_divmod(a, b)[1]
    return monic(a)


def derivative(p: Poly) -> Poly:
    """``dp/ds``.

    Examples
    --------
    >>> derivative([Fraction(5), Fraction(3), Fraction(1)])
    [Fraction(3, 1), Fraction(2, 1)]
    """
    return trim([i * c for i, c in enumerate(p)][1:])


def evaluate(p: Poly, x: Fraction) -> Fraction:
    """``p(x)`` exactly (Horner).

    Examples
    --------
    >>> evaluate([Fraction(1), Fraction(0), Fraction(1)], Fraction(1, 2))
    Fraction(5, 4)
    """
    acc = Fraction(0)
    for c in reversed(p):
        acc = acc * x + c
    return acc


def square_free(p: Poly) -> Poly:
    """Square-free part ``p / gcd(p, p')`` (same distinct roots, all simple).

    Examples
    --------
    >>> square_free(poly_mul([Fraction(-1), Fraction(1)], [Fraction(-1), Fraction(1)]))  # (s - 1)^2
    [Fraction(-1, 1), Fraction(1, 1)]
    """
    if len(p) <= 2:
        return list(p)
    return poly_divmod(p, poly_gcd(p, derivative(p)))[0]


def negate_argument(p: Poly) -> Poly:
    """``p(-s)``.

    Examples
    --------
    >>> negate_argument([Fraction(1), Fraction(2), Fraction(3)])
    [Fraction(1, 1), Fraction(-2, 1), Fraction(3, 1)]
    """
    return [c if i % 2 == 0 else -c for i, c in enumerate(p)]


def jw_parts(p: Poly) -> tuple[Poly, Poly]:
    """Real polynomials ``(R, I)`` in w with ``p(jw) = R(w) + j I(w)``.

    Examples
    --------
    >>> jw_parts([Fraction(1), Fraction(1)])  # 1 + jw
    ([Fraction(1, 1)], [Fraction(0, 1), Fraction(1, 1)])
    """
    re = [Fraction(0)] * len(p)
    im = [Fraction(0)] * len(p)
    for k, c in enumerate(p):
        sign = 1 if k % 4 in (0, 1) else -1
        (re if k % 2 == 0 else im)[k] = sign * c
    return trim(re), trim(im)


def even_to_x(p: Poly) -> Poly:
    """``r`` with ``p(w) = r(w^2)`` for an even polynomial p.

    Examples
    --------
    >>> even_to_x([Fraction(1), Fraction(0), Fraction(3)])  # 1 + 3 w^2 = r(w^2), r = 1 + 3 x
    [Fraction(1, 1), Fraction(3, 1)]
    """
    return trim(p[0::2])


def odd_to_x(p: Poly) -> Poly:
    """``r`` with ``p(w) = w r(w^2)`` for an odd polynomial p.

    Examples
    --------
    >>> odd_to_x([Fraction(0), Fraction(2), Fraction(0), Fraction(5)])  # 2 w + 5 w^3 = w (2 + 5 x)
    [Fraction(2, 1), Fraction(5, 1)]
    """
    return trim(p[1::2])


def frequency_polys(num: Poly, den: Poly) -> tuple[Poly, Poly, Poly]:
    """``(Pr, q, D)`` in ``x = w^2``: ``n(jw) d(-jw) = Pr(x) + j w q(x)``, ``|d(jw)|^2 = D(x)``.

    So ``Re C(jw) = Pr(x)/D(x)`` and ``Im C(jw) = w q(x)/D(x)``.

    Examples
    --------
    >>> frequency_polys([Fraction(1)], [Fraction(1), Fraction(1)])  # 1/(s+1): (1, -1, 1 + x)
    ([Fraction(1, 1)], [Fraction(-1, 1)], [Fraction(1, 1), Fraction(1, 1)])
    """
    nr, ni = jw_parts(num)
    dr, di = jw_parts(den)  # d(-jw) = dr - j di
    re = poly_add(poly_mul(nr, dr), poly_mul(ni, di))
    im = poly_sub(poly_mul(ni, dr), poly_mul(nr, di))
    mag = poly_add(poly_mul(dr, dr), poly_mul(di, di))
    return even_to_x(re), odd_to_x(im), even_to_x(mag)


def _sign(x: Fraction | float) -> int:
    return (x > 0) - (x < 0)


def sign_at(p: Poly, x: Fraction | float) -> int:
    """Sign of p at a rational point or at ``±math.inf``.

    Examples
    --------
    >>> sign_at([Fraction(-1), Fraction(1)], 0), sign_at([Fraction(-1), Fraction(1)], math.inf)
    (-1, 1)
    """
    if not p:
        return 0
    if x == math.inf:
        return _sign(p[-1])
    if x == -math.inf:
        return _sign(p[-1]) * (-1 if (len(p) - 1) % 2 else 1)
    return _sign(evaluate(p, Fraction(x)))


def sturm_sequence(p: Poly) -> list[Poly]:
    """Sturm sequence ``p, p', -rem(p, p'), ...`` (zero entries dropped).

    Examples
    --------
    >>> len(sturm_sequence([Fraction(-1), Fraction(0), Fraction(1)]))
    3
    """
    seq = [p, derivative(p)]
    while seq[-1]:
        r = poly_divmod(seq[-2], seq[-1])[1]
        if not r:
            break
        seq.append(poly_scale(r, -1))
    return [s for s in seq if s]


def sign_variations(seq: list[Poly], x: Fraction | float) -> int:
    """Sign changes of a Sturm sequence at ``x`` (zeros skipped).

    Examples
    --------
    >>> sign_variations(sturm_sequence([Fraction(-1), Fraction(0), Fraction(1)]), 0)
    1
    """
    signs = [s for s in (sign_at(p, x) for p in seq) if s != 0]
    return sum(1 for a, b in itertools.pairwise(signs) if a != b)


def count_roots(p: Poly, lo: Fraction | float, hi: Fraction | float) -> int:
    """Distinct real roots of p in (lo, hi); lo and hi (possibly ±inf) must not be roots.

    Examples
    --------
    >>> count_roots([Fraction(-1), Fraction(0), Fraction(1)], 0, math.inf)  # s^2 - 1
    1
    """
    if len(p) <= 1:
        return 0
    seq = sturm_sequence(p)
    return sign_variations(seq, lo) - sign_variations(seq, hi)


def root_bound(p: Poly) -> Fraction:
    """Cauchy bound (plus one): every root has ``|r| < 2 + max |c_i / c_n|``.

    Examples
    --------
    >>> root_bound([Fraction(-4), Fraction(0), Fraction(1)])
    Fraction(6, 1)
    """
    lead = abs(p[-1])
    return 2 + max((abs(c) / lead for c in p[:-1]), default=Fraction(0))


def _nonroot_near(p: Poly, x: Fraction, lo: Fraction, hi: Fraction) -> Fraction:
    """A point of (lo, hi) close to x where p does not vanish."""
    if evaluate(p, x) != 0:
        return x
    step = (hi - lo) / 7
    for k in range(1, 64):
        for cand in (x + step / k, x - step / k):
            if lo < cand < hi and evaluate(p, cand) != 0:
                return cand
    raise RuntimeError("no non-root found")  # pragma: no cover - p has finitely many roots


def isolate_roots(p: Poly, lo: Fraction, hi: Fraction) -> list[tuple[Fraction, Fraction]]:
    """Disjoint intervals ``(a, b)``, each holding exactly one root of square-free p.

    ``lo`` and ``hi`` must not be roots; the intervals' ends are not roots either.

    Examples
    --------
    >>> isolate_roots([Fraction(-1), Fraction(0), Fraction(1)], Fraction(-3), Fraction(3))
    [(Fraction(-3, 1), Fraction(0, 1)), (Fraction(0, 1), Fraction(3, 1))]
    """
    seq = sturm_sequence(p)
    out: list[tuple[Fraction, Fraction]] = []
    stack = [(lo, hi, sign_variations(seq, lo) - sign_variations(seq, hi))]
    while stack:
        a, b, n = stack.pop()
        if n == 0:
            continue
        if n == 1:
            out.append((a, b))
            continue
        m = _nonroot_near(p, (a + b) / 2, a, b)
        vm = sign_variations(seq, m)
        stack.append((a, m, sign_variations(seq, a) - vm))
        stack.append((m, b, vm - sign_variations(seq, b)))
    return sorted(out)


def refine_root(
    p: Poly, a: Fraction, b: Fraction, rel: float = 2.0**-70
) -> tuple[Fraction, Fraction]:
    """Shrink an isolating interval of a simple root of p (sign change) by bisection.

    Examples
    --------
    >>> a, b = refine_root([Fraction(-2), Fraction(0), Fraction(1)], Fraction(1), Fraction(2))
    >>> float(a) == float(b) == 2 ** 0.5
    True
    """
    sa = sign_at(p, a)
    while b - a > rel * max(abs(a), abs(b), Fraction(1, 10**12)):
        m = (a + b) / 2
        sm = sign_at(p, m)
        if sm == 0:
            return m, m
        if sm == sa:
            a = m
        else:
            b = m
    return a, b


def positive_roots(p: Poly) -> list[tuple[Fraction, Fraction]]:
    """Isolating intervals of the distinct roots of p in (0, inf), refined to ~1e-21.

    Examples
    --------
    >>> [float(midpoint(iv)) for iv in positive_roots([Fraction(-4), Fraction(0), Fraction(1)])]
    [2.0]
    """
    sf = square_free(p)
    while sf and sf[0] == 0:  # a root at 0 does not count
        sf = sf[1:]
    if len(sf) <= 1:
        return []
    bound = root_bound(sf)
    return [refine_root(sf, a, b) for a, b in isolate_roots(sf, Fraction(0), bound)]


def midpoint(iv: tuple[Fraction, Fraction]) -> Fraction:
    """Midpoint of an interval ``(a, b)``.

    Examples
    --------
    >>> midpoint((Fraction(1), Fraction(2)))
    Fraction(3, 2)
    """
    return (iv[0] + iv[1]) / 2


def routh_first_column(p: Poly) -> tuple[list[Fraction], str]:
    """First column of the exact Routh array of p (degree n >= 0).

    ``event`` is ``""`` when the array completes (n + 1 entries), ``"zero pivot"`` or
    ``"row of zeros"`` when it breaks down (either way p is not Hurwitz).

    Examples
    --------
    >>> routh_first_column([Fraction(1), Fraction(2), Fraction(1)])  # s^2 + 2 s + 1
    ([Fraction(1, 1), Fraction(2, 1), Fraction(1, 1)], '')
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


def routh_hurwitz(p: Poly) -> bool:
    """Exact: every root of p (degree >= 0, nonzero) has Re s < 0.

    Examples
    --------
    >>> routh_hurwitz(from_high([1, 2, 1])), routh_hurwitz(from_high([1, 0, 1]))
    (True, False)
    """
    if not p:
        return False
    if len(p) == 1:
        return True
    col, event = routh_first_column(p)
    if event or len(col) != len(p):
        return False
    return all(c > 0 for c in col) or all(c < 0 for c in col)
