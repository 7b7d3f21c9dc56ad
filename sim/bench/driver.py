"""``run_benchmark``: a planner benchmark of a scenario, from its inputs to its files.

It turns the scenario, planners, budgets and seeds into jobs
(:class:`leadfollow.planner.benchmark.job.BenchmarkJob`), runs them round-robin in the
benchmark worker process (:func:`leadfollow.planner.benchmark.client.run_worker`; run 0 of
every planner and budget, then run 1, ..., so an interrupted benchmark has about as many runs
of every planner), turns each plain record into a
:class:`~leadfollow.sim.bench.records.RunRecord` (the gap to the exact optimum and the
``leadfollow plan`` command that replays the run added), and rewrites the log and the CSVs
after every run, so an interruption keeps valid files. It draws no figures: the command does
(:mod:`leadfollow.sim.figures.bench`).

Examples
--------
>>> import tempfile
>>> from leadfollow.sim.figures.bench import save_bench_figures
>>> out = tempfile.mkdtemp()
>>> res = run_benchmark("paper", runs=1, iterations=[2000], out=out)
>>> res.mode, res.planners, res.budgets, len(res.runs), round(res.optimal_length, 2)
('iterations', ('rrtstar',), (2000,), 1, 72.02)
>>> r = res.runs[0]  # r.replay: the leadfollow plan command that reruns it
>>> r.seed, r.solved, round(r.gap, 3)
(6001, True, 0.15)
>>> sorted(res.files)
['db', 'log', 'runs_csv', 'summary_csv']

It draws no figures; ``leadfollow bench`` draws them from the result:

>>> sorted(save_bench_figures(res, out))
['boxplot', 'gap']
"""

from __future__ import annotations

import contextlib
import math
import os
import shlex
import socket
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from leadfollow.planner.benchmark.client import run_worker
from leadfollow.planner.benchmark.job import DEFAULT_MAX_MEMORY, BenchmarkJob, WorkerOptions
from leadfollow.planner.benchmark.log import STATUS_NAMES, cpu_info, format_log, ompl_version
from leadfollow.planner.errors import PlanningError
from leadfollow.planner.ompl_backend import PlanningProblem, log_level
from leadfollow.planner.optimal import optimality_gap, shortest_path
from leadfollow.planner.registry import planner_info
from leadfollow.sim.bench.files import write_database, write_runs_csv, write_summary_csv
from leadfollow.sim.bench.inputs import (
    DEFAULT_ITERATION_PLANNERS,
    DEFAULT_TIME_LIMIT,
    DEFAULT_TIME_PLANNERS,
    SEED_STRIDE,
    bench_seed,
    parse_budgets,
    parse_planners,
)
from leadfollow.sim.bench.records import BenchmarkResult, RunRecord, budget_label, group_records
from leadfollow.sim.bench.summary import summarise
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.outputs import ensure_output_dir, write_text
from leadfollow.sim.planning import planner_config, planning_problem
from leadfollow.sim.scenario import Scenario, load_scenario

__all__ = ["run_benchmark"]

#: Budget kinds whose count makes a time-budget run replayable with ``--iterations``.
_REPLAYABLE = frozenset({"iterations", "samples"})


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
) -> BenchmarkResult:
    """Benchmark planners on a scenario (the modes, files and seeds: :mod:`leadfollow.sim.bench`).

    Parameters
    ----------
    scenario : Scenario or str
        A scenario, a built-in name or a TOML path.
    planners : sequence of str or str, optional
        Registry names (``"a,b"`` accepted). Default:
        :data:`~leadfollow.sim.bench.inputs.DEFAULT_TIME_PLANNERS` in time-budget mode,
        :data:`~leadfollow.sim.bench.inputs.DEFAULT_ITERATION_PLANNERS` in iteration mode.
    runs : int
        Runs per planner (and per budget).
    time_limit : float, optional
        Seconds per run: time-budget mode with OMPL's Benchmark. The default mode, with
        :data:`~leadfollow.sim.bench.inputs.DEFAULT_TIME_LIMIT`, when ``iterations`` is not
        given either.
    iterations : sequence of int or str, optional
        Iteration budgets (iteration mode; exclusive with ``time_limit``).
    seed : int
        Base seed (see :func:`~leadfollow.sim.bench.inputs.bench_seed`).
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
    The module's example runs one; bad input is refused before anything runs:

    >>> run_benchmark("paper", time_limit=1.0, iterations=[300])
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: time_limit: got 1.0; expected no time limit ...
    """
    t_start = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    mode, budgets, limit, names = _modes(time_limit, iterations, planners)
    _check_sizes(runs, seed, progress_interval, max_memory)
    jobs = _jobs(sc, names, runs, limit, budgets, seed)
    out_dir = ensure_output_dir(out) if out is not None else None
    problem = planning_problem(sc)
    state = _State(
        sc=sc,
        mode=mode,
        planners=names,
        runs_per_budget=runs,
        time_limit=limit,
        budgets=budgets,
        seed=seed,
        optimal=_optimal_length(problem),
        out=out_dir,
        expected=len(jobs),
        started=datetime.now(),
        t0=t_start,
    )
    options = WorkerOptions(
        experiment=state.experiment_name,
        progress_interval=float(progress_interval),
        max_memory=float(max_memory),
        log_level=log_level(),
    )
    interrupted, failure = _drive(state, problem, jobs, options, progress, on_run)
    return _finish(state, interrupted, failure)


def _finish(state: _State, interrupted: bool, failure: str | None) -> BenchmarkResult:
    """The final files and the result; a worker failure raised (the files kept)."""
    t_files = time.perf_counter()
    files = state.finalise()
    state.timings["files"] = time.perf_counter() - t_files
    result = state.result(interrupted, files, time.perf_counter() - state.t0)
    if failure is not None:
        kept = f"; kept {len(result.runs)} completed runs in {state.out}" if state.out else ""
        raise PlanningError(f"benchmark worker failed: {failure}{kept}")
    return result


def _modes(
    time_limit: float | None,
    iterations: Sequence[int] | str | None,
    planners: Sequence[str] | str | None,
) -> tuple[str, tuple[int, ...], float, tuple[str, ...]]:
    """The mode (``"iterations"`` or ``"time"``), the iteration budgets, the time limit per run
    (0 in iteration mode) and the planners (the mode's default when None)."""
    if time_limit is not None and iterations is not None:
        raise ScenarioError("time_limit", time_limit, "no time limit together with iterations")
    budgets = tuple(parse_budgets(iterations)) if iterations is not None else ()
    mode = "iterations" if budgets else "time"
    if mode == "time":
        time_limit = DEFAULT_TIME_LIMIT if time_limit is None else time_limit
        if not (isinstance(time_limit, int | float) and math.isfinite(time_limit)) or (
            time_limit <= 0
        ):
            raise ScenarioError("time_limit", time_limit, "a positive number of seconds")
    default = DEFAULT_ITERATION_PLANNERS if budgets else DEFAULT_TIME_PLANNERS
    names = tuple(parse_planners(default if planners is None else planners))
    return mode, budgets, float(time_limit or 0.0), names


def _check_sizes(runs: int, seed: int, progress_interval: float, max_memory: float) -> None:
    if isinstance(runs, bool) or not isinstance(runs, int) or runs <= 0:
        raise ScenarioError("runs", runs, "a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError("seed", seed, "an integer >= 0")
    if not (math.isfinite(progress_interval) and progress_interval > 0):
        raise ScenarioError("progress_interval", progress_interval, "a positive number")
    if not (math.isfinite(max_memory) and max_memory > 0):
        raise ScenarioError("max_memory", max_memory, "a positive number of MB")


def _drive(
    state: _State,
    problem: PlanningProblem,
    jobs: list[BenchmarkJob],
    options: WorkerOptions,
    progress: bool,
    on_run: Callable[[RunRecord, int, int], None] | None,
) -> tuple[bool, str | None]:
    """Run the jobs in the worker process, recording each run as it completes (files
    rewritten); returns whether Ctrl-C interrupted it, and the worker's failure if any."""
    bar = _progress_bar(progress, len(jobs))
    interrupted = False
    failure: str | None = None
    try:
        t_spawn = time.perf_counter()
        t_runs = t_spawn
        messages = contextlib.closing(run_worker(problem, jobs, options))
        with messages as worker:  # closing it kills the worker, however the loop ends
            for kind, payload in worker:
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
    return interrupted, failure


def _jobs(
    sc: Scenario,
    names: Sequence[str],
    runs: int,
    time_limit: float,
    budgets: Sequence[int],
    seed: int,
) -> list[BenchmarkJob]:
    """Every run, round-robin (run r of every planner and budget before run r + 1)."""
    jobs: list[BenchmarkJob] = []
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
                jobs.append(BenchmarkJob(len(jobs), name, r, s, cfg, time_limit, n))
    return jobs


def _optimal_length(problem: PlanningProblem) -> float | None:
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


def _record(payload: Mapping[str, Any], job: BenchmarkJob, state: _State) -> RunRecord:
    """A worker's plain record as a :class:`RunRecord` (gap and replay command added)."""
    length = payload["length"]
    solved = length is not None
    gap = None
    if solved and state.optimal:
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
            f"--seed {job.seed} --iterations {int(n_replay)} --time-limit 0 --no-simplify "
            "--restarts 1"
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
            "ompl_version": self.info.get("ompl_version", ompl_version()),
            "experiment": self.experiment_name,
            "properties": props,
            "host": self.info.get("host") or socket.gethostname(),
            "start": self.started.isoformat(sep=" ", timespec="seconds"),
            "setup": setup,
            "cpu": self.info.get("cpu") or self.info.setdefault("cpu", cpu_info()),
            "seed": self.seed,
            "time_limit": self.time_limit,
            "max_memory": DEFAULT_MAX_MEMORY,
            "runs": self.runs_per_budget,
            "total": time.perf_counter() - self.t0,
            "status_names": self.info.get("status_names", STATUS_NAMES),
        }

    def write_incremental(self) -> None:
        """Log and CSVs of the completed runs (so an interruption keeps valid files)."""
        if self.out is None:
            return
        write_text(self.out / "benchmark.log", format_log(self.header(), self.blocks()))
        rows = summarise(self.records, self.planners)
        write_runs_csv(self.out / "runs.csv", self.records, self.sc.name, self.optimal)
        write_summary_csv(self.out / "summary.csv", rows, self.sc.name)

    def blocks(self) -> list[dict[str, Any]]:
        blocks = []
        for name, tlim, budget, recs in group_records(self.records, self.planners):
            if budget:
                ompl_name = f"{recs[0].ompl_name}_{budget}"
                common = _config_common(self.sc, name, budget)
            else:
                ompl_name = recs[0].ompl_name
                common = dict(self.common.get(name, {}))
            common["leadfollow.planner"] = name
            common["leadfollow.budget"] = budget_label(name, tlim, budget)
            blocks.append({"name": ompl_name, "common": common, "runs": recs})
        return blocks

    def finalise(self) -> dict[str, Path]:
        if self.out is None:
            return {}
        self.write_incremental()
        files = {
            "log": self.out / "benchmark.log",
            "db": self.out / "benchmark.db",
            "runs_csv": self.out / "runs.csv",
            "summary_csv": self.out / "summary.csv",
        }
        write_database(files["log"], files["db"])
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
