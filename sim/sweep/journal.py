"""A sweep's journal ``DIR/runs.jsonl``: one JSON line per finished run, appended with flush and
fsync, so a killed sweep loses at most the runs in flight; and the table rows built from it.

Old journals
    Versions before this one journaled the runs in flight when the Dask scheduler went away,
    as failed rows whose ``error`` is ``"None"`` (a cancelled future has no exception) or the
    connection error itself. Those are not run results (:func:`is_lost`): :func:`read_journal`
    ignores them, so a resume reruns those runs, and :func:`repair_journal` drops them from the
    file.

Examples
--------
>>> import tempfile
>>> read_journal(tempfile.mkdtemp())
[]
>>> is_lost("None"), is_lost("CancelledError: lost"), is_lost("SimulationError: an agent jumped")
(True, True, False)
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from leadfollow.sim.sweep.tasks import METRIC_COLUMNS

__all__ = [
    "JOURNAL",
    "LOST_ERRORS",
    "append_record",
    "is_lost",
    "read_journal",
    "repair_journal",
    "table_rows",
]

#: The journal's file name.
JOURNAL = "runs.jsonl"


#: Exception types that mark a lost connection to a Dask cluster, not a run's own failure
#: (an ``error`` cell starts with one of them, then ``":"`` or nothing).
LOST_ERRORS = (
    "CancelledError",
    "FutureCancelledError",
    "FuturesCancelledError",
    "CommClosedError",
    "StreamClosedError",
    "ClosedClientError",
    "KilledWorker",
    "ConnectionResetError",
    "ConnectionRefusedError",
    "ConnectionAbortedError",
    "BrokenPipeError",
)


def is_lost(error: object) -> bool:
    """Whether a journaled ``error`` cell marks a lost connection (or is ``"None"``, as
    journaled for cancelled futures before): such a row is not a run result."""
    if not isinstance(error, str):
        return False
    head = error.split(":", 1)[0].strip()
    return error.strip() == "None" or head in LOST_ERRORS


def repair_journal(path: Path) -> int:
    """Drop a partial last line (a write cut by a kill) so appends start on a fresh line, and
    the rows of runs cut off by a lost connection (:func:`is_lost`), so they run again.

    Returns
    -------
    int
        How many such rows were dropped (the file is rewritten atomically when any are).
    """
    if not path.exists():
        return 0
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
        with open(path, "r+b") as fh:
            fh.truncate(len(data))
            fh.flush()
            os.fsync(fh.fileno())
    keep, dropped = [], 0
    for line in data.decode("utf-8").splitlines(keepends=True):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            keep.append(line)
            continue
        if isinstance(rec, dict) and is_lost(rec.get("error")):
            dropped += 1
        else:
            keep.append(line)
    if dropped:
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("".join(keep))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    return dropped


def read_journal(out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The recorded runs of ``out/runs.jsonl`` (first record of each run; a partial last line
    and the rows of runs cut off by a lost connection, :func:`is_lost`, are ignored)."""
    path = Path(out) / JOURNAL
    if not path.exists():
        return []
    rows, seen = [], set()
    for line in path.read_text("utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if rec.get("run_id") in seen or is_lost(rec.get("error")):
            continue
        seen.add(rec.get("run_id"))
        rows.append(rec)
    return rows


def table_rows(
    records: Sequence[Mapping[str, Any]], keys: Sequence[str], order: Mapping[str, int]
) -> list[dict[str, Any]]:
    """Flatten journal records into table rows (swept keys first), in grid order (``order``:
    run id -> grid index; records of other runs go last, in journal order)."""
    pos = {id(r): i for i, r in enumerate(records)}
    ranked = sorted(
        records, key=lambda r: (order.get(r["run_id"], len(order) + pos[id(r)]), pos[id(r)])
    )
    rows = []
    for rec in ranked:
        row = {k: rec["values"].get(k) for k in keys}
        row.update({c: rec.get(c) for c in METRIC_COLUMNS})
        rows.append(row)
    return rows


def append_record(fh: Any, record: Mapping[str, Any]) -> None:
    """Append one record to an open journal: one JSON line, flushed and fsynced."""
    fh.write(json.dumps(record, allow_nan=False) + "\n")
    fh.flush()
    os.fsync(fh.fileno())
