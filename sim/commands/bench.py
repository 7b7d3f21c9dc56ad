"""``leadfollow bench SCENARIO``: benchmark leader planners (OMPL's Benchmark, Planner Arena
database, gap to the exact optimum, figures). See :mod:`leadfollow.sim.bench`; the figures are
:mod:`leadfollow.sim.figures.bench`.

Examples
--------
>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers()
>>> register(sub)
>>> args = sub.choices["bench"].parse_args(["paper", "--runs", "3"])
>>> args.runs, args.iterations, args.json
(3, None, False)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from leadfollow.planner.registry import planner_names
from leadfollow.sim.bench.driver import run_benchmark
from leadfollow.sim.bench.inputs import (
    DEFAULT_ITERATION_PLANNERS,
    DEFAULT_TIME_LIMIT,
    DEFAULT_TIME_PLANNERS,
    PAPER_ITERATIONS,
    parse_budgets,
    parse_planners,
)
from leadfollow.sim.bench.records import BenchmarkResult
from leadfollow.sim.commands.common import (
    add_json_argument,
    add_scenario_argument,
    load_from_args,
    nonneg_int,
    positive_float,
    positive_int,
    print_json,
)
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.limits import MAX_ITERATIONS, MAX_TIME_LIMIT
from leadfollow.sim.outputs import safe_label

__all__ = ["bench_summary", "register"]


def _budget_list(text: str) -> tuple[int, ...]:
    expected = (
        f"comma-separated distinct positive integers, each at most {MAX_ITERATIONS} "
        "(MAX_ITERATIONS)"
    )
    try:
        budgets = parse_budgets(text)
    except ScenarioError:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected {expected}") from None
    if max(budgets) > MAX_ITERATIONS:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected {expected}")
    return budgets


#: Runs per planner and budget (``--runs``).
MAX_RUNS = 100_000


def _runs(text: str) -> int:
    runs = positive_int(text)
    if runs > MAX_RUNS:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected at most {MAX_RUNS} runs")
    return runs


def _time_limit(text: str) -> float:
    seconds = positive_float(text)
    if seconds > MAX_TIME_LIMIT:
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected at most {MAX_TIME_LIMIT:g} seconds (MAX_TIME_LIMIT)"
        )
    return seconds


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``bench``."""
    p = sub.add_parser(
        "bench",
        help="benchmark planners: OMPL Benchmark log, Planner Arena database, optimality gap",
        description="Benchmark leader planners on a scenario. With --time-limit (the default, "
        f"{DEFAULT_TIME_LIMIT:g} s) every run goes through OMPL's Benchmark with our validity "
        "checker and exact motion validator, recording OMPL's run and progress properties; "
        "with --iterations it runs the paper's sweep (RRT* at 1000,2000,3000,5000 iterations). "
        "Writes DIR/benchmark.log (OMPL's log format), DIR/benchmark.db (OMPL's "
        "log-to-SQLite conversion, opens in Planner Arena), DIR/summary.csv, DIR/runs.csv and "
        "figures. Run r of planner p uses seed SEED + 1000 * (p's index in the registry) + r; "
        "runs.csv has the `leadfollow plan` command that replays each run. Ctrl-C keeps the "
        "completed runs.",
    )
    add_scenario_argument(p)
    p.add_argument(
        "--planners",
        metavar="LIST",
        help="comma-separated planners, from "
        + ", ".join(planner_names())
        + " (default: "
        + ",".join(DEFAULT_TIME_PLANNERS)
        + " with a time limit, "
        + ",".join(DEFAULT_ITERATION_PLANNERS)
        + " with --iterations)",
    )
    p.add_argument(
        "--runs",
        type=_runs,
        default=5,
        metavar="R",
        help=f"runs per planner (at most {MAX_RUNS})",
    )
    budget = p.add_mutually_exclusive_group()
    budget.add_argument(
        "--time-limit",
        type=_time_limit,
        metavar="S",
        help=f"seconds per run, through OMPL's Benchmark (default {DEFAULT_TIME_LIMIT:g})",
    )
    budget.add_argument(
        "--iterations",
        type=_budget_list,
        metavar="N[,N...]",
        help="iteration budgets instead of a time limit; the paper's sweep is "
        + ",".join(map(str, PAPER_ITERATIONS)),
    )
    p.add_argument("--seed", type=nonneg_int, default=1, metavar="S", help="base seed")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (default: out/bench/<scenario name>, made a safe file name)",
    )
    p.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    add_json_argument(p)
    p.set_defaults(func=_run)


def bench_summary(
    result: BenchmarkResult,
    figures: dict[str, Path] | None = None,
    figure_seconds: float | None = None,
) -> dict:
    """The JSON object of ``bench --json``; ``figures`` are the figure files the command drew
    (in ``files``), in ``figure_seconds`` (``timings["figures"]``)."""
    files = {**result.files, **(figures or {})}
    timings = dict(result.timings)
    if figure_seconds is not None:
        timings["figures"] = figure_seconds
    return {
        "scenario": result.scenario,
        "mode": result.mode,
        "planners": list(result.planners),
        "runs_per_budget": result.runs_per_budget,
        "time_limit": result.time_limit if result.mode == "time" else None,
        "iterations": list(result.budgets) if result.budgets else None,
        "seed": result.seed,
        "optimal_length": result.optimal_length,
        "interrupted": result.interrupted,
        "completed_runs": len(result.runs),
        "expected_runs": result.expected_runs,
        "wall_seconds": result.wall_seconds,
        "solve_seconds": result.solve_seconds,
        "timings": timings,
        "summary": [dict(row.__dict__, seeds=list(row.seeds)) for row in result.summary],
        "runs": [
            {
                "planner": r.planner,
                "time_limit": r.time_limit if r.time_limit else None,
                "budget": r.budget or None,
                "run": r.run,
                "seed": r.seed,
                "solved": r.solved,
                "seconds": r.seconds,
                "wall_seconds": r.wall_seconds,
                "wall_parts": dict(r.wall_parts),
                "iterations": r.iterations,
                "tree_size": r.tree_size,
                "length": r.length,
                "gap": r.gap,
                "replay": r.replay,
            }
            for r in result.runs
        ],
        "files": {k: str(v) for k, v in files.items()},
    }


def _fmt(v: float | None, spec: str, scale: float = 1.0) -> str:
    return "-" if v is None else format(scale * v, spec)


def _print_table(result: BenchmarkResult, figures: dict[str, Path]) -> None:
    opt = (
        f"exact optimum {result.optimal_length:.3f}"
        if result.optimal_length is not None
        else "no exact optimum"
    )
    how = (
        f"{result.time_limit:g} s per run (OMPL Benchmark)"
        if result.mode == "time"
        else "iteration budgets " + ",".join(map(str, result.budgets))
    )
    print(
        f"bench        {result.scenario}: {len(result.planners)} planner(s) x "
        f"{result.runs_per_budget} runs, {how}; {opt}"
    )
    head = (
        f"{'planner':<18}{'budget':>17}{'solved':>8}  {'time s (median, IQR)':<22}"
        f"{'length (median)':>16}  {'gap % (median, IQR)':<20}"
    )
    print(head)
    for row in result.summary:
        t = f"{_fmt(row.time_median, '.3f')} [{_fmt(row.time_iqr, '.3f')}]"
        g = f"{_fmt(row.gap_median, '.2f', 100)} [{_fmt(row.gap_iqr, '.2f', 100)}]"
        print(
            f"{row.planner:<18}{row.budget_label:>17}{f'{row.solved}/{row.runs}':>8}  {t:<22}"
            f"{_fmt(row.length_median, '.3f'):>16}  {g:<20}"
        )
    print(
        f"time         {result.wall_seconds:.1f} s wall, {result.solve_seconds:.1f} s in the "
        "planners' solve"
    )
    if result.files:
        out = result.files["log"].parent
        names = ", ".join(p.name for p in [*result.files.values(), *figures.values()])
        print(f"wrote        {out}/: {names}")
    replay = next((r.replay for r in result.runs if r.replay), None)
    if replay:
        print(f"replay       {replay}  (run 0; every run in runs.csv)")


def _run(args: argparse.Namespace) -> int:
    sc = load_from_args(args)
    planners = parse_planners(args.planners) if args.planners is not None else None
    out = args.out if args.out is not None else f"out/bench/{safe_label(sc.name)}"
    show = not args.json and sys.stdout.isatty()
    result = run_benchmark(
        sc,
        planners=planners,
        runs=args.runs,
        time_limit=args.time_limit,
        iterations=args.iterations,
        seed=args.seed,
        out=out,
        progress=show,
    )
    figures: dict[str, Path] = {}
    figure_seconds = None
    if not args.no_figures and result.runs:
        from leadfollow.sim.figures.bench import save_bench_figures

        t0 = time.perf_counter()
        figures = save_bench_figures(result, out)
        figure_seconds = time.perf_counter() - t0
    if args.json:
        print_json(bench_summary(result, figures, figure_seconds))
    else:
        _print_table(result, figures)
    if result.interrupted:
        print(
            f"leadfollow bench: interrupted after {len(result.runs)} of {result.expected_runs} "
            f"runs; the files in {out} hold the completed runs",
            file=sys.stderr,
        )
        return 130
    return 0
