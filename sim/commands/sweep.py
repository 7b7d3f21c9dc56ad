"""``leadfollow sweep SCENARIO --set KEY=VALUES ... [--seeds N]``: parameter sweeps and Monte
Carlo studies on a local process pool or a Dask cluster. See :mod:`leadfollow.sim.sweep`.

Examples
--------
>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers()
>>> register(sub)
>>> args = sub.choices["sweep"].parse_args(["paper", "--set", "control.k=0.1,0.2", "--seeds", "4"])
>>> args.sets, args.seeds
(['control.k=0.1,0.2'], 4)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from leadfollow.sim.commands.common import (
    add_json_argument,
    add_scenario_argument,
    add_threads_argument,
    load_from_args,
    positive_float,
    positive_int,
    print_json,
)
from leadfollow.sim.outputs import ensure_output_dir, safe_label, save_figure

if TYPE_CHECKING:
    from leadfollow.sim.sweep.driver import SweepReport
    from leadfollow.sim.sweep.grid import Sweep

__all__ = ["register"]


_THREADS = (
    "threads of each local worker's compiled loop (default 1: W workers use W CPUs, none "
    "oversubscribed); a Dask worker keeps its own numba setting"
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``sweep``."""
    p = sub.add_parser(
        "sweep",
        help="parameter sweeps and Monte Carlo studies (local processes or a Dask cluster)",
        description="Run the cartesian product of the --set values times the seeds, each a "
        "full simulation (runs with k outside the gain bound are simulated and record "
        "k/k*). The leader's path is planned once per distinct planning input and shared. "
        "Writes DIR/runs.jsonl (journal, one line per finished run), DIR/runs.parquet (or "
        "runs.csv without pyarrow) and DIR/sweep.png; rerunning the same command resumes.",
    )
    add_scenario_argument(p)
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUES",
        help="a scenario key and its values: start:stop:count (inclusive) or a,b,c; repeat "
        "for a cartesian product",
    )
    p.add_argument(
        "--seeds",
        type=positive_int,
        metavar="N",
        help="seeds 0..N-1 per combination (followers.seed; default: the scenario's seed)",
    )
    p.add_argument(
        "--plan",
        choices=("shared", "per-seed"),
        default="shared",
        help="shared: one leader path per distinct planning input (default); per-seed: the "
        "seed also sets planner.seed",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/sweep-NAME)")
    p.add_argument(
        "--workers",
        type=positive_int,
        metavar="W",
        help="local processes, or LocalCluster workers (default: the CPUs available)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on Dask: 'local' starts a LocalCluster, tcp://host:port uses a running "
        "scheduler (pip install 'leadfollow[dask]')",
    )
    p.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=3.0,
        metavar="S",
        help="seconds to reach the scheduler and find a worker on it (default 3)",
    )
    p.add_argument("--no-figure", action="store_true", help="do not draw DIR/sweep.png")
    add_threads_argument(p, help=_THREADS)
    add_json_argument(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from leadfollow.sim.sweep.driver import LOG, route_dask_logs, run_sweep
    from leadfollow.sim.sweep.grid import build_sweep

    if args.threads is not None:  # refused before any word on stdout
        from leadfollow.consensus.jit import check_threads

        check_threads(args.threads)
    base = load_from_args(args)
    sweep = build_sweep(base, args.sets, seeds=args.seeds, plan=args.plan)
    out = Path(args.out) if args.out else Path("out") / f"sweep-{safe_label(base.name)}"
    ensure_output_dir(out, "--out")  # before any word on stdout
    say = None if args.json else print
    if say:
        say(_describe(base.name, sweep))
    if args.scheduler is not None:
        # for the whole process: a closing Dask client may still log after run_sweep returns
        route_dask_logs(out / LOG)
    report = run_sweep(
        sweep,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        connect_timeout=args.connect_timeout,
        threads=args.threads,
        progress=sys.stderr.isatty() and not args.json,
        log=say,
    )
    figure = None if args.no_figure or not report.rows else _draw(report, sweep, base.name)
    if args.json:
        data = report.to_dict()
        data.update(
            scenario=base.name,
            keys=list(sweep.keys),
            seeds=len(sweep.seeds),
            seeded=sweep.seeded,
            plan_mode=sweep.plan,
            figure=str(figure) if figure else None,
        )
        print_json(data)
    else:
        _print_summary(report, figure)
    return 0


def _describe(name: str, sweep: Sweep) -> str:
    """The first line: the axes, the seeds, the number of runs."""
    axes = (
        ", ".join(
            f"{a.key}: {len(a.values)} values"
            if len(a.values) > 1
            else f"{a.key} = {a.values[0]!r}"
            for a in sweep.axes
        )
        or "no keys"
    )
    seeds = f"{len(sweep.seeds)} seeds" if sweep.seeded else f"seed {sweep.seeds[0]}"
    return f"sweep {name}: {axes}; {seeds}; {sweep.n_runs} runs"


def _draw(report: SweepReport, sweep: Sweep, name: str) -> Path:
    """``DIR/sweep.png`` from the journal."""
    from leadfollow.sim.figures.sweep import sweep_figure
    from leadfollow.sim.sweep.journal import read_journal, table_rows

    order = {r.run_id: r.index for r in sweep.runs}
    rows = table_rows(read_journal(report.out), sweep.keys, order)
    figure = report.out / "sweep.png"
    save_figure(
        sweep_figure(rows, sweep.keys, title=f"{name}: {report.rows} runs"), figure, dpi=110
    )
    return figure


def _print_summary(report: SweepReport, figure: Path | None) -> None:
    if report.ran:
        print(
            f"done: {report.ran} runs in {report.run_seconds:.1f} s "
            f"({report.runs_per_second:.2f} runs/s; start-up {report.startup_seconds:.1f} s, "
            f"total {report.seconds:.1f} s)"
        )
    ok = report.n_runs - report.failed
    print(f"results: {report.n_runs} runs of this sweep, {ok} ok, {report.failed} failed")
    fmt = "Parquet" if report.table_format == "parquet" else "CSV (pyarrow not installed)"
    print(f"wrote {report.table} ({report.rows} rows, {fmt})")
    if figure:
        print(f"wrote {figure}")
