"""Tests for leadfollow.consensus.sni: exact Routh-Hurwitz and the exact SNI test."""

from __future__ import annotations

import math
from fractions import Fraction

import control
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from leadfollow.consensus import polynomials as P
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.sni import hurwitz_test, is_hurwitz, sni_test

SNI = [
    ([1], [1, 1]),
    ([1], [1, 2, 1]),
    ([4], [1, 2, 4]),
    ([0.1, 1], [1, 0.2, 1]),
    ([1], [0.01, 0.2, 1]),
    ([1, 2], [1, 4, 3]),  # (s + 2)/((s + 1)(s + 3))
    ([1, 2, 1], [1, 2.2, 0.41, 0.02]),  # (s + 1)^2/((s + 0.1)^2 (s + 2))
    ([1, 1.2, 5], [1, 1.2, 4.2, 4]),  # 1/(s + 1) + 1/(s^2 + 0.2 s + 4)
]


@pytest.mark.parametrize(("num", "den"), SNI)
def test_sni_verdicts(num: list[float], den: list[float]) -> None:
    r = sni_test(num, den)
    assert r.is_sni, r.reason
    assert r.proper and r.hurwitz and not r.marginal and r.imag_negative
    assert r.strictly_negative_imaginary
    assert r.touch_frequencies == () and r.positive_imag_frequency is None
    assert r.dc_gain > 0
    assert r.reason.startswith("SNI:")
    # consistent with a dense sample (which alone could not prove it)
    c = Controller(num, den)
    w = np.logspace(-3, 3, 2001)
    assert np.all(np.imag(c.evaluate(1j * w)) < 0)


NOT_SNI = [
    # (num, den, reason fragment, fields that must hold)
    ([2, 1, 1], [1, 3, 3, 1], "Im C(jw) touches zero at w = 1 ", {"hurwitz": True}),
    ([1, 0, 1], [1, 2, 3, 2, 1], "touches zero at w = 1 ", {"hurwitz": True}),  # zero at ±j
    ([1], [1, -1, 2], "unstable pole (Re s > 0) at s = 0.5 ± 1.32288j", {"hurwitz": False}),
    ([1], [1, 1, 1, 1, 1], "unstable pole", {"hurwitz": False}),  # Routh zero pivot
    ([1], [1, 0, 0, 0, 4], "unstable pole (Re s > 0) at s = 1 ± 1j", {"hurwitz": False}),
    ([1], [1, -1, 1, -1], "unstable pole (Re s > 0) at s = 1", {"hurwitz": False}),
    ([-2, -1], [1, 1], "C(0) = -1 <= 0", {"strictly_negative_imaginary": True}),
    ([1, 0, 0], [1, 1], "improper: deg n = 2 > deg d = 1", {"proper": False}),
    ([1, 1], [0.1, 1], "Im C(jw) > 0 at w = 1", {"positive_imag_frequency": 1.0}),
    ([1], [1, 1, 1, 1], "marginal pole on the imaginary axis at s = ±1j", {"marginal": True}),
    ([1, 1], [1, 0], "marginal pole on the imaginary axis at s = 0", {"marginal": True}),
    ([1], [1, 0, 2, 0, 1], "marginal pole on the imaginary axis at s = ±1j", {"marginal": True}),
    ([1], [1], "Im C(jw) = 0 for every w", {"imag_negative": False}),
    ([1, 0], [1, 2, 1], "C(0) = 0 <= 0", {"hurwitz": True}),
]


@pytest.mark.parametrize(("num", "den", "fragment", "fields"), NOT_SNI)
def test_not_sni_verdicts(
    num: list[float], den: list[float], fragment: str, fields: dict[str, object]
) -> None:
    r = sni_test(num, den)
    assert not r.is_sni
    assert fragment in r.reason, r.reason
    for name, value in fields.items():
        assert getattr(r, name) == value, (name, r)


def test_touching_case_exact_q() -> None:
    """(2s^2 + s + 1)/(s + 1)^3: q(x) = -2 (x - 1)^2, NI but not SNI; a sweep misses it."""
    r = sni_test([2, 1, 1], [1, 3, 3, 1])
    assert r.q == (-2.0, 4.0, -2.0)
    assert r.touch_frequencies == (1.0,)
    assert not r.imag_negative and not r.strictly_negative_imaginary
    c = Controller([2, 1, 1], [1, 3, 3, 1])
    w = np.logspace(-3, 3, 2000)  # does not contain w = 1 exactly
    assert np.all(np.imag(c.evaluate(1j * w)) < 0)  # the sweep would say "SNI"
    assert abs(np.imag(c.evaluate(1j))) < 1e-15


def test_touch_scales_with_time() -> None:
    """C(s/2) for the touching case (dyadic coefficients, exact in floats): touch at w = 2."""
    r = sni_test([0.5, 0.5, 1], [0.125, 0.75, 1.5, 1])
    assert not r.is_sni and r.hurwitz
    assert r.touch_frequencies == (2.0,)
    assert "touches zero at w = 2 " in r.reason


def test_sign_change_is_not_a_touch() -> None:
    """(s^2 + 2)/(s + 1)^3: q(x) = (2 - x)(x - 3) > 0 on (2, 3): Im C > 0 there."""
    r = sni_test([1, 0, 2], [1, 3, 3, 1])
    assert not r.is_sni
    assert r.touch_frequencies == pytest.approx((np.sqrt(2), np.sqrt(3)), rel=1e-14)
    w = r.positive_imag_frequency
    assert w is not None and np.sqrt(2) < w < np.sqrt(3)
    assert f"Im C(jw) > 0 at w = {w:.6g}" in r.reason


def test_positive_imag_witness_is_genuine() -> None:
    # Im C changes sign: lead-lag with a positive-phase band
    num, den = [1, 1], [1, 2, 4]  # (s+1)/(s^2+2s+4): q(x) = 2 - x, Im > 0 for w < sqrt 2
    r = sni_test(num, den)
    assert not r.is_sni
    w = r.positive_imag_frequency
    assert w is not None and np.imag(Controller(num, den).evaluate(1j * w)) > 0
    assert r.touch_frequencies == pytest.approx((np.sqrt(2),))


def test_accepts_controller_and_tf() -> None:
    c = Controller([1], [1, 2, 1])
    assert sni_test(c) == sni_test([1], [1, 2, 1]) == sni_test(control.tf([1], [1, 2, 1]))
    with pytest.raises(ConsensusInputError):
        sni_test(c, [1, 1])


ROUTH = [
    ([1, 2, 1], (True, False)),
    ([1, 0, 1], (False, True)),
    ([1, 1, 0], (False, True)),
    ([1, -1], (False, False)),
    ([1, 1, 1, 1, 1], (False, False)),  # zero pivot, 5th roots of unity: Re > 0 pair
    ([1, 1, 1, 1], (False, True)),  # (s + 1)(s^2 + 1): row of zeros, marginal
    ([1, -1, 1, -1], (False, False)),  # (s - 1)(s^2 + 1): axis and RHP
    ([1, 0, -1], (False, False)),  # (s - 1)(s + 1): row of zeros, unstable
    ([2, 3, 1, 5], (False, False)),
    ([1, 6, 11, 6], (True, False)),
    ([-1, -2, -1], (True, False)),  # overall sign does not matter
    ([3], (True, False)),
]


@pytest.mark.parametrize(("den", "expected"), ROUTH)
def test_routh_cases(den: list[float], expected: tuple[bool, bool]) -> None:
    h, marginal, _ = hurwitz_test(den)
    assert (h, marginal) == expected
    assert is_hurwitz(den) == expected[0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-6, 6), min_size=2, max_size=7).filter(lambda c: c[0] != 0))
def test_routh_agrees_with_numpy_roots(coeffs: list[int]) -> None:
    roots = np.roots(coeffs)
    re = roots.real
    assume(not np.any(np.abs(re) < 1e-6))  # too close to the axis for the float reference
    assert is_hurwitz(coeffs) == bool(np.all(re < 0))
    h, marginal, reason = hurwitz_test(coeffs)
    assert not marginal
    assert h or "unstable" in reason


@settings(max_examples=60, deadline=None)
@given(
    poles=st.lists(st.integers(1, 8), min_size=1, max_size=4),
    zeros=st.lists(st.integers(-8, 8), min_size=0, max_size=3),
    gain=st.sampled_from([-2, 1, 3]),
)
def test_sni_agrees_with_sampling(poles: list[int], zeros: list[int], gain: int) -> None:
    """If the exact test says SNI, a dense sample agrees; if a sample finds Im C > 0, not SNI."""
    assume(len(zeros) <= len(poles))
    num = list(gain * np.poly([z / 2 for z in zeros])) if zeros else [gain]
    den = list(np.poly([-p / 2 for p in poles]))
    c = Controller(num, den)
    r = sni_test(c)
    w = np.logspace(-3, 3, 3001)
    im = np.imag(c.evaluate(1j * w))
    if r.imag_negative:
        assert np.all(im < 1e-12)
    if np.any(im > 1e-9):
        assert not r.imag_negative and r.positive_imag_frequency is not None
        assert np.imag(c.evaluate(1j * r.positive_imag_frequency)) > 0
    assert r.hurwitz
    assert r.is_sni == (r.imag_negative and r.dc_gain > 0 and r.proper)


BAD = [
    (("x", [1, 1]), ConsensusInputError, "controller.num: got 'x'"),
    (([1, "a"], [1, 1]), ConsensusInputError, "controller.num: got [1, 'a']"),
    (([], [1]), ConsensusInputError, "controller.num: got []"),
    (([1], []), ConsensusInputError, "controller.den: got []"),
    (([1], [0, 1]), ConsensusInputError, "a nonzero leading (highest power) coefficient"),
    (([1], None), ConsensusInputError, "controller.den: got None"),
    (([float("nan")], [1]), ConsensusInputError, "controller.num: got [nan]"),
]


@pytest.mark.parametrize(
    ("den", "error", "message"),
    [
        ([0, 1, 1], ConsensusInputError, "den: got (0.0, 1.0, 1.0); expected a nonzero leading"),
        ([], ConsensusInputError, "den: got []"),
        (["a"], ConsensusInputError, "den: got ['a']"),
    ],
)
def test_bad_polynomial(den: list[object], error: type[Exception], message: str) -> None:
    for fn in (is_hurwitz, hurwitz_test):
        with pytest.raises(error) as info:
            fn(den)  # type: ignore[arg-type]
        assert message in str(info.value)


def test_marginal_with_several_axis_poles() -> None:
    # s (s^2 + 1)(s^2 + 4)(s + 1)
    den = list(np.polymul(np.polymul([1, 0], [1, 0, 1]), np.polymul([1, 0, 4], [1, 1])))
    h, marginal, reason = hurwitz_test(den)
    assert (h, marginal) == (False, True)
    assert reason == "marginal pole on the imaginary axis at s = 0, s = ±1j, s = ±2j"


@pytest.mark.parametrize(("args", "error", "message"), BAD)
def test_bad_input(args: tuple[object, object], error: type[Exception], message: str) -> None:
    with pytest.raises(error) as info:
        sni_test(*args)  # type: ignore[arg-type]
    assert message in str(info.value)


# -- the exact polynomial toolkit (leadfollow.consensus.polynomials) ------------------------
poly_st = st.lists(st.integers(-6, 6), min_size=1, max_size=6).map(
    lambda cs: P.trim([Fraction(c) for c in cs])
)


@settings(max_examples=80, deadline=None)
@given(p=poly_st, q=poly_st.filter(bool), x=st.fractions(-5, 5, max_denominator=7))
def test_polynomial_arithmetic_is_exact(p, q, x):
    quo, rem = P.poly_divmod(p, q)
    assert P.poly_add(P.poly_mul(q, quo), rem) == p  # p = q quo + rem exactly
    assert len(rem) < len(q)
    assert P.evaluate(P.poly_mul(p, q), x) == P.evaluate(p, x) * P.evaluate(q, x)
    assert P.evaluate(P.poly_sub(p, q), x) == P.evaluate(p, x) - P.evaluate(q, x)
    g = P.poly_gcd(p, q)
    assert g[-1] == 1  # monic
    assert not P.poly_divmod(p, g)[1] and not P.poly_divmod(q, g)[1]  # divides both
    assert P.to_high_float(P.from_high(P.to_high_float(p))) == P.to_high_float(p)
    assert P.evaluate(P.negate_argument(p), x) == P.evaluate(p, -x)


@settings(max_examples=80, deadline=None)
@given(roots=st.lists(st.integers(-4, 4), min_size=1, max_size=5), lead=st.sampled_from([1, -2]))
def test_sturm_counts_and_isolates_the_distinct_real_roots(roots, lead):
    p = [Fraction(lead)]
    for r in roots:
        p = P.poly_mul(p, [Fraction(-r), Fraction(1)])  # (s - r)
    distinct = sorted(set(roots))
    lo, hi = Fraction(-9, 2), Fraction(9, 2)
    assert P.count_roots(p, lo, hi) == len(distinct)
    assert P.count_roots(p, Fraction(1, 2), math.inf) == sum(r > 0 for r in distinct)
    sf = P.square_free(p)
    assert len(sf) - 1 == len(distinct)
    ivs = P.isolate_roots(sf, lo, hi)
    assert [a < r < b for (a, b), r in zip(ivs, distinct, strict=True)] == [True] * len(distinct)
    pos = [float(P.midpoint(iv)) for iv in P.positive_roots(p)]
    np.testing.assert_allclose(pos, [r for r in distinct if r > 0], rtol=1e-15)


@settings(max_examples=80, deadline=None)
@given(cs=st.lists(st.integers(-5, 5), min_size=2, max_size=6).filter(lambda c: c[0] != 0))
def test_routh_hurwitz_agrees_with_numpy_roots(cs):
    roots = np.roots(cs)
    margin = np.max(roots.real)
    assume(abs(margin) >= 1e-6)  # on or near the axis: float roots cannot decide
    assert P.routh_hurwitz(P.from_high(cs)) == (margin < 0)
