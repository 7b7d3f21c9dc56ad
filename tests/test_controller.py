"""Tests for leadfollow.consensus.controller: validation, normalisation, realisations."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from leadfollow.consensus.controller import Controller, format_polynomial, normalise_coefficients
from leadfollow.consensus.errors import ConsensusInputError


def test_normalisation_strips_leading_numerator_zeros() -> None:
    c = Controller([0, 0, 0.1, 1], [1, 0.2, 1])
    assert c.num == (0.1, 1.0)
    assert c.den == (1.0, 0.2, 1.0)
    assert all(isinstance(v, float) for v in c.num + c.den)
    assert Controller.from_coefficients(np.array([0.1, 1]), (1, 0.2, 1)) == c


def test_scalar_numerator_and_constant_controller() -> None:
    c = Controller(2, [1])
    assert c.num == (2.0,) and c.order == 0 and c.relative_degree == 0
    assert c.A.shape == (0, 0) and c.B.shape == (0, 1) and c.C.shape == (1, 0)
    assert c.D.tolist() == [[2.0]]
    assert str(c) == "C(s) = 2"


def test_properties() -> None:
    c = Controller([0.1, 1], [1, 0.2, 1])
    assert c.order == 2
    assert c.relative_degree == 1
    assert c.dc_gain == 1.0
    assert Controller([1, 2], [1, 1, 0]).dc_gain == math.inf  # pole at 0, C(0+) = +inf
    assert Controller([-1, -2], [1, 1, 0]).dc_gain == -math.inf
    assert Controller([1, 0], [1, 1, 0]).dc_gain == 1.0  # common factor s cancels in the limit
    assert Controller([3], [2, 4]).dc_gain == 0.75


def test_str() -> None:
    assert str(Controller([0.1, 1], [1, 0.2, 1])) == "C(s) = (0.1 s + 1) / (s^2 + 0.2 s + 1)"
    assert str(Controller([4], [1, 2, 4])) == "C(s) = 4 / (s^2 + 2 s + 4)"
    assert str(Controller([-2, -1], [1, 1])) == "C(s) = (-2 s - 1) / (s + 1)"
    assert format_polynomial([2, 0, -1, 0]) == "2 s^3 - s"


def test_tf_property_and_round_trip() -> None:
    c = Controller([2, 1, 1], [1, 3, 3, 1])
    assert isinstance(c.tf, control.TransferFunction)
    np.testing.assert_allclose(np.ravel(c.tf.num[0][0]), c.num)
    np.testing.assert_allclose(np.ravel(c.tf.den[0][0]), c.den)
    assert Controller.from_tf(c.tf) == c


def test_frozen_and_hashable() -> None:
    c = Controller([1], [1, 1])
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.num = (2.0,)  # type: ignore[misc]
    assert hash(c) == hash(Controller([1.0], [1.0, 1.0]))
    with pytest.raises(ValueError):
        c.A[0, 0] = 1.0  # read-only arrays


coeff = st.floats(min_value=-5, max_value=5, allow_nan=False).map(lambda v: round(v, 3))


@settings(max_examples=40, deadline=None)
@given(
    num=st.lists(coeff, min_size=1, max_size=4),
    den_tail=st.lists(coeff, min_size=0, max_size=4),
    lead=st.floats(min_value=0.2, max_value=3),
    s=st.complex_numbers(max_magnitude=3, allow_nan=False, allow_infinity=False),
)
def test_state_space_realises_the_transfer_function(
    num: list[float], den_tail: list[float], lead: float, s: complex
) -> None:
    """C (sI - A)^-1 B + D == n(s)/d(s) and the loop realisation gives C(s)/s."""
    den = [lead, *den_tail]
    assume(any(v != 0 for v in num) and len(num) <= len(den))
    c = Controller(num, den)
    s = s + 0.37 + 0.11j  # keep away from exact poles at the origin of the sample
    d_val = np.polyval(c.den, s)
    assume(abs(d_val) >= 1e-3 and abs(s) >= 1e-3)
    expected = np.polyval(c.num, s) / d_val
    ss_val = (c.C @ np.linalg.solve(s * np.eye(c.order) - c.A, c.B) + c.D)[0, 0]
    assert c.A.shape == (c.order, c.order) and c.B.shape == (c.order, 1)
    assert c.C.shape == (1, c.order) and c.D.shape == (1, 1)
    assert abs(ss_val - expected) <= 1e-7 * max(1.0, abs(expected))
    assert abs(c.evaluate(s) - expected) <= 1e-9 * max(1.0, abs(expected))
    ag, bg, cg = c.loop_state_space()
    g_val = (cg @ np.linalg.solve(s * np.eye(c.order + 1) - ag, bg))[0, 0]
    assert abs(g_val - expected / s) <= 1e-7 * max(1.0, abs(expected / s))


def test_evaluate_array() -> None:
    c = Controller([1], [1, 1])
    out = c.evaluate(np.array([0, 1j]))
    np.testing.assert_allclose(out, [1.0, 1 / (1 + 1j)])


BAD = [
    (("abc", [1, 1]), ConsensusInputError, "controller.num: got 'abc'; expected a non-empty"),
    (([1, "x"], [1, 1]), ConsensusInputError, "controller.num: got [1, 'x']"),
    (([], [1, 1]), ConsensusInputError, "controller.num: got []; expected a non-empty"),
    (([1], []), ConsensusInputError, "controller.den: got []"),
    (([None], [1]), ConsensusInputError, "controller.num: got [None]"),
    (([True], [1]), ConsensusInputError, "controller.num: got [True]"),
    (([1j], [1]), ConsensusInputError, "controller.num: got [1j]"),
    (([float("nan")], [1, 1]), ConsensusInputError, "controller.num: got [nan]"),
    (([1], [1, float("inf")]), ConsensusInputError, "controller.den: got [1, inf]"),
    ((1, {"a": 1}), ConsensusInputError, "controller.den: got {'a': 1}"),
    ((np.ones((2, 2)), [1]), ConsensusInputError, "controller.num: got [[1.0, 1.0]"),
    (
        ([1], [0, 1, 1]),
        ConsensusInputError,
        "controller.den: got (0.0, 1.0, 1.0); expected a nonzero leading (highest power) "
        "coefficient",
    ),
    (
        ([1, 0, 0], [1, 1]),
        ConsensusInputError,
        "controller.num: got (1.0, 0.0, 0.0); expected a proper transfer function: "
        "deg num (2) <= deg den (1)",
    ),
    (([0, 0], [1, 1]), ConsensusInputError, "at least one nonzero coefficient"),
]


@pytest.mark.parametrize(("args", "error", "message"), BAD)
def test_bad_input(args: tuple[object, object], error: type[Exception], message: str) -> None:
    with pytest.raises(error) as info:
        Controller.from_coefficients(*args)  # type: ignore[arg-type]
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)
    assert info.value.field in ("controller.num", "controller.den")


def test_normalise_coefficients_allows_improper() -> None:
    assert normalise_coefficients([1, 0, 0], [1, 1]) == ((1.0, 0.0, 0.0), (1.0, 1.0))


def test_from_tf_rejects_mimo_and_discrete() -> None:
    with pytest.raises(ConsensusInputError, match="SISO"):
        Controller.from_tf(control.tf([[[1], [1]]], [[[1, 1], [1, 2]]]))
    with pytest.raises(ConsensusInputError, match="continuous-time"):
        Controller.from_tf(control.tf([1], [1, 0.5], 0.1))
