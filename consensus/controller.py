"""The consensus filter C(s) = n(s)/d(s) as a validated, immutable transfer function.

Each follower runs ``u_i = -k C(s) v_i`` on its local disagreement
``v_i = sum_j a_ij (x_i - x_j) + a_i0 (x_i - x_0)`` (see :mod:`leadfollow.consensus.gain`). This
module only
holds C: its coefficients (highest power first), a ``control.TransferFunction``, a state-space
realisation ``(A, B, C, D)`` from ``control.tf2ss`` (controllable canonical form, order
``deg d``; common factors of n and d are *not* cancelled, so an unstable cancelled pole stays
visible to the SNI test) and the loop ``G(s) = C(s)/s`` that the follower's integrator
``x_i' = u_i`` closes around it.

Examples
--------
>>> c = Controller.from_coefficients([1], [1, 2, 1])
>>> print(c)
C(s) = 1 / (s^2 + 2 s + 1)
>>> c.order, c.relative_degree, c.dc_gain
(2, 2, 1.0)
>>> c.A.shape, c.B.shape, c.C.shape, c.D.shape
((2, 2), (2, 1), (1, 2), (1, 1))
>>> complex(c.evaluate(1j))
-0.5j
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import control
import numpy as np
from leadfollow.consensus.errors import ConsensusInputError
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Controller",
    "format_polynomial",
    "normalise_coefficients",
    "validate_coefficients",
]


def validate_coefficients(values: Any, field: str) -> tuple[float, ...]:
    """Check a coefficient sequence (highest power first) and return it as floats.

    Scalars are accepted as a one-element sequence. Leading zeros are *not* stripped here.

    Parameters
    ----------
    values : sequence of real numbers or a real number
    field : str
        Name used in the error, e.g. ``"controller.num"``.

    Returns
    -------
    tuple of float

    Raises
    ------
    ConsensusInputError
        Empty, non-numeric (strings, booleans, complex, None), NaN or infinite coefficients.

    Examples
    --------
    >>> validate_coefficients([1, 2.5], "controller.num")
    (1.0, 2.5)
    >>> validate_coefficients(3, "controller.num")
    (3.0,)
    """
    expected = "a non-empty sequence of finite real numbers (highest power first)"
    if isinstance(values, str | bytes):
        raise ConsensusInputError(field, values, expected)
    if isinstance(values, numbers.Real) and not isinstance(values, bool):
        seq: Sequence[Any] = [values]
    elif isinstance(values, np.ndarray):
        if values.ndim > 1:
            raise ConsensusInputError(field, values.tolist(), expected)
        seq = list(np.atleast_1d(values))
    else:
        try:
            seq = list(values)
        except TypeError:
            raise ConsensusInputError(field, values, expected) from None
    if not seq:
        raise ConsensusInputError(field, values, expected)
    out: list[float] = []
    for v in seq:
        if isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real):
            raise ConsensusInputError(field, values, expected)
        f = float(v)
        if not math.isfinite(f):
            raise ConsensusInputError(field, values, expected)
        out.append(f)
    return tuple(out)


def normalise_coefficients(num: Any, den: Any) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Validate ``(num, den)`` and strip the numerator's leading zeros; properness unchecked.

    Raises
    ------
    ConsensusInputError
        Bad coefficients (see :func:`validate_coefficients`), a zero leading denominator
        coefficient (field ``"controller.den"``) or an all-zero numerator
        (``"controller.num"``).

    Examples
    --------
    >>> normalise_coefficients([0, 0, 2], [1, 1])
    ((2.0,), (1.0, 1.0))
    """
    num_c = validate_coefficients(num, "controller.num")
    den_c = validate_coefficients(den, "controller.den")
    if den_c[0] == 0.0:
        raise ConsensusInputError(
            "controller.den", den_c, "a nonzero leading (highest power) coefficient"
        )
    first = next((i for i, c in enumerate(num_c) if c != 0.0), None)
    if first is None:
        raise ConsensusInputError("controller.num", num_c, "at least one nonzero coefficient")
    return num_c[first:], den_c


def _fmt(c: float) -> str:
    return f"{c:g}"


def format_polynomial(coeffs: Sequence[float], var: str = "s") -> str:
    """Readable polynomial from coefficients (highest power first).

    Examples
    --------
    >>> format_polynomial([1, -0.2, 0, 1])
    's^3 - 0.2 s^2 + 1'
    >>> format_polynomial([0.0])
    '0'
    """
    deg = len(coeffs) - 1
    terms: list[str] = []
    for i, c in enumerate(coeffs):
        if c == 0:
            continue
        p = deg - i
        mag = abs(c)
        power = "" if p == 0 else (var if p == 1 else f"{var}^{p}")
        if p == 0:
            body = _fmt(mag)
        elif mag == 1:
            body = power
        else:
            body = f"{_fmt(mag)} {power}"
        if not terms:
            terms.append(("-" if c < 0 else "") + body)
        else:
            terms.append(("- " if c < 0 else "+ ") + body)
    return " ".join(terms) if terms else "0"


@dataclass(frozen=True)
class Controller:
    """A proper SISO transfer function ``C(s) = n(s)/d(s)``.

    Parameters
    ----------
    num, den : sequence of float
        Coefficients, highest power first. Leading zeros of ``num`` are stripped; the leading
        coefficient of ``den`` must be nonzero and ``deg num <= deg den`` (proper).

    Raises
    ------
    ConsensusInputError
        With field ``"controller.num"`` or ``"controller.den"``.

    Examples
    --------
    >>> Controller([0, 0.1, 1], [1, 0.2, 1]).num
    (0.1, 1.0)
    >>> Controller([1, 0, 0], [1, 1])
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: controller.num: got (1.0, 0.0, 0.0); expected \
a proper transfer function: deg num (2) <= deg den (1)
    """

    num: tuple[float, ...]
    den: tuple[float, ...]

    def __post_init__(self) -> None:
        num, den = normalise_coefficients(self.num, self.den)
        if len(num) > len(den):
            raise ConsensusInputError(
                "controller.num",
                num,
                f"a proper transfer function: deg num ({len(num) - 1}) <= deg den ({len(den) - 1})",
            )
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    @classmethod
    def from_coefficients(cls, num: ArrayLike, den: ArrayLike) -> Controller:
        """Build from coefficient sequences (highest power first).

        Examples
        --------
        >>> Controller.from_coefficients([4], [1, 2, 4]).dc_gain
        1.0
        """
        return cls(num, den)  # type: ignore[arg-type]

    @classmethod
    def from_tf(cls, tf: control.TransferFunction) -> Controller:
        """Build from a SISO ``control.TransferFunction``.

        Examples
        --------
        >>> Controller.from_tf(control.tf([1], [1, 1])).den
        (1.0, 1.0)
        """
        if not isinstance(tf, control.TransferFunction) or tf.ninputs != 1 or tf.noutputs != 1:
            raise ConsensusInputError("controller", tf, "a SISO control.TransferFunction")
        if tf.isdtime(strict=True):
            raise ConsensusInputError("controller", tf, "a continuous-time transfer function")
        return cls(tuple(np.ravel(tf.num[0][0])), tuple(np.ravel(tf.den[0][0])))

    # -- derived quantities -------------------------------------------------------------
    @property
    def order(self) -> int:
        """Number of controller states, ``deg d``."""
        return len(self.den) - 1

    @property
    def relative_degree(self) -> int:
        """``deg d - deg n`` (0 for a biproper C)."""
        return len(self.den) - len(self.num)

    @property
    def dc_gain(self) -> float:
        """``C(0)``; ``±inf`` for a pole at 0 that the numerator does not cancel."""
        num, den = list(self.num), list(self.den)
        while num[-1] == 0.0 and den[-1] == 0.0:
            num.pop()
            den.pop()
        if den[-1] == 0.0:  # pole at 0: report the limit along s -> 0+
            lowest = next(c for c in reversed(den) if c != 0.0)
            return math.copysign(math.inf, num[-1] * lowest)
        return num[-1] / den[-1]

    @cached_property
    def tf(self) -> control.TransferFunction:
        """The transfer function as a ``control.TransferFunction``."""
        return control.tf(list(self.num), list(self.den), name="C")

    @cached_property
    def _ss(self) -> tuple[NDArray[np.float64], ...]:
        sys = control.tf2ss(self.tf)
        mats = []
        for m, shape in (
            (sys.A, (self.order, self.order)),
            (sys.B, (self.order, 1)),
            (sys.C, (1, self.order)),
            (sys.D, (1, 1)),
        ):
            arr = np.array(m, dtype=float).reshape(shape)
            arr.setflags(write=False)
            mats.append(arr)
        return tuple(mats)

    @property
    def A(self) -> NDArray[np.float64]:
        """State matrix, shape ``(order, order)`` (read-only)."""
        return self._ss[0]

    @property
    def B(self) -> NDArray[np.float64]:
        """Input matrix, shape ``(order, 1)`` (read-only)."""
        return self._ss[1]

    @property
    def C(self) -> NDArray[np.float64]:
        """Output matrix, shape ``(1, order)`` (read-only)."""
        return self._ss[2]

    @property
    def D(self) -> NDArray[np.float64]:
        """Feedthrough, shape ``(1, 1)`` (read-only)."""
        return self._ss[3]

    def loop_state_space(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Realise the per-agent loop ``G(s) = C(s)/s`` as ``(A_g, B_g, C_g)``.

        State ``z = (x, xi)``: the follower position ``x`` (integrator) and the controller
        state ``xi``; ``x' = C xi + D w``, ``xi' = A xi + B w``, output ``x``.

        Returns
        -------
        A_g : ndarray, shape (order + 1, order + 1)
        B_g : ndarray, shape (order + 1, 1)
        C_g : ndarray, shape (1, order + 1)

        Examples
        --------
        >>> Ag, Bg, Cg = Controller([1], [1, 1]).loop_state_space()
        >>> Ag.tolist(), Bg.ravel().tolist(), Cg.ravel().tolist()
        ([[0.0, 1.0], [0.0, -1.0]], [0.0, 1.0], [1.0, 0.0])
        """
        nc = self.order
        ag = np.zeros((nc + 1, nc + 1))
        ag[0, 1:] = self.C[0]
        ag[1:, 1:] = self.A
        bg = np.vstack([self.D, self.B])
        cg = np.zeros((1, nc + 1))
        cg[0, 0] = 1.0
        return ag, bg, cg

    def evaluate(self, s: complex | ArrayLike) -> complex | NDArray[np.complex128]:
        """``C(s)`` at a complex point or an array of points.

        Examples
        --------
        >>> complex(Controller([1], [1, 1]).evaluate(0))
        (1+0j)
        """
        s_arr = np.asarray(s, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            val = np.asarray(np.polyval(self.num, s_arr) / np.polyval(self.den, s_arr), complex)
        return complex(val) if val.ndim == 0 else val

    def __str__(self) -> str:
        num = format_polynomial(self.num)
        den = format_polynomial(self.den)
        if len(self.num) > 1:
            num = f"({num})"
        if len(self.den) > 1:
            den = f"({den})"
        return f"C(s) = {num} / {den}" if den != "1" else f"C(s) = {num}"
