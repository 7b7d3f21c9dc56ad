"""The value grammar of ``--set KEY=VALUES``: one swept key and its values (:class:`Axis`).

``start:stop:count`` is ``count`` evenly spaced values from ``start`` to ``stop`` inclusive
(like ``numpy.linspace``, rounded to 12 significant digits); ``a,b,c`` is a list (each item a
TOML value: ``4``, ``0.5``, ``true``, ``"rk4"`` or a bare word, ``[[0, 0], [8, 8]]``). Keys whose
scenario value is an integer take integers only.

Examples
--------
>>> parse_values("followers.count", "4:16:4", 4)
(4, 8, 12, 16)
>>> parse_values("leader.goal", "[[1, 2]], [3, 4]")
([[1, 2]], [3, 4])
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.limits import MAX_SWEEP_RUNS
from leadfollow.sim.scenario import Scenario, with_overrides

__all__ = ["Axis", "parse_set", "parse_values"]


@dataclass(frozen=True)
class Axis:
    """One swept key and its values (in the order given)."""

    key: str
    values: tuple[Any, ...]


def _bad_set(spec: str, expected: str) -> ScenarioError:
    return ScenarioError("--set", spec, expected)


def _split_items(text: str) -> list[str]:
    """Split on commas outside brackets, braces and quotes."""
    items: list[str] = []
    cur: list[str] = []
    depth, quote = 0, ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    items.append("".join(cur).strip())
    return items


def _toml_item(item: str) -> Any:
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item  # a bare word: a string


def _round(v: float) -> float:
    return float(f"{v:.12g}")


def parse_values(key: str, text: str, current: Any = None) -> tuple[Any, ...]:
    """The values of ``--set key=text``.

    Parameters
    ----------
    key : str
        Dotted scenario key (only used in messages).
    text : str
        ``start:stop:count`` or a comma-separated list.
    current : object, optional
        The base scenario's value: an ``int`` makes the key integer-valued (floats with an
        integral value are accepted and converted, others rejected), a ``float`` turns integer
        items into floats.

    Returns
    -------
    tuple
        The values, in the given order (a range: ``count`` values from ``start`` to ``stop``).

    Raises
    ------
    ScenarioError
        Unparsable range or list, non-integers for an integer key, duplicate values.

    Examples
    --------
    >>> parse_values("control.k", "0.1:1.0:10")[:3]
    (0.1, 0.2, 0.3)
    >>> parse_values("sim.integrator", "rk4,euler")
    ('rk4', 'euler')
    """
    spec = f"{key}={text}"
    if not text.strip():
        raise _bad_set(spec, "a value, start:stop:count or a comma-separated list")
    is_range = ":" in text and not text.lstrip().startswith(("[", "{", '"', "'"))
    raw = _range_values(spec, text) if is_range else _list_values(spec, text)
    values = tuple(_coerce(spec, key, v, current) for v in raw)
    seen = set()
    for v in values:
        token = json.dumps(v, sort_keys=True)
        if token in seen:
            raise _bad_set(spec, f"distinct values ({v!r} is repeated)")
        seen.add(token)
    return values


def _range_values(spec: str, text: str) -> list[float]:
    """``start:stop:count`` -> ``count`` evenly spaced values, rounded to 12 digits."""
    parts = text.split(":")
    expected = "start:stop:count with finite numbers start, stop and an integer count >= 1"
    if len(parts) != 3:
        raise _bad_set(spec, expected)
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2])
    except ValueError:
        raise _bad_set(spec, expected) from None
    if not (math.isfinite(start) and math.isfinite(stop)) or count < 1:
        raise _bad_set(spec, expected)
    if count > MAX_SWEEP_RUNS:
        raise _bad_set(spec, f"a count of at most {MAX_SWEEP_RUNS} (MAX_SWEEP_RUNS)")
    return [_round(v) for v in np.linspace(start, stop, count)]


def _list_values(spec: str, text: str) -> list[Any]:
    """``a,b,c`` -> the TOML value of each item (a bare word is a string)."""
    raw = [_toml_item(item) for item in _split_items(text)]
    if any(isinstance(v, str) and v == "" for v in raw):
        raise _bad_set(spec, "a comma-separated list without empty items")
    return raw


def _coerce(spec: str, key: str, v: Any, current: Any) -> Any:
    """An integer key takes integral numbers (as ints); a float key turns ints into floats."""
    if isinstance(v, bool) or isinstance(current, bool):
        return v
    if isinstance(current, int) and isinstance(v, int | float):
        if not float(v).is_integer():
            raise _bad_set(spec, f"integers ({key} is an integer key; got {v!r})")
        return int(v)
    if isinstance(current, float) and isinstance(v, int):
        return float(v)
    return v


def parse_set(spec: str, base: Scenario) -> Axis:
    """Parse one ``key=values`` and check that the key exists.

    Raises
    ------
    ScenarioError
        No ``=``, an unknown key (the scenario's own message), an unparsable value, or a key
        that :func:`build_sweep` sets itself (``followers.seed``).
    """
    key, sep, text = spec.partition("=")
    key = key.strip()
    if not sep or not key:
        raise _bad_set(spec, "KEY=VALUES, e.g. control.k=0.1:1.0:10 or followers.count=4,8,16")
    if key == "followers.seed":
        raise _bad_set(spec, "a key other than followers.seed (use --seeds N: seed s sets it)")
    current: Any = base.to_dict()
    for part in key.split("."):
        current = current.get(part) if isinstance(current, dict) else None
    values = parse_values(key, text, current)
    with_overrides(base, {key: values[0]})  # unknown key: the scenario's one-line message
    return Axis(key, values)
