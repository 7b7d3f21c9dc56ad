"""``run_sweep``: run every run of a sweep not yet recorded in its directory, and write the
table.

Output
    ``DIR/runs.jsonl`` is the journal (:mod:`leadfollow.sim.sweep.journal`). Rerunning the same
    sweep into the same directory skips recorded runs (a grid extended with more values or
    seeds runs only the new ones). ``DIR/runs.parquet`` / ``runs.csv`` is rebuilt from the
    journal atomically at the end (and on interruption) by the shared table writer
    (:mod:`leadfollow.sim.table`). ``DIR/sweep.json`` records the base scenario and the swept
    keys (:mod:`leadfollow.sim.sweep.outdir`). It draws no figure: ``leadfollow sweep`` does.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario, with_overrides
>>> from leadfollow.sim.sweep.grid import build_sweep
>>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.05})
>>> report = run_sweep(build_sweep(sc, ["control.k=1,2"]), "out/x")  # doctest: +SKIP
>>> report.rows  # doctest: +SKIP
2
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.outputs import ensure_output_dir, jsonable
from leadfollow.sim.sweep.executors import DASK_HINT, default_workers, have_dask, make_backend
from leadfollow.sim.sweep.grid import Sweep
from leadfollow.sim.sweep.journal import (
    JOURNAL,
    append_record,
    read_journal,
    repair_journal,
    table_rows,
)
from leadfollow.sim.sweep.outdir import check_out, exclusive
from leadfollow.sim.sweep.tasks import METRIC_COLUMNS, METRIC_TYPES, error_text, plan_task, run_task
from leadfollow.sim.table import have_pyarrow, write_table

__all__ = ["SweepReport", "run_sweep"]


@dataclass(frozen=True)
class SweepReport:
    """What :func:`leadfollow.run_sweep` did.

    Attributes
    ----------
    out : Path
    table : Path
        ``runs.parquet`` or ``runs.csv``.
    table_format : str
        ``"parquet"`` or ``"csv"``.
    rows : int
        Rows in the table (every run recorded in ``out``).
    n_runs : int
        Runs in this sweep's grid.
    skipped : int
        Of those, already recorded before this call.
    ran : int
        Runs finished by this call.
    failed : int
        Rows of this grid with an error.
    executor : str
    workers : int
    plans : str
        :meth:`Sweep.describe_plans() <leadfollow.Sweep.describe_plans>`.
    n_plans_made : int
        Leader paths planned by this call.
    seconds : float
        Wall time of the call.
    startup_seconds : float
        Of which starting the pool or cluster and importing the stack in every worker.
    run_seconds : float
        Of which the runs (after planning).
    runs_per_second : float
        ``ran / run_seconds`` (NaN when nothing ran).

    Examples
    --------
    >>> import dataclasses
    >>> [f.name for f in dataclasses.fields(SweepReport)][:4]
    ['out', 'table', 'table_format', 'rows']
    """

    out: Path
    table: Path
    table_format: str
    rows: int
    n_runs: int
    skipped: int
    ran: int
    failed: int
    executor: str
    workers: int
    plans: str
    n_plans_made: int
    seconds: float
    startup_seconds: float
    run_seconds: float
    runs_per_second: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            k: (str(v) if isinstance(v, Path) else v)
            for k, v in self.__dict__.items()
            if not k.startswith("_")
        }


def _rebuild(sweep: Sweep, out: Path, parquet: bool | None) -> tuple[Path, int, int]:
    records = read_journal(out)
    order = {r.run_id: r.index for r in sweep.runs}
    rows = table_rows(records, sweep.keys, order)
    use_parquet = have_pyarrow() if parquet is None else parquet
    name = "runs.parquet" if use_parquet else "runs.csv"
    path = write_table(out / name, sweep.columns(), rows, types=METRIC_TYPES)
    failed = sum(1 for r in records if r["run_id"] in order and r.get("error"))
    return path, len(rows), failed


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float = 3.0,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    parquet: bool | None = None,
) -> SweepReport:
    """Run every run of ``sweep`` not yet recorded in ``out``; write the table.

    Parameters
    ----------
    sweep : Sweep
        What to run (:func:`leadfollow.build_sweep`).
    out : path
        Output directory (created).
    workers : int, optional
        Local pool size, or the LocalCluster's worker count (default: the CPUs available).
        Ignored with a scheduler address (the cluster's threads are used).
    scheduler : str, optional
        None (local pool), ``"local"`` (a Dask LocalCluster) or a Dask scheduler address.
    connect_timeout : float
        Seconds to reach a scheduler (and to find a worker on it).
    progress : bool
        Show a tqdm bar on stderr.
    log : callable, optional
        Receives one-line status messages.
    parquet : bool, optional
        Force Parquet (True) or CSV (False); default Parquet when pyarrow imports.

    Returns
    -------
    SweepReport
        Counts, timings and the table's path; the rows themselves are in ``report.table``.

    Raises
    ------
    ScenarioError
        Unusable ``out`` (not writable, holding another sweep, in use), Dask missing, the
        scheduler unreachable: all before any run.
    SimulationError
        A local worker process died (the journal keeps what finished; rerun to resume).

    Examples
    --------
    >>> import tempfile
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> from leadfollow.sim.sweep.grid import build_sweep
    >>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.2,
    ...                                               "planner.iterations": 1500})
    >>> rep = run_sweep(build_sweep(sc, ["control.k=1,1.5"]), tempfile.mkdtemp(), workers=1)
    >>> rep.n_runs, rep.ran, rep.failed, rep.n_plans_made, rep.table.name[:5]
    (2, 2, 0, 1, 'runs.')
    """
    wall0 = time.perf_counter()
    say = log or (lambda _msg: None)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ScenarioError("--workers", workers, "an integer >= 1")
    if scheduler is not None and not have_dask():
        raise ScenarioError("--scheduler", scheduler, DASK_HINT)
    out_dir = ensure_output_dir(out)
    with exclusive(out_dir):
        check_out(sweep, out_dir, write=False)
        journal = out_dir / JOURNAL
        done_ids = {r["run_id"] for r in read_journal(out_dir)}
        todo = [r for r in sweep.runs if r.run_id not in done_ids]
        skipped = sweep.n_runs - len(todo)
        executor, n_workers = "none (nothing to run)", 0
        startup = run_seconds = 0.0
        ran = made = 0
        failed_now = 0
        t0 = time.perf_counter()
        backend = make_backend(scheduler, workers, connect_timeout) if todo else None
        try:
            check_out(sweep, out_dir, write=True)
            repair_journal(journal)
        except BaseException:
            if backend is not None:
                backend.close(cancel=True)
            raise
        say(f"runs: {sweep.n_runs} ({skipped} already recorded in {out_dir}, {len(todo)} to run)")
        say(sweep.describe_plans())
        if backend is not None:
            executor, n_workers = backend.name, backend.workers
            say(f"executor: {executor}")
            interrupted = True
            bar = None
            try:
                backend.warm()
                startup = time.perf_counter() - t0
                base = sweep.base.to_dict()
                need = sorted({r.plan_key for r in todo}, key=list(sweep.plan_keys).index)
                plans: dict[str, Any] = {}

                def got_plan(pk: str, ok: bool, value: Any) -> None:
                    plans[pk] = value if ok else None

                backend.drive(
                    ((pk, (plan_task, base, sweep.plan_keys[pk])) for pk in need),
                    got_plan,
                    window=2 * backend.slots,
                )
                made = sum(1 for v in plans.values() if v is not None)
                if made < len(need):
                    say(
                        f"plans: {len(need) - made} of {len(need)} failed; their runs plan "
                        "themselves and record the error"
                    )
                if progress:
                    from tqdm import tqdm

                    bar = tqdm(total=len(todo), unit="run", desc="sweep", dynamic_ncols=True)
                    bar.set_postfix(failed=0)
                by_id = {r.run_id: r for r in todo}
                t1 = time.perf_counter()
                with open(journal, "a", encoding="utf-8") as fh:

                    def got_run(run_id: str, ok: bool, value: Any) -> None:
                        nonlocal ran, failed_now
                        spec = by_id[run_id]
                        row = value if ok else _failed_row(value)
                        rec = {
                            "run_id": run_id,
                            "values": dict(zip(sweep.keys, spec.values, strict=True)),
                            "seed": spec.seed,
                            **{c: row.get(c) for c in METRIC_COLUMNS if c != "seed"},
                        }
                        append_record(fh, jsonable(rec))
                        ran += 1
                        failed_now += bool(rec["error"])
                        if bar is not None:
                            bar.update(1)
                            bar.set_postfix(failed=failed_now, refresh=False)

                    backend.drive(
                        (
                            (r.run_id, (run_task, base, r.overrides(sweep), plans.get(r.plan_key)))
                            for r in todo
                        ),
                        got_run,
                        window=2 * backend.slots,
                    )
                run_seconds = time.perf_counter() - t1
                interrupted = False
            finally:
                if bar is not None:
                    bar.close()
                backend.close(cancel=interrupted)
                if interrupted:
                    with contextlib.suppress(Exception):
                        _rebuild(sweep, out_dir, parquet)
        path, n_rows, failed = _rebuild(sweep, out_dir, parquet)
    return SweepReport(
        out=out_dir,
        table=path,
        table_format=path.suffix.lstrip("."),
        rows=n_rows,
        n_runs=sweep.n_runs,
        skipped=skipped,
        ran=ran,
        failed=failed,
        executor=executor,
        workers=n_workers,
        plans=sweep.describe_plans(),
        n_plans_made=made,
        seconds=time.perf_counter() - wall0,
        startup_seconds=startup,
        run_seconds=run_seconds,
        runs_per_second=ran / run_seconds if ran and run_seconds > 0 else math.nan,
    )


def _failed_row(exc: Any) -> dict[str, Any]:
    """A task that raised outside the run itself (a killed Dask worker, a pickling error)."""
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS if c != "seed"}
    row["arrived"] = False
    row["error"] = error_text(exc) if isinstance(exc, BaseException) else str(exc)
    return row
