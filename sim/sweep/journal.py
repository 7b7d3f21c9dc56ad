"""A sweep's journal ``DIR/runs.jsonl``: one JSON line per finished run, appended with flush and
fsync, so a killed sweep loses at most the runs in flight; and the table rows built from it.

Examples
--------
>>> import tempfile
>>> read_journal(tempfile.mkdtemp())
[]
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from leadfollow.sim.sweep.tasks import METRIC_COLUMNS

__all__ = ["JOURNAL", "append_record", "read_journal", "repair_journal", "table_rows"]

#: The journal's file name.
JOURNAL = "runs.jsonl"


def repair_journal(path: Path) -> None:
    """Drop a partial last line (a write cut by a kill) so appends start on a fresh line."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)
            fh.flush()
            os.fsync(fh.fileno())


def read_journal(out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The recorded runs of ``out/runs.jsonl`` (first record of each run; a partial last line
    is ignored)."""
    path = Path(out) / JOURNAL
    if not path.exists():
        return []
    rows, seen = [], set()
    for line in path.read_text("utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if rec.get("run_id") in seen:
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
