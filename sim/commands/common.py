"""Helpers shared by the subcommands: scenario argument, number parsing, JSON printing."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import Any

from leadfollow.sim.limits import MAX_ITERATIONS, MAX_TIME_LIMIT
from leadfollow.sim.scenario import Scenario, load_scenario

from leadfollow.jsonsafe import json_safe

__all__ = [
    "add_json_argument",
    "add_scenario_argument",
    "add_threads_argument",
    "iterations_int",
    "load_from_args",
    "nonneg_int",
    "positive_float",
    "positive_int",
    "positive_iterations",
    "print_json",
    "record_stride",
    "time_limit_float",
]


def add_scenario_argument(parser: argparse.ArgumentParser, nargs: str | None = None) -> None:
    """The positional SCENARIO: a built-in name (``leadfollow scenario list``) or a TOML file."""
    parser.add_argument(
        "scenario",
        metavar="SCENARIO",
        nargs=nargs,
        help="built-in scenario name (see `leadfollow scenario list`) or a TOML file",
    )


def add_threads_argument(parser: argparse.ArgumentParser, help: str) -> None:
    """``--threads N``: the threaded passes' thread count (numba's; the results do not depend
    on it)."""
    parser.add_argument("--threads", type=positive_int, metavar="N", help=help)


def load_from_args(args: argparse.Namespace) -> Scenario:
    """Load ``args.scenario`` (raises :class:`ScenarioError` with one line)."""
    return load_scenario(args.scenario)


def _typed(kind: str, cast: Callable[[str], Any], ok: Callable[[Any], bool]) -> Any:
    def parse(text: str) -> Any:
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"got {text!r}; expected {kind}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"got {text!r}; expected {kind}")
        return value

    parse.__name__ = kind
    return parse


positive_float = _typed("a positive number", float, lambda v: math.isfinite(v) and v > 0)
nonneg_float = _typed("a number >= 0", float, lambda v: math.isfinite(v) and v >= 0)
positive_int = _typed("a positive integer", int, lambda v: v > 0)
nonneg_int = _typed("an integer >= 0", int, lambda v: v >= 0)
#: ``--record-every``: a positive integer or ``auto``.
record_stride = _typed(
    "a positive integer or 'auto'",
    lambda t: t if t == "auto" else int(t),
    lambda v: v == "auto" or v > 0,
)
#: Planner iteration budgets: 0 (time limit only) up to the documented cap MAX_ITERATIONS.
iterations_int = _typed(
    f"an integer in [0, {MAX_ITERATIONS}] (MAX_ITERATIONS)", int, lambda v: 0 <= v <= MAX_ITERATIONS
)
#: Positive iteration budgets (``figure paths --iterations``).
positive_iterations = _typed(
    f"an integer in [1, {MAX_ITERATIONS}] (MAX_ITERATIONS)", int, lambda v: 0 < v <= MAX_ITERATIONS
)
#: Planner seconds: 0 (none) up to MAX_TIME_LIMIT.
time_limit_float = _typed(
    f"a number in [0, {MAX_TIME_LIMIT:g}] seconds (MAX_TIME_LIMIT)",
    float,
    lambda v: math.isfinite(v) and 0 <= v <= MAX_TIME_LIMIT,
)


def add_json_argument(parser: argparse.ArgumentParser, help: str = "print one JSON object") -> None:
    """``--json``: print the result as one JSON object (:func:`print_json`) instead of text."""
    parser.add_argument("--json", action="store_true", help=help)


def print_json(data: Any) -> None:
    """Print one JSON object on stdout (NaN/inf as null)."""
    json.dump(json_safe(data), sys.stdout, indent=2)
    sys.stdout.write("\n")
