"""A benchmark's inputs: the defaults, the seed rule and the parsing of planners and budgets.

Seeds
    Run ``r`` (0-based) of planner ``p`` uses ``seed + 1000 * k + r``, ``k`` the position of
    ``p`` in :func:`leadfollow.planner.registry.planner_names` (stable whatever the order of
    ``planners``); the same seeds are used for every iteration budget, so a sweep compares
    budgets on common random numbers (RRT*'s first 1000 iterations at n = 5000 are the run at
    n = 1000).

Examples
--------
>>> bench_seed(1, "rrtstar", 2)
6003
>>> parse_budgets("1000,2000")
(1000, 2000)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.registry import planner_info, planner_names
from leadfollow.sim.errors import ScenarioError

__all__ = [
    "DEFAULT_ITERATION_PLANNERS",
    "DEFAULT_TIME_LIMIT",
    "DEFAULT_TIME_PLANNERS",
    "PAPER_ITERATIONS",
    "SEED_STRIDE",
    "bench_seed",
    "parse_budgets",
    "parse_planners",
]

#: Planners of a time-budget benchmark when none are given.
DEFAULT_TIME_PLANNERS: tuple[str, ...] = ("rrtstar", "informed_rrtstar", "bitstar")
#: Planners of an iteration-budget benchmark when none are given (the paper's).
DEFAULT_ITERATION_PLANNERS: tuple[str, ...] = ("rrtstar",)
#: The paper's iteration budgets (Fig. 1).
PAPER_ITERATIONS: tuple[int, ...] = (1000, 2000, 3000, 5000)
#: Seconds per run when neither a time limit nor iteration budgets are given.
DEFAULT_TIME_LIMIT = 1.0
#: Seed stride between planners (see the module docstring).
SEED_STRIDE = 1000


def bench_seed(base: int, planner: str, run: int) -> int:
    """Seed of run ``run`` of ``planner``: ``base + 1000 * k + run``, ``k`` the planner's
    position in :func:`leadfollow.planner.registry.planner_names`.

    Examples
    --------
    >>> bench_seed(1, "bitstar", 0), bench_seed(1, "fmt", 0)
    (1, 1001)
    """
    return int(base) + SEED_STRIDE * planner_names().index(planner_info(planner).name) + int(run)


def parse_planners(text: str | Sequence[str]) -> tuple[str, ...]:
    """Planner names from ``"a,b"`` or a sequence; each must be in the registry, no repeats.

    Raises
    ------
    PlannerInputError
        An unknown name (the message lists the known ones), an empty list or a repeat.

    Examples
    --------
    >>> parse_planners("rrtstar, bitstar")
    ('rrtstar', 'bitstar')
    """
    items = text.split(",") if isinstance(text, str) else list(text)
    names = tuple(str(s).strip() for s in items if str(s).strip())
    if not names:
        raise PlannerInputError("planners", text, "one or more of " + ", ".join(planner_names()))
    for name in names:
        planner_info(name)
    if len(set(names)) != len(names):
        raise PlannerInputError("planners", ",".join(names), "each planner at most once")
    return names


def parse_budgets(text: str | Iterable[int]) -> tuple[int, ...]:
    """Iteration budgets from ``"1000,2000"`` or integers: positive, distinct, sorted.

    Raises
    ------
    ScenarioError
        Anything else (field ``iterations``).

    Examples
    --------
    >>> parse_budgets([3000, 1000])
    (1000, 3000)
    """
    raw = text.split(",") if isinstance(text, str) else list(text)
    expected = "comma-separated distinct positive integers, e.g. 1000,2000,3000,5000"
    try:
        values = [int(str(v).strip()) for v in raw]
    except ValueError:
        raise ScenarioError("iterations", text, expected) from None
    if not values or any(v <= 0 for v in values) or len(set(values)) != len(values):
        raise ScenarioError("iterations", text, expected)
    return tuple(sorted(values))
