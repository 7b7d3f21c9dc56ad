"""``run_sweep``: run every run of a sweep not yet recorded in its directory, and write the
table.

Output
    ``DIR/runs.jsonl`` is the journal (:mod:`leadfollow.sim.sweep.journal`). Rerunning the same
    sweep into the same directory skips recorded runs (a grid extended with more values or
    seeds runs only the new ones). ``DIR/runs.parquet`` / ``runs.csv`` is rebuilt from the
    journal atomically at the end (and on interruption) by the shared table writer
    (:mod:`leadfollow.sim.table`). ``DIR/sweep.json`` records the base scenario and the swept
    keys (:mod:`leadfollow.sim.sweep.outdir`). It draws no figure: ``leadfollow sweep`` does.
Dask
    With a scheduler, the loggers of ``distributed`` and ``dask`` write to ``DIR/sweep.log``
    for the call (:func:`dask_logs`), never to stderr. A lost scheduler (a cancelled future, a
    closed client, no answer to a ping within two heartbeats) aborts the sweep with a
    :class:`~leadfollow.sim.errors.SimulationError` naming the scheduler and how many runs are
    recorded; the runs in flight are not journaled, so rerunning the same command resumes.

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
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.outputs import ensure_output_dir, jsonable
from leadfollow.sim.sweep.executors import (
    DASK_HINT,
    SchedulerLost,
    default_workers,
    have_dask,
    make_backend,
)
from leadfollow.sim.sweep.grid import RunSpec, Sweep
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

__all__ = ["LOG", "SweepReport", "dask_logs", "route_dask_logs", "run_sweep"]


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
    threads: int | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    parquet: bool | None = None,
) -> SweepReport:
    """Run every run of ``sweep`` not yet recorded in ``out``; write the table.

    Parameters
    ----------
    sweep, out : Sweep, path
        What to run (:func:`leadfollow.build_sweep`); the output directory (created).
    workers, threads : int, optional
        Local pool or LocalCluster size (default: the CPUs available; not with an address),
        and each local worker's numba threads (default 1: no oversubscription).
    scheduler : str, optional
        None (local pool), ``"local"`` (a LocalCluster) or a Dask scheduler address.
    connect_timeout : float
        Seconds to reach a scheduler (and to find a worker on it).
    progress, log, parquet
        A tqdm bar on stderr; a callable receiving one-line status messages; force Parquet
        (True) or CSV (False), default Parquet when pyarrow imports.

    Returns
    -------
    SweepReport
        Counts, timings and the table's path.

    Raises
    ------
    ScenarioError
        Unusable ``out``, Dask missing, the scheduler unreachable: all before any run.
    SimulationError
        A local worker died, or the Dask scheduler went away (the journal keeps what
        finished; rerun to resume).

    Examples
    --------
    >>> import tempfile
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> from leadfollow.sim.sweep.grid import build_sweep
    >>> fast = {"sim.duration": 0.2, "planner.iterations": 1500}
    >>> sc = with_overrides(load_scenario("paper"), fast)
    >>> rep = run_sweep(build_sweep(sc, ["control.k=1,1.5"]), tempfile.mkdtemp(), workers=1)
    >>> rep.n_runs, rep.ran, rep.failed, rep.n_plans_made, rep.table.name[:5]
    (2, 2, 0, 1, 'runs.')
    """
    wall0 = time.perf_counter()
    workers, out_dir = _check_options(workers, scheduler), ensure_output_dir(out)
    with exclusive(out_dir):
        run = _Run(sweep, out_dir, log or (lambda _msg: None), progress, _check_threads(threads))
        run.execute_logged(scheduler, workers, connect_timeout, parquet)
        table = _rebuild(sweep, out_dir, parquet)
    return run.report(table, time.perf_counter() - wall0)


def _check_threads(threads: int | None) -> int:
    """The local workers' thread count: 1 by default, else 1..NUMBA_NUM_THREADS."""
    from leadfollow.consensus.jit import check_threads

    return 1 if threads is None else check_threads(threads)


def _check_options(workers: int | None, scheduler: str | None) -> int:
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ScenarioError("--workers", workers, "an integer >= 1")
    if scheduler is not None and not have_dask():
        raise ScenarioError("--scheduler", scheduler, DASK_HINT)
    return workers


#: The log file of a sweep on Dask (the ``distributed`` and ``dask`` loggers).
LOG = "sweep.log"

_DASK_LOGGERS = ("distributed", "dask", "tornado", "bokeh")


class _Counter(logging.Handler):
    """Counts the WARNING-or-worse records (the one-line summary)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.warnings = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.warnings += 1


def route_dask_logs(path: Path) -> _Counter:
    """Send the ``distributed``, ``dask`` (and ``tornado``, ``bokeh``) loggers to ``path``
    (appended) instead of stderr, for good; returns a counter of their warnings. The CLI
    does this for its whole process, since a closing Dask client may still log after
    :func:`run_sweep` returns."""
    fh = logging.FileHandler(path, encoding="utf-8", delay=True)
    fh.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    counter = _Counter()
    for name in _DASK_LOGGERS:
        lg = logging.getLogger(name)
        lg.handlers[:] = [fh, counter]
        lg.propagate = False
        if lg.level == logging.NOTSET or lg.level > logging.INFO:
            lg.setLevel(logging.INFO)
    for lg in _dask_children():  # distributed gives e.g. distributed.client its own handler
        lg.handlers[:] = []
        lg.propagate = True
    return counter


def _dask_loggers() -> list[logging.Logger]:
    """The top-level Dask loggers and every existing logger below them."""
    return [logging.getLogger(name) for name in _DASK_LOGGERS] + _dask_children()


def _dask_children() -> list[logging.Logger]:
    prefixes = tuple(f"{name}." for name in _DASK_LOGGERS)
    return [
        lg
        for name, lg in list(logging.root.manager.loggerDict.items())
        if name.startswith(prefixes) and isinstance(lg, logging.Logger)
    ]


@contextlib.contextmanager
def dask_logs(path: Path) -> Iterator[_Counter]:
    """:func:`route_dask_logs` for the block; the loggers' handlers, levels and propagation
    are restored afterwards."""
    saved = [(lg, lg.handlers[:], lg.level, lg.propagate) for lg in _dask_loggers()]
    counter = route_dask_logs(path)
    try:
        yield counter
    finally:
        for lg, handlers, level, propagate in saved:
            for h in lg.handlers:
                if h not in handlers:
                    h.close()
            lg.handlers[:] = handlers
            lg.setLevel(level)
            lg.propagate = propagate


class _Run:
    """One call's runs: the journal, the counters, the progress bar and the phases."""

    def __init__(
        self, sweep: Sweep, out: Path, say: Callable[[str], None], bar: bool, threads: int = 1
    ) -> None:
        self.sweep, self.out, self.say, self.want_bar = sweep, out, say, bar
        check_out(sweep, out, write=False)
        done_ids = {r["run_id"] for r in read_journal(out)}
        self.todo = [r for r in sweep.runs if r.run_id not in done_ids]
        self.skipped = sweep.n_runs - len(self.todo)
        self.executor, self.n_workers = "none (nothing to run)", 0
        self.startup = self.run_seconds = 0.0
        self.ran = self.made = self.failed_now = 0
        self.bar: Any = None
        self.plans: dict[str, Any] = {}
        self.threads = threads  #: each local worker's numba threads

    def execute_logged(
        self, scheduler: str | None, workers: int, timeout: float, parquet: bool | None
    ) -> None:
        """:meth:`execute`, with Dask's loggers sent to ``out/sweep.log`` (a scheduler)."""
        if scheduler is None:
            self.execute(None, workers, timeout, parquet)
            return
        with dask_logs(self.out / LOG) as counter:
            self.execute(scheduler, workers, timeout, parquet)
        if counter.warnings:
            self.say(f"dask: {counter.warnings} warnings logged to {self.out / LOG}")

    def report(self, table: tuple[Path, int, int], seconds: float) -> SweepReport:
        """The :class:`SweepReport` of this call (``table``: :func:`_rebuild`'s result)."""
        path, n_rows, failed = table
        ran, run_s = self.ran, self.run_seconds
        return SweepReport(
            out=self.out,
            table=path,
            table_format=path.suffix.lstrip("."),
            rows=n_rows,
            n_runs=self.sweep.n_runs,
            skipped=self.skipped,
            ran=ran,
            failed=failed,
            executor=self.executor,
            workers=self.n_workers,
            plans=self.sweep.describe_plans(),
            n_plans_made=self.made,
            seconds=seconds,
            startup_seconds=self.startup,
            run_seconds=run_s,
            runs_per_second=ran / run_s if ran and run_s > 0 else math.nan,
        )

    def execute(
        self, scheduler: str | None, workers: int, timeout: float, parquet: bool | None
    ) -> None:
        """Start the backend (when anything is to run), repair the journal, plan and run."""
        t0 = time.perf_counter()
        backend = make_backend(scheduler, workers, timeout, self.threads) if self.todo else None
        try:
            check_out(self.sweep, self.out, write=True)
            dropped = repair_journal(self.out / JOURNAL)
        except BaseException:
            if backend is not None:
                backend.close(cancel=True)
            raise
        if dropped:
            self.say(
                f"journal: dropped {dropped} rows of runs cut off by a lost connection (error "
                "None or a connection error, written by an older version); they run again"
            )
        n, todo = self.sweep.n_runs, len(self.todo)
        self.say(f"runs: {n} ({self.skipped} already recorded in {self.out}, {todo} to run)")
        self.say(self.sweep.describe_plans())
        if backend is None:
            return
        self.executor, self.n_workers = backend.name, backend.workers
        self.say(f"executor: {self.executor}")
        interrupted = True
        try:
            backend.warm()
            self.startup = time.perf_counter() - t0
            self._plan(backend)
            self._runs(backend)
            interrupted = False
        except SchedulerLost as lost:
            logging.getLogger("distributed").error("sweep aborted: %s", lost.why)
            raise SimulationError(
                f"the Dask scheduler at {backend.address} went away after "
                f"{self.skipped + self.ran} of {n} runs; rerun the same command to resume"
            ) from None
        finally:
            if self.bar is not None:
                self.bar.close()
            backend.close(cancel=interrupted)
            if interrupted:
                with contextlib.suppress(Exception):
                    _rebuild(self.sweep, self.out, parquet)

    def _plan(self, backend: Any) -> None:
        """One leader path per planning input the runs to do need."""
        sweep = self.sweep
        base = sweep.base.to_dict()
        need = sorted({r.plan_key for r in self.todo}, key=list(sweep.plan_keys).index)

        def got_plan(pk: str, ok: bool, value: Any) -> None:
            self.plans[pk] = value if ok else None

        tasks = ((pk, (plan_task, base, sweep.plan_keys[pk])) for pk in need)
        backend.drive(tasks, got_plan, window=2 * backend.slots)
        self.made = sum(1 for v in self.plans.values() if v is not None)
        if self.made < len(need):
            self.say(
                f"plans: {len(need) - self.made} of {len(need)} failed; their runs plan "
                "themselves and record the error"
            )

    def _runs(self, backend: Any) -> None:
        """Every run to do; each result is journaled as it arrives."""
        sweep = self.sweep
        base = sweep.base.to_dict()
        if self.want_bar:
            from tqdm import tqdm

            self.bar = tqdm(total=len(self.todo), unit="run", desc="sweep", dynamic_ncols=True)
            self.bar.set_postfix(failed=0)
        by_id = {r.run_id: r for r in self.todo}
        t1 = time.perf_counter()
        with open(self.out / JOURNAL, "a", encoding="utf-8") as fh:

            def got_run(run_id: str, ok: bool, value: Any) -> None:
                self._record(fh, by_id[run_id], value if ok else _failed_row(value))

            tasks = (
                (r.run_id, (run_task, base, r.overrides(sweep), self.plans.get(r.plan_key)))
                for r in self.todo
            )
            backend.drive(tasks, got_run, window=2 * backend.slots)
        self.run_seconds = time.perf_counter() - t1

    def _record(self, fh: Any, spec: RunSpec, row: dict[str, Any]) -> None:
        rec = {
            "run_id": spec.run_id,
            "values": dict(zip(self.sweep.keys, spec.values, strict=True)),
            "seed": spec.seed,
            **{c: row.get(c) for c in METRIC_COLUMNS if c != "seed"},
        }
        append_record(fh, jsonable(rec))
        self.ran += 1
        self.failed_now += bool(rec["error"])
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(failed=self.failed_now, refresh=False)


def _failed_row(exc: Any) -> dict[str, Any]:
    """A task that raised outside the run itself (a pickling error): a failed row."""
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS if c != "seed"}
    row["arrived"] = False
    row["error"] = error_text(exc) if isinstance(exc, BaseException) else str(exc)
    return row
