"""Planner benchmarking: OMPL's Benchmark, its log format and SQLite database, and the gap to the
exact optimum.

Two modes, one per call of :func:`run_benchmark` (and of ``leadfollow bench``):

time budget (``time_limit``)
    Every run is one ``ompl.tools.Benchmark`` experiment on a ``SimpleSetup`` built on our
    ``SpaceInformation`` (our validity checker and exact motion validator, see
    :func:`leadfollow.planner.ompl_backend.build_space_information`) with the planner from the
    registry
    (:func:`leadfollow.planner.ompl_backend.configure_planner`). OMPL runs the planner, times it,
    collects
    its run properties (time, memory, status, solution length/clearance/smoothness, graph
    size, planner data such as iterations) and, every ``progress_interval`` seconds, its
    progress properties (``best cost`` over time for the asymptotically optimal planners).
iteration budget (``iterations``)
    The paper's sweep: each budget ``n`` (e.g. 1000, 2000, 3000, 5000) and each seed runs
    :func:`leadfollow.planner.ompl_backend.plan` (OMPL's Benchmark knows only time limits).
    Recorded: path
    length, solve time, iterations, tree size, success.

Both modes write the same files (all atomically, see :mod:`leadfollow.sim.outputs`):
``benchmark.log`` in
OMPL's benchmark log format (our writer follows ``Benchmark::saveResultsToStream``),
``benchmark.db`` converted from it by OMPL's own ``ompl.tools.readBenchmarkLog`` and
``computeViews`` (the code behind ``ompl_benchmark_statistics.py``; Planner Arena opens it;
tables ``experiments``, ``plannerConfigs``, ``enums``, ``runs``, ``progress``), ``runs.csv``
(one row per run), ``summary.csv`` (one row per planner x budget: runs, success rate, median and
interquartile range of time, length and gap) and the figures of :mod:`leadfollow.sim.figures.bench`.

Every run also gets the length of *our* path (OMPL's solution joined to the exact goal by a
checked segment, as :func:`~leadfollow.planner.ompl_backend.plan` returns it) and its gap to the
exact
optimum of :func:`leadfollow.planner.optimal.shortest_path`; both are extra run properties in the
log and
database (``path length``, ``optimality gap``), next to OMPL's ``solution length`` (a path that
ends within ``goal_tolerance`` of the goal, so it can be shorter than the optimum).

Seeds
    Run ``r`` (0-based) of planner ``p`` uses ``seed + 1000 * k + r``, ``k`` the position of
    ``p`` in :func:`leadfollow.planner.registry.planner_names` (stable whatever the order of
    ``planners``); the same seeds are used for every iteration budget, so the sweep compares
    budgets on common random numbers (RRT*'s first 1000 iterations at n = 5000 are the run at
    n = 1000). The seed is a run property (``seed``) in the log, the database and ``runs.csv``,
    with the ``leadfollow plan`` command that replays the run: ``--seed S --iterations N``, with
    ``N`` the budget (iteration mode: the very call that ran) or the iterations the run made
    (time mode, below). Runs go round-robin (run 0 of every planner and budget,
    then run 1, ...), so an interrupted benchmark has about as many runs of every planner.

Replaying a time-budget run
    OMPL draws every random stream from one global seed generator (see
    :mod:`leadfollow.planner.ompl_backend`). ``Benchmark`` draws from it between the planner's
    set-up and
    its solve (``SimpleSetup::print`` samples states) and calls ``planner.clear()`` before every
    run, so reseeding alone does not reproduce a :func:`~leadfollow.planner.ompl_backend.plan`. The
    pre-run event restores the generator to where ``plan`` has it when ``solve`` starts: it
    reseeds and then, for planners whose set-up survives ``clear()`` (the RRT* family, FMT*),
    constructs and sets up a throw-away planner of the same class (consuming the seeds that
    ``plan``'s construction and set-up consume); for BIT*, whose ``clear()`` rebuilds its
    helpers and whose ``solve()`` re-runs ``setup()``, it calls ``clear()`` again after
    reseeding. With ``N`` the run's iteration count, ``leadfollow plan --seed S --iterations N``
    then gives the same path, to the last bit (the test suite checks rrtstar, informed_rrtstar
    and bitstar). Planners that count no iterations (rrt, rrtconnect) or grow a roadmap in a
    thread (prmstar) get no replay command in time-budget mode.

What OMPL's Python Benchmark cannot do, and how this module works around it
    * no iteration budgets (``Request`` has only ``maxTime``/``maxMem``): the iteration mode
      runs :func:`~leadfollow.planner.ompl_backend.plan` and writes the log itself, in the same
      format;
    * no per-run seed: one ``Benchmark`` per run, and the pre-run reseeding above;
    * the post-run event receives a *copy* of the run properties (assigning to it is lost):
      our properties are computed in the event and merged into the recorded ones in Python;
    * one experiment per ``Benchmark``: the per-run experiments are merged into one log (one
      planner block per planner x budget), written by :func:`format_log`;
    * ``Benchmark`` always calls ``getPlannerData`` after a run, and BIT*'s keeps every sample
      in a function-``static`` set "as long as the program lives" (OMPL's
      ``ImplicitGraph::getGraphAsPlannerData``); the samples hold the ``SpaceInformation``,
      which holds our Python checkers, so nanobind reports them as leaked at interpreter exit.
      All OMPL work therefore runs in a worker process (a fresh interpreter) that sends plain
      records back and ends with ``os._exit``; the calling process never holds an OMPL
      object. The worker runs in its own process group and ignores SIGINT, so Ctrl-C
      interrupts only the caller, which kills the worker (dropping the unfinished run), keeps
      the completed runs and finalises the files;
    * the time limit is checked by OMPL every 0.1 s in a separate thread
      (``solve(ptc, 0.1)``), so runs last up to 0.1 s longer than ``time_limit``; the
      ``time`` property is the actual solve time;
    * our exact motion validator does not count valid/invalid motions, so OMPL's
      ``valid segment fraction`` is 0.

Examples
--------
>>> bench_seed(1, "rrtstar", 2)
6003
>>> parse_budgets("1000,2000")
(1000, 2000)
>>> res = run_benchmark("paper", planners=["rrtstar"], runs=2,
...                     iterations=[500])  # doctest: +SKIP
>>> [r.seed for r in res.runs]  # doctest: +SKIP
[6001, 6002]
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import pickle
import platform
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem
from leadfollow.planner.registry import planner_info, planner_names
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.outputs import atomic_path, ensure_output_dir, write_text
from leadfollow.sim.scenario import Scenario, load_scenario

__all__ = [
    "DEFAULT_ITERATION_PLANNERS",
    "DEFAULT_TIME_LIMIT",
    "DEFAULT_TIME_PLANNERS",
    "PAPER_ITERATIONS",
    "BenchmarkResult",
    "RunRecord",
    "SummaryRow",
    "bench_seed",
    "format_log",
    "log_to_database",
    "parse_budgets",
    "parse_planners",
    "run_benchmark",
    "summarise",
]

#: Planners of a time-budget benchmark when none are given.
DEFAULT_TIME_PLANNERS: tuple[str, ...] = ("rrtstar", "informed_rrtstar", "bitstar")
#: Planners of an iteration-budget benchmark when none are given (the paper's).
DEFAULT_ITERATION_PLANNERS: tuple[str, ...] = ("rrtstar",)
#: The paper's iteration budgets (Fig. 1).
PAPER_ITERATIONS: tuple[int, ...] = (1000, 2000, 3000, 5000)
#: Seconds per run when neither a time limit nor iteration budgets are given.
DEFAULT_TIME_LIMIT = 1.0
#: OMPL's default memory limit per run (MB).
DEFAULT_MAX_MEMORY = 4096.0
#: Seed stride between planners (see the module docstring).
SEED_STRIDE = 1000

#: OMPL classes whose ``clear()`` rebuilds their helpers and whose ``solve()`` re-runs
#: ``setup()``; the pre-run event reseeds and clears them (the others: reseed and consume the
#: construction and set-up seeds with a throw-away planner).
_REBUILT_BY_CLEAR = frozenset({"BITstar"})
#: Budget kinds whose count makes a time-budget run replayable with ``--iterations``.
_REPLAYABLE = frozenset({"iterations", "samples"})
#: ``PlannerStatus`` codes written for iteration-budget runs (OMPL's enum).
_EXACT_SOLUTION, _TIMEOUT = 6, 4
#: Status names when OMPL is not asked (OMPL 2.0.1's ``PlannerStatus::asString``).
_STATUS_NAMES = (
    "Unknown status",
    "Invalid start",
    "Invalid goal",
    "Unrecognized goal type",
    "Timeout",
    "Approximate solution",
    "Exact solution",
    "Crash",
    "Unknown status",
    "Unknown status",
)


# ----------------------------------------------------------------------------- results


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
        The planner's seed (see the module docstring).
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
        return _budget_label(self.planner, self.time_limit, self.budget)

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
        return _budget_label(self.planner, self.time_limit, self.budget)


@dataclass(frozen=True, eq=False)
class BenchmarkResult:
    """Outcome of :func:`run_benchmark`.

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
        Written files by kind (``log``, ``db``, ``runs_csv``, ``summary_csv``, figures).
    timings : dict
        Where the wall time went: ``worker_start`` (spawning the worker until it has imported
        OMPL), ``runs`` (first to last run, including the incremental files), ``files``
        (database and figures at the end).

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
        return _groups(self.runs, self.planners)


# ----------------------------------------------------------------------------- input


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


# ----------------------------------------------------------------------------- the benchmark


@dataclass(frozen=True)
class _Job:
    """One run, as sent to the worker."""

    index: int
    planner: str
    run: int
    seed: int
    config: PlannerConfig
    time_limit: float
    budget: int


def run_benchmark(
    scenario: Scenario | str,
    *,
    planners: Sequence[str] | str | None = None,
    runs: int = 5,
    time_limit: float | None = None,
    iterations: Sequence[int] | str | None = None,
    seed: int = 1,
    out: str | os.PathLike[str] | None = None,
    progress: bool = False,
    on_run: Callable[[RunRecord, int, int], None] | None = None,
    progress_interval: float = 0.05,
    max_memory: float = DEFAULT_MAX_MEMORY,
    figures: bool = True,
) -> BenchmarkResult:
    """Benchmark planners on a scenario (see the module docstring).

    Parameters
    ----------
    scenario : Scenario or str
        A scenario, a built-in name or a TOML path.
    planners : sequence of str or str, optional
        Registry names (``"a,b"`` accepted). Default:
        :data:`~leadfollow.sim.bench.DEFAULT_TIME_PLANNERS` in time-budget mode,
        :data:`~leadfollow.sim.bench.DEFAULT_ITERATION_PLANNERS` in iteration mode.
    runs : int
        Runs per planner (and per budget).
    time_limit : float, optional
        Seconds per run: time-budget mode with OMPL's Benchmark. The default mode, with
        :data:`~leadfollow.sim.bench.DEFAULT_TIME_LIMIT`, when ``iterations`` is not given either.
    iterations : sequence of int or str, optional
        Iteration budgets (iteration mode; exclusive with ``time_limit``).
    seed : int
        Base seed (see :func:`~leadfollow.sim.bench.bench_seed`).
    out : path, optional
        Output directory; created. Without it nothing is written.
    progress : bool
        Show a tqdm progress bar on stderr.
    on_run : callable, optional
        ``on_run(record, done, total)`` after every completed run. A ``KeyboardInterrupt`` it
        raises stops the benchmark like Ctrl-C does.
    progress_interval : float
        Seconds between OMPL's progress samples (``Request.timeBetweenUpdates``).
    max_memory : float
        OMPL's memory limit per run (MB).
    figures : bool
        Also draw the figures (when ``out`` is given).

    Returns
    -------
    BenchmarkResult
        With ``interrupted=True`` after Ctrl-C; the files then hold the completed runs.

    Raises
    ------
    ScenarioError, PlannerInputError
        Bad input (nothing is run).
    PlanningError
        The worker process failed; the files hold the runs completed before.

    Examples
    --------
    >>> res = run_benchmark("paper", runs=1, iterations=[300], figures=False)
    >>> res.mode, res.planners, res.budgets, len(res.runs), round(res.optimal_length, 2)
    ('iterations', ('rrtstar',), (300,), 1, 72.02)
    >>> run_benchmark("paper", time_limit=1.0, iterations=[300])
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: time_limit: got 1.0; expected no time limit ...
    """
    t_start = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if time_limit is not None and iterations is not None:
        raise ScenarioError("time_limit", time_limit, "no time limit together with iterations")
    budgets = parse_budgets(iterations) if iterations is not None else ()
    mode = "iterations" if budgets else "time"
    if mode == "time":
        time_limit = DEFAULT_TIME_LIMIT if time_limit is None else time_limit
        if not (isinstance(time_limit, int | float) and math.isfinite(time_limit)) or (
            time_limit <= 0
        ):
            raise ScenarioError("time_limit", time_limit, "a positive number of seconds")
    default = DEFAULT_ITERATION_PLANNERS if budgets else DEFAULT_TIME_PLANNERS
    names = parse_planners(default if planners is None else planners)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs <= 0:
        raise ScenarioError("runs", runs, "a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError("seed", seed, "an integer >= 0")
    if not (math.isfinite(progress_interval) and progress_interval > 0):
        raise ScenarioError("progress_interval", progress_interval, "a positive number")
    if not (math.isfinite(max_memory) and max_memory > 0):
        raise ScenarioError("max_memory", max_memory, "a positive number of MB")
    jobs = _jobs(sc, names, runs, float(time_limit or 0.0), budgets, seed)
    out_dir = ensure_output_dir(out) if out is not None else None

    from leadfollow.sim.planning import planning_problem

    problem = planning_problem(sc)
    optimal = _optimal_length(problem)
    from leadfollow.planner import ompl_backend

    state = _State(
        sc=sc,
        mode=mode,
        planners=names,
        runs_per_budget=runs,
        time_limit=float(time_limit or 0.0),
        budgets=budgets,
        seed=seed,
        optimal=optimal,
        out=out_dir,
        expected=len(jobs),
        started=datetime.now(),
        t0=t_start,
    )
    bar = _progress_bar(progress, len(jobs))
    interrupted = False
    failure: str | None = None
    try:
        options = {
            "progress_interval": float(progress_interval),
            "max_memory": float(max_memory),
            "log_level": ompl_backend._user_log_level,
            "experiment": state.experiment_name,
        }
        t_spawn = time.perf_counter()
        for kind, payload in _run_worker(problem, jobs, mode, options):
            if kind == "ready":
                state.timings["worker_start"] = time.perf_counter() - t_spawn
                t_runs = time.perf_counter()
                continue
            if kind == "error":
                failure = str(payload)
                break
            record = _record(payload, jobs[payload["index"]], state)
            state.records.append(record)
            state.info.update(payload.get("context", {}))
            state.write_incremental()
            if bar is not None:
                bar.set_postfix_str(_postfix(record), refresh=False)
                bar.update(1)
            state.timings["runs"] = time.perf_counter() - t_runs
            if on_run is not None:
                on_run(record, len(state.records), len(jobs))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    t_files = time.perf_counter()
    files = state.finalise(figures=figures)
    state.timings["files"] = time.perf_counter() - t_files
    result = state.result(interrupted, files, time.perf_counter() - t_start)
    if failure is not None:
        kept = f"; kept {len(result.runs)} completed runs in {out_dir}" if out_dir else ""
        raise PlanningError(f"benchmark worker failed: {failure}{kept}")
    return result


def _jobs(
    sc: Scenario,
    names: Sequence[str],
    runs: int,
    time_limit: float,
    budgets: Sequence[int],
    seed: int,
) -> list[_Job]:
    """Every run, round-robin (run r of every planner and budget before run r + 1)."""
    from leadfollow.sim.planning import planner_config

    jobs: list[_Job] = []
    for r in range(runs):
        for name in names:
            info = planner_info(name)
            s = bench_seed(seed, name, r)
            for n in budgets or (0,):
                if budgets:
                    cfg = planner_config(
                        sc, algorithm=name, iterations=n, time_limit=0.0, seed=s, simplify=False
                    )
                else:
                    # Benchmark enforces the time limit; samples-budget planners (FMT*) still
                    # draw the scenario's sample count.
                    n_cfg = sc.planner.iterations if info.budget == "samples" else 0
                    cfg = planner_config(
                        sc,
                        algorithm=name,
                        iterations=n_cfg,
                        time_limit=time_limit,
                        seed=s,
                        simplify=False,
                    )
                jobs.append(_Job(len(jobs), name, r, s, cfg, time_limit, n))
    return jobs


def _optimal_length(problem: PlanningProblem) -> float | None:
    from leadfollow.planner.optimal import shortest_path

    try:
        opt = shortest_path(problem.workspace, problem.start, problem.goal)
    except (NotImplementedError, PlanningError):
        return None
    return float(opt.length) if opt.exact else None


def _progress_bar(show: bool, total: int):
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", file=sys.stderr, dynamic_ncols=True, leave=False)


def _postfix(rec: RunRecord) -> str:
    gap = f"gap {100 * rec.gap:.1f} %" if rec.gap is not None else "no path"
    return f"{rec.planner} {rec.budget_label} #{rec.run}: {gap}"


def _budget_label(planner: str, time_limit: float, budget: int) -> str:
    if budget:
        return f"{budget} {planner_info(planner).budget}"
    return f"{time_limit:g} s"


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _record(payload: Mapping[str, Any], job: _Job, state: _State) -> RunRecord:
    """A worker's plain record as a :class:`RunRecord` (gap and replay command added)."""
    length = payload["length"]
    solved = length is not None
    gap = None
    if solved and state.optimal:
        from leadfollow.planner.optimal import optimality_gap

        gap = float(optimality_gap(length, state.optimal))
    if "common" in payload:
        state.common.setdefault(job.planner, dict(payload["common"]))
    props = dict(payload["properties"])
    props["seed INTEGER"] = str(job.seed)
    props["run INTEGER"] = str(job.run)
    if solved:
        props["path length REAL"] = repr(float(length))
        if gap is not None:
            props["optimality gap REAL"] = repr(gap)
    iterations = payload.get("iterations")
    if iterations is not None and "iterations INTEGER" not in props:
        props["iterations INTEGER"] = str(int(iterations))
    # Iteration mode: the very call that ran (its budget). Time mode: the iterations made,
    # for planners that count them (see the module docstring).
    info = planner_info(job.planner)
    n_replay = job.budget or (iterations if info.budget in _REPLAYABLE else None)
    replay = None
    if n_replay is not None:
        replay = (
            f"leadfollow plan {shlex.quote(state.sc.source)} --planner {job.planner} "
            f"--seed {job.seed} --iterations {int(n_replay)} --time-limit 0 --no-simplify"
        )
    return RunRecord(
        planner=job.planner,
        time_limit=job.time_limit,
        budget=job.budget,
        run=job.run,
        seed=job.seed,
        solved=solved,
        seconds=float(payload["seconds"]),
        wall_seconds=float(payload.get("wall", math.nan)),
        iterations=None if iterations is None else int(iterations),
        tree_size=None if payload.get("tree_size") is None else int(payload["tree_size"]),
        length=None if length is None else float(length),
        gap=gap,
        replay=replay,
        ompl_name=str(payload.get("ompl_name") or f"geometric_{info.ompl_class}"),
        properties=props,
        wall_parts=dict(payload.get("wall_parts", {})),
        progress_names=tuple(payload.get("progress_names", ())),
        progress=tuple(tuple(s) for s in payload.get("progress", ())),
    )


# ----------------------------------------------------------------------------- the worker


def _run_worker(problem: PlanningProblem, jobs: Sequence[_Job], mode: str, options: dict):
    """Start the worker process and yield its messages ``(kind, payload)``.

    The worker is a fresh interpreter (``python -c``; no ``multiprocessing``, so the caller's
    main module is never re-imported) in its own process group, so a Ctrl-C at the terminal
    reaches only this process. It reads its jobs as a pickle on stdin and writes pickled
    messages to a pipe; its stdout is redirected to its stderr. It is killed when the
    generator is closed (finished, interrupted or failed).
    """
    read_fd, write_fd = os.pipe()
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])  # where the sim package lives
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    try:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                f"from leadfollow.sim.bench import _worker_main; _worker_main({write_fd})",
            ],
            stdin=subprocess.PIPE,
            pass_fds=(write_fd,),
            env=env,
            process_group=0,
        )
    finally:
        os.close(write_fd)
    reader = os.fdopen(read_fd, "rb")
    try:
        assert proc.stdin is not None
        with proc.stdin:
            pickle.dump((problem, list(jobs), mode, options), proc.stdin)
        done = 0
        while done < len(jobs):
            try:
                kind, payload = pickle.load(reader)
            except EOFError:
                code = proc.wait(timeout=10)
                yield "error", f"the worker process exited (code {code})"
                return
            if kind == "done":
                return
            if kind == "error":
                yield kind, payload
                return
            done += kind == "run"
            yield kind, payload
    finally:
        reader.close()
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def _worker_main(fd: int) -> None:
    """Worker process: run the jobs from stdin, send plain records to ``fd``, then exit
    without interpreter teardown (``os._exit``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.dup2(2, 1)  # OMPL's info lines go to stdout; keep the caller's stdout clean (--json)
    code = 0
    out = os.fdopen(fd, "wb")

    def send(kind: str, payload: object) -> None:
        pickle.dump((kind, payload), out)
        out.flush()

    try:
        problem, jobs, mode, options = pickle.load(sys.stdin.buffer)
        from leadfollow.planner.ompl_backend import set_log_level

        set_log_level(options["log_level"])
        # Imports belong to the start-up, not to the first run.
        import leadfollow.planner.optimal  # noqa: F401
        import ompl.geometric
        import ompl.tools  # noqa: F401

        send("ready", None)
        for i, job in enumerate(jobs):
            t0 = time.perf_counter()
            if mode == "time":
                rec = _benchmark_run(problem, job, options, context=i == 0)
            else:
                rec = _iteration_run(problem, job, context=i == 0)
            rec["wall"] = time.perf_counter() - t0
            rec["index"] = job.index
            send("run", rec)
        send("done", None)
    except BrokenPipeError:  # the caller is gone
        code = 1
    except BaseException as exc:  # report anything; the caller keeps the completed runs
        code = 1
        with contextlib.suppress(Exception):
            send("error", f"{type(exc).__name__}: {exc}")
    finally:
        with contextlib.suppress(Exception):
            out.close()
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        # BIT*'s getPlannerData keeps the SpaceInformation (and our Python checkers) in a
        # static set until exit; nanobind would report them as leaked at interpreter teardown.
        os._exit(code)


def _benchmark_run(problem: PlanningProblem, job: _Job, options: dict, context: bool) -> dict:
    """One run through ``ompl.tools.Benchmark``; returns plain Python data only."""
    from leadfollow.planner.ompl_backend import (
        _join_goal,
        _reseed,
        _states,
        build_space_information,
        configure_planner,
        polyline_length,
    )
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import tools as ot

    ws = problem.workspace
    d = ws.dim
    goal_pt = np.asarray(problem.goal, dtype=float)
    info = planner_info(job.planner)
    cfg = job.config
    space, si, keep = build_space_information(ws)
    ss = og.SimpleSetup(si)
    start, goal = space.allocState(), space.allocState()
    for i in range(d):
        start[i] = problem.start[i]
        goal[i] = problem.goal[i]
    ss.setStartAndGoalStates(start, goal, cfg.goal_tolerance)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    pdef = ss.getProblemDefinition()
    _reseed(cfg.seed)  # the planner's own RNG is seeded at construction, as in plan()
    planner = configure_planner(si, cfg)
    ss.setPlanner(planner)  # else SimpleSetup.setup() allocates a default planner
    bench = ot.Benchmark(ss, options["experiment"])
    bench.addPlanner(planner)
    held: list[Any] = []
    extra: dict[str, Any] = {"length": None, "iterations": None, "error": None, "events": 0.0}

    def pre_run(pl) -> None:
        t0 = time.perf_counter()
        try:
            _reseed(cfg.seed)
            if info.ompl_class in _REBUILT_BY_CLEAR:
                pl.clear()
            else:
                dummy = configure_planner(si, cfg)
                dummy.setProblemDefinition(pdef)
                dummy.setup()
                held.append(dummy)
        except Exception as exc:  # never raise into OMPL's C++ loop
            extra["error"] = f"pre-run event: {type(exc).__name__}: {exc}"
        extra["events"] += time.perf_counter() - t0

    def post_run(pl, run) -> None:
        t0 = time.perf_counter()
        try:
            if hasattr(pl, "numIterations"):
                extra["iterations"] = int(pl.numIterations())
            elif info.budget == "samples":
                extra["iterations"] = cfg.iterations
            p = pl.getProblemDefinition()
            if p.hasExactSolution():
                joined = _join_goal(ws, _states(p.getSolutionPath(), d), goal_pt)
                if joined is not None and ws.path_free(joined):
                    extra["length"] = polyline_length(joined)
        except Exception as exc:  # never raise into OMPL's C++ loop
            extra["error"] = f"post-run event: {type(exc).__name__}: {exc}"
        extra["events"] += time.perf_counter() - t0

    bench.setPreRunEvent(pre_run)
    bench.setPostRunEvent(post_run)
    req = ot.Request(
        job.time_limit, options["max_memory"], 1, options["progress_interval"], False, False, False
    )
    try:
        t_bench = time.perf_counter()
        bench.benchmark(req)
        t_bench = time.perf_counter() - t_bench
        exp = bench.getRecordedExperimentData()
        pexp = exp.planners[0]
        props = pexp.runs[0].to_dict()
        names = tuple(sorted(pexp.progressPropertyNames))
        samples = (
            [tuple(s.get(n, "") for n in names) for s in pexp.runsProgressData[0]]
            if len(pexp.runsProgressData)
            else []
        )
        out = {
            "ompl_name": pexp.name,
            "common": pexp.common.to_dict(),
            "properties": props,
            "progress_names": names if samples or len(pexp.runsProgressData) else (),
            "progress": samples,
            "length": extra["length"],
            "iterations": extra["iterations"],
            "seconds": float(props.get("time REAL", "nan")),
            "tree_size": int(props.get("graph states INTEGER", "0") or 0),
            "wall_parts": {"benchmark": t_bench, "events": extra["events"]},
        }
        if context:
            out["context"] = {
                "host": exp.host,
                "cpu": exp.cpuInfo,
                "setup": exp.setupInfo,
                "ompl_version": _ompl_version(),
                "status_names": _status_names(),
            }
        if extra["error"]:
            raise PlanningError(extra["error"])
        return out
    finally:
        for dummy in held:
            dummy.clear()
        planner.clear()
        bench.clearPlanners()
        del keep


def _iteration_run(problem: PlanningProblem, job: _Job, context: bool) -> dict:
    """One run of :func:`leadfollow.planner.ompl_backend.plan` at an iteration budget.

    A run without a path records ``plan``'s wall time (it raises before reporting its solve
    time) and the whole budget as its iterations.
    """
    from leadfollow.planner.ompl_backend import plan

    t0 = time.perf_counter()
    try:
        res = plan(problem, job.config)
    except PlanningError:
        seconds = time.perf_counter() - t0
        out: dict[str, Any] = {
            "properties": {
                "time REAL": repr(seconds),
                "solved BOOLEAN": "0",
                "status ENUM": str(_TIMEOUT),
            },
            "length": None,
            "iterations": job.budget,
            "seconds": seconds,
            "tree_size": None,
        }
    else:
        props = {
            "time REAL": repr(float(res.seconds)),
            "solved BOOLEAN": "1",
            "status ENUM": str(_EXACT_SOLUTION),
            "path clearance REAL": repr(float(res.clearance)),
            "path segments INTEGER": str(len(res.waypoints) - 1),
        }
        if res.n_vertices is not None:
            props["graph states INTEGER"] = str(int(res.n_vertices))
        out = {
            "properties": props,
            "length": float(res.length),
            "iterations": int(res.iterations),
            "seconds": float(res.seconds),
            "tree_size": res.n_vertices,
        }
    if context:
        out["context"] = {"ompl_version": _ompl_version(), "status_names": _status_names()}
    return out


def _ompl_version() -> str:
    try:
        return metadata.version("ompl")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0.0.0"


def _status_names() -> tuple[str, ...]:
    from ompl import base as ob

    kind = ob.PlannerStatus.PlannerStatusType
    return tuple(ob.PlannerStatus(kind(i)).asString() for i in range(int(kind.TYPE_COUNT.value)))


def _cpu_info() -> str:
    """``lscpu`` (what OMPL's ``machine::getCPUInfo`` reports on Linux), else ``platform``."""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5, check=False)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout
    return f"{platform.machine()} {platform.processor()} ({os.cpu_count()} CPUs)\n"


# ----------------------------------------------------------------------------- state and files


@dataclass
class _State:
    """Mutable bookkeeping of a running benchmark (records, context, files)."""

    sc: Scenario
    mode: str
    planners: tuple[str, ...]
    runs_per_budget: int
    time_limit: float
    budgets: tuple[int, ...]
    seed: int
    optimal: float | None
    out: Path | None
    expected: int
    started: datetime
    t0: float
    records: list[RunRecord] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    common: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def experiment_name(self) -> str:
        # readBenchmarkLog keeps only the last word of the "Experiment" line: no spaces.
        budget = f"{self.time_limit:g}s" if self.mode == "time" else "iterations"
        return "_".join(["leadfollow", self.sc.name.replace(" ", "_"), budget])

    def header(self) -> dict[str, Any]:
        ws = self.sc.workspace
        props: dict[str, str] = {
            "scenario VARCHAR(512)": self.sc.name,
            "scenario_source VARCHAR(1024)": self.sc.source,
            "budget_mode VARCHAR(16)": self.mode,
            "goal_tolerance REAL": repr(float(self.sc.planner.goal_tolerance)),
            "base_seed INTEGER": str(self.seed),
            "seed_rule VARCHAR(128)": f"base_seed + {SEED_STRIDE} * registry index + run",
        }
        if self.optimal is not None:
            props["optimal_length REAL"] = repr(float(self.optimal))
        if self.budgets:
            props["iteration_budgets VARCHAR(256)"] = ",".join(map(str, self.budgets))
        setup = self.info.get("setup") or (
            f"leadfollow iteration-budget benchmark on scenario {self.sc.name!r} "
            f"({self.sc.source})\n"
            f"workspace {list(ws.lower)} .. {list(ws.upper)}, {ws.n_obstacles} obstacles\n"
            f"start {list(self.sc.leader.start)}, goal {list(self.sc.leader.goal)}, "
            f"goal tolerance {self.sc.planner.goal_tolerance:g}\n"
            "each run: leadfollow.planner.ompl_backend.plan() with our exact validity checker and "
            "motion validator\n"
        )
        return {
            "ompl_version": self.info.get("ompl_version", _ompl_version()),
            "experiment": self.experiment_name,
            "properties": props,
            "host": self.info.get("host") or socket.gethostname(),
            "start": self.started.isoformat(sep=" ", timespec="seconds"),
            "setup": setup,
            "cpu": self.info.get("cpu") or self.info.setdefault("cpu", _cpu_info()),
            "seed": self.seed,
            "time_limit": self.time_limit,
            "max_memory": DEFAULT_MAX_MEMORY,
            "runs": self.runs_per_budget,
            "total": time.perf_counter() - self.t0,
            "status_names": self.info.get("status_names", _STATUS_NAMES),
        }

    def write_incremental(self) -> None:
        """Log and CSVs of the completed runs (so an interruption keeps valid files)."""
        if self.out is None:
            return
        write_text(self.out / "benchmark.log", format_log(self.header(), self.blocks()))
        rows = summarise(self.records, self.planners)
        write_text(self.out / "runs.csv", _runs_csv(self.records, self.sc, self.optimal))
        write_text(self.out / "summary.csv", _summary_csv(rows, self.sc))

    def blocks(self) -> list[dict[str, Any]]:
        blocks = []
        for name, tlim, budget, recs in _groups(self.records, self.planners):
            if budget:
                ompl_name = f"{recs[0].ompl_name}_{budget}"
                common = _config_common(self.sc, name, budget)
            else:
                ompl_name = recs[0].ompl_name
                common = dict(self.common.get(name, {}))
            common["leadfollow.planner"] = name
            common["leadfollow.budget"] = _budget_label(name, tlim, budget)
            blocks.append({"name": ompl_name, "common": common, "runs": recs})
        return blocks

    def finalise(self, figures: bool) -> dict[str, Path]:
        if self.out is None:
            return {}
        self.write_incremental()
        files = {
            "log": self.out / "benchmark.log",
            "db": self.out / "benchmark.db",
            "runs_csv": self.out / "runs.csv",
            "summary_csv": self.out / "summary.csv",
        }
        log_to_database(files["log"], files["db"])
        if figures and self.records:
            from leadfollow.sim.figures.bench import save_bench_figures

            partial = self.result(False, dict(files), time.perf_counter() - self.t0)
            files.update(save_bench_figures(partial, self.out))
        return files

    def result(self, interrupted: bool, files: dict[str, Path], wall: float) -> BenchmarkResult:
        return BenchmarkResult(
            scenario=self.sc.name,
            source=self.sc.source,
            mode=self.mode,
            planners=self.planners,
            runs_per_budget=self.runs_per_budget,
            time_limit=self.time_limit,
            budgets=self.budgets,
            seed=self.seed,
            optimal_length=self.optimal,
            goal_tolerance=float(self.sc.planner.goal_tolerance),
            runs=tuple(self.records),
            summary=summarise(self.records, self.planners),
            interrupted=interrupted,
            expected_runs=self.expected,
            wall_seconds=wall,
            files=files,
            timings=dict(self.timings),
        )


def _config_common(sc: Scenario, name: str, budget: int) -> dict[str, str]:
    p = sc.planner
    info = planner_info(name)
    common = {
        "goal_bias": "0.05",
        "goal_tolerance": f"{p.goal_tolerance:g}",
        "neighbors": p.neighbors,
        "rewire_factor": f"{p.rewire_factor:g}",
        f"budget.{info.budget}": str(budget),
    }
    if info.uses_range:
        common["range"] = f"{p.range:g}"
    return common


def _groups(
    records: Iterable[RunRecord], planners: Sequence[str]
) -> list[tuple[str, float, int, list[RunRecord]]]:
    """Records by (planner, budget), planners in the given order, budgets ascending."""
    by: dict[tuple[str, float, int], list[RunRecord]] = {}
    for rec in records:
        by.setdefault((rec.planner, rec.time_limit, rec.budget), []).append(rec)
    order = {p: i for i, p in enumerate(planners)}
    keys = sorted(by, key=lambda k: (order.get(k[0], len(order)), k[0], k[2], k[1]))
    return [(k[0], k[1], k[2], sorted(by[k], key=lambda r: r.run)) for k in keys]


# ----------------------------------------------------------------------------- the log format


def _clean(value: object) -> str:
    """A property value safe for the log: no separators, no newlines."""
    return str(value).replace(";", ",").replace("\n", " ").strip()


def format_log(header: Mapping[str, Any], blocks: Sequence[Mapping[str, Any]]) -> str:
    """OMPL's benchmark log text (``Benchmark::saveResultsToStream`` of OMPL 2.x).

    Parameters
    ----------
    header : mapping
        ``ompl_version``, ``experiment`` (no spaces), ``properties`` (``"name TYPE" ->
        value``), ``host``, ``start``, ``setup``, ``cpu``, ``seed``, ``time_limit``,
        ``max_memory``, ``runs``, ``total`` (seconds), ``status_names``.
    blocks : sequence of mapping
        One per planner configuration: ``name``, ``common`` (``name -> value``) and ``runs``
        (:class:`RunRecord`, their ``properties``, ``progress_names`` and ``progress``).

    Returns
    -------
    str
        Parsed by ``ompl.tools.readBenchmarkLog``.

    Examples
    --------
    >>> head = dict(ompl_version="2.0.1", experiment="demo", properties={}, host="h",
    ...             start="2025-01-01 00:00:00", setup="s\\n", cpu="c\\n", seed=1,
    ...             time_limit=1.0, max_memory=4096.0, runs=0, total=0.0,
    ...             status_names=("Unknown status",))
    >>> format_log(head, []).splitlines()[:3]
    ['OMPL version 2.0.1', 'Experiment demo', '0 experiment properties']
    """

    def multiline(text: str) -> str:
        text = text if text.endswith("\n") else text + "\n"
        return "".join(
            line if not line.startswith("|>>>") else " " + line
            for line in text.splitlines(keepends=True)
        )

    lines = [
        f"OMPL version {header['ompl_version']}",
        f"Experiment {header['experiment']}",
        f"{len(header['properties'])} experiment properties",
    ]
    lines += [f"{k} = {_clean(v)}" for k, v in header["properties"].items()]
    lines += [
        f"Running on {header['host'] or 'UNKNOWN'}",
        f"Starting at {header['start']}",
        "<<<|",
        multiline(header["setup"]) + "|>>>",
        "<<<|",
        multiline(header["cpu"]) + "|>>>",
        f"{header['seed']} is the random seed",
        f"{header['time_limit']:g} seconds per run",
        f"{header['max_memory']:g} MB per run",
        f"{header['runs']} runs per planner",
        f"{header['total']:.6g} seconds spent to collect the data",
        "1 enum type",
        "status|" + "|".join(header["status_names"]),
        f"{len(blocks)} planners",
    ]
    for block in blocks:
        runs: Sequence[RunRecord] = block["runs"]
        lines.append(block["name"])
        common = sorted(block["common"].items())
        lines.append(f"{len(common)} common properties")
        lines += [f"{k} = {_clean(v)}" for k, v in common]
        names = sorted({k for r in runs for k in r.properties})
        lines.append(f"{len(names)} properties for each run")
        lines += names
        lines.append(f"{len(runs)} runs")
        for r in runs:
            lines.append("".join(f"{_clean(r.properties.get(n, ''))}; " for n in names))
        pnames = next((r.progress_names for r in runs if r.progress_names), ())
        if pnames:
            lines.append(f"{len(pnames)} progress properties for each run")
            lines += list(pnames)
            lines.append(f"{len(runs)} runs")
            for r in runs:
                idx = [r.progress_names.index(n) if n in r.progress_names else -1 for n in pnames]
                lines.append(
                    "".join(
                        "".join(f"{_clean(s[i]) if i >= 0 else ''}," for i in idx) + ";"
                        for s in r.progress
                    )
                )
        lines.append(".")
    return "\n".join(lines) + "\n"


def log_to_database(log: str | os.PathLike[str], db: str | os.PathLike[str]) -> Path:
    """Convert an OMPL benchmark log to SQLite with OMPL's own code, atomically.

    ``ompl.tools.readBenchmarkLog`` then ``computeViews`` (what ``ompl_benchmark_statistics.py
    LOG -d DB`` does); a fresh database replaces ``db``. OMPL's "Processing ..." lines are
    swallowed.

    Examples
    --------
    >>> log_to_database("out/benchmark.log", "out/benchmark.db")  # doctest: +SKIP
    PosixPath('out/benchmark.db')
    """
    readBenchmarkLog, computeViews = _ompl_statistics()
    target = Path(db)
    with atomic_path(target, suffix=".db") as tmp, contextlib.redirect_stdout(io.StringIO()):
        tmp.unlink()  # start from an empty database
        readBenchmarkLog(str(tmp), [str(log)], False)
        computeViews(str(tmp), False)
    return target


def _ompl_statistics():
    """OMPL's ``readBenchmarkLog`` and ``computeViews``.

    They live in the pure-Python module ``ompl/_benchmark_statistics.py`` (re-exported by
    ``ompl.tools``); it is loaded on its own, so the caller does not load OMPL's C++ library
    (about a second) just to convert a log. Falls back to ``ompl.tools``.
    """
    import importlib.util

    spec = importlib.util.find_spec("ompl")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        path = Path(folder) / "_benchmark_statistics.py"
        if path.is_file():
            mod_spec = importlib.util.spec_from_file_location("_ompl_benchmark_statistics", path)
            if mod_spec is not None and mod_spec.loader is not None:
                module = importlib.util.module_from_spec(mod_spec)
                mod_spec.loader.exec_module(module)
                return module.readBenchmarkLog, module.computeViews
    from ompl.tools import computeViews, readBenchmarkLog  # pragma: no cover

    return readBenchmarkLog, computeViews  # pragma: no cover


# ----------------------------------------------------------------------------- summaries


def _quartiles(values: Sequence[float]) -> tuple[float | None, float | None, float | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not len(v):
        return None, None, None
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return float(med), float(q1), float(q3)


def summarise(records: Iterable[RunRecord], planners: Sequence[str] = ()) -> tuple[SummaryRow, ...]:
    """One :class:`SummaryRow` per planner and budget.

    Examples
    --------
    >>> summarise([])
    ()
    """
    records = list(records)
    order = tuple(planners) or tuple(dict.fromkeys(r.planner for r in records))
    rows = []
    for name, tlim, budget, recs in _groups(records, order):
        ok = [r for r in recs if r.solved]
        stats = {}
        for key, values in (
            ("time", [r.seconds for r in recs]),
            ("length", [r.length for r in ok]),
            ("gap", [r.gap for r in ok]),
        ):
            med, q1, q3 = _quartiles(values)
            stats.update(
                {
                    f"{key}_median": med,
                    f"{key}_q1": q1,
                    f"{key}_q3": q3,
                    f"{key}_iqr": None if q1 is None else q3 - q1,
                }
            )
        rows.append(
            SummaryRow(
                planner=name,
                time_limit=tlim,
                budget=budget,
                runs=len(recs),
                solved=len(ok),
                success_rate=len(ok) / len(recs),
                seeds=tuple(r.seed for r in recs),
                **stats,
            )
        )
    return tuple(rows)


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


#: Columns of ``runs.csv``.
RUNS_COLUMNS = (
    "scenario",
    "planner",
    "time_limit",
    "budget",
    "run",
    "seed",
    "solved",
    "seconds",
    "iterations",
    "tree_size",
    "length",
    "optimal_length",
    "gap",
    "replay",
)
#: Columns of ``summary.csv``.
SUMMARY_COLUMNS = (
    "scenario",
    "planner",
    "time_limit",
    "budget",
    "runs",
    "solved",
    "success_rate",
    *(f"{k}_{s}" for k in ("time", "length", "gap") for s in ("median", "q1", "q3", "iqr")),
    "seeds",
)


def _csv(columns: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(v) for v in row])
    return buf.getvalue()


def _runs_csv(records: Sequence[RunRecord], sc: Scenario, optimal: float | None) -> str:
    return _csv(
        RUNS_COLUMNS,
        (
            (
                sc.name,
                r.planner,
                r.time_limit,
                r.budget,
                r.run,
                r.seed,
                r.solved,
                r.seconds,
                r.iterations,
                r.tree_size,
                r.length,
                optimal,
                r.gap,
                r.replay,
            )
            for r in records
        ),
    )


def _summary_csv(rows: Sequence[SummaryRow], sc: Scenario) -> str:
    def values(row: SummaryRow) -> list[object]:
        d = row.__dict__
        out: list[object] = [sc.name]
        for c in SUMMARY_COLUMNS[1:]:
            out.append(" ".join(map(str, d["seeds"])) if c == "seeds" else d[c])
        return out

    return _csv(SUMMARY_COLUMNS, (values(r) for r in rows))
