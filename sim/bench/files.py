"""A benchmark's files besides the log: ``runs.csv``, ``summary.csv`` (the shared table writer
of :mod:`leadfollow.sim.table`) and ``benchmark.db``, all written atomically.

``runs.csv``
    One row per run (:data:`RUNS_COLUMNS`), with the ``leadfollow plan`` command that replays
    it.
``summary.csv``
    One row per planner and budget (:data:`SUMMARY_COLUMNS`): runs, success rate, median,
    quartiles and interquartile range of time, length and gap, and the seeds.
``benchmark.db``
    The log converted by OMPL's own code
    (:func:`leadfollow.planner.benchmark.database.log_to_database`).

Examples
--------
>>> SUMMARY_COLUMNS[:4]
('scenario', 'planner', 'time_limit', 'budget')
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from leadfollow.planner.benchmark.database import log_to_database
from leadfollow.sim.bench.records import RunRecord, SummaryRow
from leadfollow.sim.outputs import atomic_path
from leadfollow.sim.table import write_table

__all__ = [
    "RUNS_COLUMNS",
    "SUMMARY_COLUMNS",
    "write_database",
    "write_runs_csv",
    "write_summary_csv",
]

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


def write_runs_csv(
    path: str | os.PathLike[str],
    records: Sequence[RunRecord],
    scenario: str,
    optimal: float | None,
) -> Path:
    """``runs.csv``: one row per record, in the given order."""
    rows = (
        (
            scenario,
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
    )
    return write_table(path, RUNS_COLUMNS, rows)


def write_summary_csv(
    path: str | os.PathLike[str], rows: Sequence[SummaryRow], scenario: str
) -> Path:
    """``summary.csv``: one row per summary row; ``seeds`` space-separated."""

    def values(row: SummaryRow) -> dict[str, object]:
        d: dict[str, object] = dict(row.__dict__, scenario=scenario)
        d["seeds"] = " ".join(map(str, row.seeds))
        return d

    return write_table(path, SUMMARY_COLUMNS, (values(r) for r in rows))


def write_database(log: str | os.PathLike[str], db: str | os.PathLike[str]) -> Path:
    """``benchmark.db`` from ``benchmark.log``, atomically (a fresh database replaces ``db``).

    Examples
    --------
    >>> write_database("out/benchmark.log", "out/benchmark.db")  # doctest: +SKIP
    PosixPath('out/benchmark.db')
    """
    target = Path(db)
    with atomic_path(target, suffix=".db") as tmp:
        log_to_database(log, tmp)
    return target
