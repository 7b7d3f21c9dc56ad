"""Value checks of the scenario loader: one function per kind of value, each naming the field.

Every check returns the converted value or raises :class:`leadfollow.sim.errors.ScenarioError`
with the field's full dotted name, the value as it was written (TOML lists as lists) and what
was expected. Integers beyond the float range are refused like non-finite numbers, and echoed
by their size (an integer of 5 000 digits cannot even be printed by Python's default limit).

Examples
--------
>>> number("control.k", 1.5, lo=0.0, lo_open=True)
1.5
>>> number("control.k", 10**400, lo=0.0, lo_open=True)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
leadfollow.sim.errors.ScenarioError: control.k: got '<an integer of 401 digits>'; expected a ...
>>> vector("leader.start", [1, 2], 2)
(1.0, 2.0)
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any, NoReturn

import numpy as np
from leadfollow.planner.geometry import Workspace
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.limits import MAX_COEFFICIENT, MAX_CONTROLLER_ORDER, MAX_GAIN, MAX_LENGTH
from leadfollow.sim.scenario.schema import REQUIRED, SCHEMA

__all__ = [
    "as_float",
    "boolean",
    "box",
    "check_keys",
    "choice",
    "coefficients",
    "echo",
    "fail",
    "gain",
    "integer",
    "length",
    "number",
    "point_check",
    "table",
    "vector",
]


#: Lists longer than this are echoed by their length.
_MAX_ECHO_ITEMS = 20


def echo(value: object) -> object:
    """``value`` as it can be shown in a message: tuples as lists, huge integers and long
    lists by size.

    Examples
    --------
    >>> echo((0.0, (1, 2)))
    [0.0, [1, 2]]
    >>> echo(-(10**5000))
    '<an integer of 5001 digits>'
    >>> echo([0.0] * 100)
    '<a list of 100 items>'
    """
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value.bit_length() > 1000:
        digits = int(value.bit_length() * math.log10(2)) + 1
        return f"<an integer of {digits} digits>"
    if isinstance(value, list | tuple):
        if len(value) > _MAX_ECHO_ITEMS:
            return f"<a list of {len(value)} items>"
        return [echo(v) for v in value]
    if isinstance(value, Mapping):
        return {k: echo(v) for k, v in value.items()}
    return value


def fail(field: str, value: object, expected: str) -> NoReturn:
    """Raise the one-line :class:`~leadfollow.sim.errors.ScenarioError` for ``field``."""
    raise ScenarioError(field, echo(value), expected)


def as_float(value: object) -> float | None:
    """A TOML number as a float (None: not a number, or an integer beyond the float range).

    Examples
    --------
    >>> as_float(3), as_float(True), as_float(10**400), as_float("1")
    (3.0, None, None, None)
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:
        return None


def _range_text(lo: float | None, lo_open: bool, hi: float | None, hi_open: bool) -> str:
    if lo is None and hi is None:
        return ""
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    lo_txt = "-inf" if lo is None else f"{lo:g}"
    hi_txt = "inf" if hi is None else f"{hi:g}"
    return f" in {left}{lo_txt}, {hi_txt}{right}"


def number(
    field: str,
    value: object,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    hi_open: bool = False,
) -> float:
    """A finite number in the given range (``lo_open``/``hi_open``: that end excluded)."""
    expected = "a finite number" + _range_text(lo, lo_open, hi, hi_open)
    v = as_float(value)
    if v is None or not math.isfinite(v):
        fail(field, value, expected)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        fail(field, value, expected)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        fail(field, value, expected)
    return v


def length(field: str, value: object, *, positive: bool = True) -> float:
    """A distance in ``[1 / MAX_LENGTH, MAX_LENGTH]`` (``positive=False``: in
    ``[0, MAX_LENGTH]``); a subnormal range or gain would overflow the step-size estimates."""
    return number(field, value, lo=1 / MAX_LENGTH if positive else 0.0, hi=MAX_LENGTH)


def gain(field: str, value: object, *, zero: bool = False) -> float:
    """A gain in ``[1 / MAX_GAIN, MAX_GAIN]``, or 0 when ``zero`` (that term switched off).

    Examples
    --------
    >>> gain("control.mu_b", 0, zero=True)
    0.0
    >>> gain("control.mu_b", 5e-324, zero=True)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: control.mu_b: got 5e-324; expected 0 or a finite number ...
    """
    v = as_float(value)
    if zero and v == 0:
        return 0.0
    try:
        return number(field, value, lo=1 / MAX_GAIN, hi=MAX_GAIN)
    except ScenarioError as exc:
        if not zero:
            raise
        fail(field, value, "0 or " + exc.expected)


def integer(field: str, value: object, *, lo: int, hi: int | None = None, cap: str = "") -> int:
    """An integer (not a bool) in ``[lo, hi]``; ``cap`` names the documented cap."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        fail(field, value, f"an integer >= {lo}")
    if hi is not None and value > hi:
        fail(
            field,
            value,
            f"an integer in [{lo}, {hi}]" + (f" (the documented cap {cap})" if cap else ""),
        )
    return int(value)


def choice(field: str, value: object, options: tuple[str, ...]) -> str:
    """One of ``options``."""
    if not isinstance(value, str) or value not in options:
        fail(field, value, "one of " + ", ".join(repr(o) for o in options))
    return value


def boolean(field: str, value: object) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        fail(field, value, "true or false")
    return value


def vector(field: str, value: object, dim: int | None) -> tuple[float, ...]:
    """A point: ``dim`` (or 2 or 3) finite numbers, each at most :data:`MAX_LENGTH` in size."""
    n = f"{dim}" if dim else "2 or 3"
    what = f"a list of {n} finite numbers of magnitude at most {MAX_LENGTH:g}"
    if not isinstance(value, list | tuple) or len(value) not in ((dim,) if dim else (2, 3)):
        fail(field, value, what)
    raw = [as_float(v) for v in value]
    out = [v for v in raw if v is not None and abs(v) <= MAX_LENGTH]
    if len(out) != len(raw):
        fail(field, value, what)
    return tuple(out)


def box(field: str, value: object, dim: int | None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``[[lo...], [hi...]]`` with ``lo < hi`` in every coordinate."""
    expected = (
        f"[[lo...], [hi...]] with 2 or 3 finite numbers each (magnitude at most {MAX_LENGTH:g}), "
        "lo < hi"
    )
    if not isinstance(value, list | tuple) or len(value) != 2:
        fail(field, value, expected)
    try:
        lo = vector(field, value[0], dim)
        hi = vector(field, value[1], dim if dim else len(lo))
    except ScenarioError:
        fail(field, value, expected)
    if not all(h > low for low, h in zip(lo, hi, strict=True)):
        fail(field, value, "lower corner strictly below upper corner in every coordinate")
    return lo, hi


def coefficients(field: str, value: object) -> tuple[float, ...]:
    """Polynomial coefficients of C(s), highest power first, at most
    :data:`MAX_CONTROLLER_ORDER` + 1 of them, each 0 or of magnitude in
    ``[1 / MAX_COEFFICIENT, MAX_COEFFICIENT]``, not all zero."""
    most = MAX_CONTROLLER_ORDER + 1
    expected = (
        f"a non-empty list of at most {most} finite numbers (C(s) of order at most "
        f"{MAX_CONTROLLER_ORDER}), highest power first"
    )
    if not isinstance(value, list | tuple) or not 1 <= len(value) <= most:
        fail(field, value, expected)
    raw = [as_float(v) for v in value]
    out = [v for v in raw if v is not None and math.isfinite(v)]
    if len(out) != len(raw):
        fail(field, value, expected)
    small = 1 / MAX_COEFFICIENT
    if not all(v == 0 or small <= abs(v) <= MAX_COEFFICIENT for v in out):
        fail(field, value, f"coefficients 0 or of magnitude in [{small:g}, {MAX_COEFFICIENT:g}]")
    if not any(out):
        fail(field, value, "at least one nonzero coefficient")
    return tuple(out)


def table(name: str, value: object) -> Mapping[str, Any]:
    """A TOML table ``[name]``."""
    if not isinstance(value, Mapping):
        fail(name, value, f"a TOML table [{name}]")
    return value


def check_keys(section: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The keys of ``section`` with the defaults filled in; unknown or missing keys refused."""
    spec = SCHEMA[section]
    where = f"{section}." if section else ""
    for key in values:
        if key not in spec and not (section == "" and key in SCHEMA):
            known = ", ".join(sorted(spec))
            if section == "":
                sections = ", ".join(f"[{s}]" for s in SCHEMA if s)
                fail(key, values[key], f"a known key: a section ({sections}) or {known}")
            fail(f"{where}{key}", values[key], f"a known key of [{section}] ({known})")
    out: dict[str, Any] = {}
    for key, (dflt, _) in spec.items():
        if key in values:
            out[key] = values[key]
        elif dflt is REQUIRED:
            fail(f"{where}{key}", None, "a value (this key is required)")
        else:
            out[key] = copy.deepcopy(dflt)
    return out


def point_check(ws: Workspace, field: str, p: tuple[float, ...]) -> None:
    """``p`` inside the box and outside every obstacle."""
    if not ws.in_bounds(p)[0]:
        fail(field, list(p), f"a point inside the bounds {[list(ws.lower), list(ws.upper)]}")
    if ws.n_obstacles and ws.clearance(p)[0] <= 0:
        i = int(np.argmin(ws.surface_distance(p)[0]))
        fail(field, list(p), f"a point outside every obstacle (it is inside obstacle {i})")
