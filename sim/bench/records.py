"""What a benchmark records: one :class:`RunRecord` per run, one :class:`SummaryRow` per planner
and budget, and the :class:`BenchmarkResult` of :func:`leadfollow.sim.bench.driver.run_benchmark`.

Examples
--------
>>> budget_label("rrtstar", 0.5, 0), budget_label("rrtstar", 0.0, 1000)
('0.5 s', '1000 iterations')
>>> group_records([], ["rrtstar"])
[]
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from leadfollow.planner.registry import planner_info

__all__ = ["BenchmarkResult", "RunRecord", "SummaryRow", "budget_label", "group_records"]


def budget_label(planner: str, time_limit: float, budget: int) -> str:
    """``"1 s"`` (time budget) or ``"1000 iterations"`` (the registry's budget kind)."""
    if budget:
        return f"{budget} {planner_info(planner).budget}"
    return f"{time_limit:g} s"


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


@dataclass(frozen=True, eq=False)
class RunRecord:
    """One benchmark run.

    Attributes
    ----------
    planner : str
        Registry name.
    time_limit : float
        Seconds per run (time-budget mode), else 0.
    budget : int
        Iteration budget (iteration mode), else 0.
    run : int
        Run index (0-based) within its planner and budget.
    seed : int
        The planner's seed (:func:`leadfollow.sim.bench.inputs.bench_seed`).
    solved : bool
        An exact solution, joined to the goal by a checked segment.
    seconds : float
        The planner's own solve time (OMPL's ``time`` run property, or ``plan``'s).
    wall_seconds : float
        Wall time of the whole run in the worker: building the space information, OMPL's
        Benchmark (set-up, the solve, its checks of the solution) or ``plan``, our events.
    wall_parts : dict
        Time-budget runs: ``benchmark`` (the ``Benchmark.benchmark`` call, solve included) and
        ``events`` (our pre- and post-run events, inside that call).
    iterations : int or None
        Iterations (or samples) the run made; None for planners that count none.
    tree_size : int or None
        Vertices of the planner's tree or roadmap (OMPL's ``graph states``); None where it is
        not read (BIT* in iteration mode, see ``PlannerInfo.planner_data``).
    length : float or None
        Length of our path (start to exactly the goal); None when not solved.
    gap : float or None
        ``(length - optimal) / optimal``; None when not solved or no exact optimum.
    replay : str or None
        The ``leadfollow plan`` command that reproduces the path; None when not exact.
    ompl_name : str
        OMPL's name of the planner configuration (``geometric_RRTstar``, ``geometric_kBITstar``).
    properties : dict
        Every run property as written to the log (``"time REAL" -> "1.02"``).
    progress_names : tuple of str
        Progress property names (``"best cost REAL"``, ``"time REAL"``, ...), sorted.
    progress : tuple of tuple of str
        One tuple of values (in ``progress_names`` order) per progress sample.
    """

    planner: str
    time_limit: float
    budget: int
    run: int
    seed: int
    solved: bool
    seconds: float
    wall_seconds: float
    iterations: int | None
    tree_size: int | None
    length: float | None
    gap: float | None
    replay: str | None
    ompl_name: str
    properties: dict[str, str] = field(repr=False)
    wall_parts: dict[str, float] = field(default_factory=dict, repr=False)
    progress_names: tuple[str, ...] = field(default=(), repr=False)
    progress: tuple[tuple[str, ...], ...] = field(default=(), repr=False)

    @property
    def budget_label(self) -> str:
        """``"1 s"`` or ``"1000 iterations"`` (the registry's budget kind)."""
        return budget_label(self.planner, self.time_limit, self.budget)

    def best_cost(self) -> tuple[np.ndarray, np.ndarray]:
        """OMPL's ``best cost`` progress samples as ``(times, costs)`` (inf before a solution).

        Empty arrays for planners that report no best cost.
        """
        cost_key = next((n for n in self.progress_names if n.startswith("best cost ")), None)
        if cost_key is None or "time REAL" not in self.progress_names:
            return np.zeros(0), np.zeros(0)
        ti, ci = self.progress_names.index("time REAL"), self.progress_names.index(cost_key)
        t = np.array([_float(s[ti]) for s in self.progress], dtype=float)
        c = np.array([_float(s[ci]) for s in self.progress], dtype=float)
        c[~np.isfinite(c)] = np.inf
        return t, c


@dataclass(frozen=True)
class SummaryRow:
    """One row of ``summary.csv``: a planner at one budget.

    Time statistics are over all runs; length and gap over the solved runs. ``None`` when there
    is nothing to summarise. ``*_iqr`` is ``*_q3 - *_q1``.
    """

    planner: str
    time_limit: float
    budget: int
    runs: int
    solved: int
    success_rate: float
    time_median: float | None
    time_q1: float | None
    time_q3: float | None
    time_iqr: float | None
    length_median: float | None
    length_q1: float | None
    length_q3: float | None
    length_iqr: float | None
    gap_median: float | None
    gap_q1: float | None
    gap_q3: float | None
    gap_iqr: float | None
    seeds: tuple[int, ...]

    @property
    def budget_label(self) -> str:
        """``"1 s"`` or ``"1000 iterations"``."""
        return budget_label(self.planner, self.time_limit, self.budget)


@dataclass(frozen=True, eq=False)
class BenchmarkResult:
    """Outcome of :func:`leadfollow.run_benchmark`.

    Attributes
    ----------
    scenario : str
        Scenario name.
    source : str
        How to load it again (built-in name or file path; used in replay commands).
    mode : str
        ``"time"`` or ``"iterations"``.
    planners : tuple of str
    runs_per_budget : int
    time_limit : float
        Seconds per run (0 in iteration mode).
    budgets : tuple of int
        Iteration budgets (empty in time mode).
    seed : int
        The base seed.
    optimal_length : float or None
        Exact optimum (2-D), None when unknown.
    goal_tolerance : float
    runs : tuple of RunRecord
        Completed runs, in the order they ran.
    summary : tuple of SummaryRow
    interrupted : bool
        Ctrl-C (or a KeyboardInterrupt) stopped the benchmark; ``runs`` are the completed ones.
    expected_runs : int
        Runs the benchmark would have made.
    wall_seconds : float
        Wall time of the whole call (worker start, runs, files).
    files : dict
        Written files by kind (``log``, ``db``, ``runs_csv``, ``summary_csv``); the figures
        are drawn by the caller (``leadfollow bench``:
        :func:`leadfollow.sim.figures.bench.save_bench_figures`).
    timings : dict
        Where the wall time went: ``worker_start`` (spawning the worker until it has imported
        OMPL), ``runs`` (first to last run, including the incremental files), ``files``
        (the database at the end).

    Examples
    --------
    >>> import dataclasses
    >>> [f.name for f in dataclasses.fields(BenchmarkResult)][:4]
    ['scenario', 'source', 'mode', 'planners']
    """

    scenario: str
    source: str
    mode: str
    planners: tuple[str, ...]
    runs_per_budget: int
    time_limit: float
    budgets: tuple[int, ...]
    seed: int
    optimal_length: float | None
    goal_tolerance: float
    runs: tuple[RunRecord, ...]
    summary: tuple[SummaryRow, ...]
    interrupted: bool
    expected_runs: int
    wall_seconds: float
    files: dict[str, Path]
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def solve_seconds(self) -> float:
        """Sum of the planners' own solve times."""
        return float(sum(r.seconds for r in self.runs))

    def groups(self) -> list[tuple[str, float, int, list[RunRecord]]]:
        """Completed runs grouped by planner and budget, in the benchmark's order."""
        return group_records(self.runs, self.planners)


def group_records(
    records: Iterable[RunRecord], planners: Sequence[str]
) -> list[tuple[str, float, int, list[RunRecord]]]:
    """Records by (planner, time limit, budget): planners in the given order (others after, by
    name), budgets ascending, runs by index; ``(planner, time_limit, budget, records)``."""
    by: dict[tuple[str, float, int], list[RunRecord]] = {}
    for rec in records:
        by.setdefault((rec.planner, rec.time_limit, rec.budget), []).append(rec)
    order = {p: i for i, p in enumerate(planners)}
    keys = sorted(by, key=lambda k: (order.get(k[0], len(order)), k[0], k[2], k[1]))
    return [(k[0], k[1], k[2], sorted(by[k], key=lambda r: r.run)) for k in keys]
