"""The one table writer of leadfollow's outputs: CSV, or Parquet when asked, written atomically.

``leadfollow bench`` writes ``runs.csv`` and ``summary.csv`` with it, ``leadfollow sweep``
``runs.parquet`` (or ``runs.csv`` without pyarrow).

Cells (CSV)
    ``None`` and non-finite floats are empty, booleans ``1`` / ``0``, floats their shortest
    round-trip text (``repr``), lists and dicts JSON, anything else ``str``.
Parquet
    One typed column per name: the given type (``"int"``, ``"float"``, ``"bool"``, ``"str"``),
    else inferred from the values (all booleans, all integers, all numbers, else strings);
    lists and dicts are JSON strings; ``None`` is null.

Examples
--------
>>> [cell(v) for v in (None, True, 0.1, float("nan"), [1, 2], "x")]
['', '1', '0.1', '', '[1, 2]', 'x']
>>> import tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "t.csv"
>>> write_table(path, ["a", "b"], [{"a": 1, "b": None}, (2.5, False)]).read_text()
'a,b\\n1,\\n2.5,0\\n'
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from leadfollow.sim.outputs import atomic_path, write_text

__all__ = ["cell", "csv_text", "have_pyarrow", "write_table"]

Row = Mapping[str, Any] | Sequence[Any]


def cell(value: Any) -> str:
    """A value as CSV text (see the module docstring)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return str(value)


def _values(row: Row, columns: Sequence[str]) -> list[Any]:
    if isinstance(row, Mapping):
        return [row.get(c) for c in columns]
    values = list(row)
    if len(values) != len(columns):
        raise ValueError(f"a row of {len(values)} values for {len(columns)} columns")
    return values


def csv_text(columns: Sequence[str], rows: Iterable[Row]) -> str:
    """The CSV text of a table: a header line, then one line per row (mappings by column
    name, or sequences in column order)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([cell(v) for v in _values(row, columns)])
    return buf.getvalue()


def have_pyarrow() -> bool:
    """Whether ``pyarrow`` imports (Parquet output)."""
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def _arrow_array(values: list[Any], kind: str | None) -> Any:
    import pyarrow as pa

    types = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
    if kind is None:
        present = [v for v in values if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            kind = "bool"
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            kind = "int"
        elif present and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in present
        ):
            kind = "float"
        else:
            kind = "str"
    if kind == "str":
        values = [
            None if v is None else json.dumps(v) if isinstance(v, list | tuple | dict) else str(v)
            for v in values
        ]
    return pa.array(values, type=types[kind])


def write_table(
    path: str | os.PathLike[str],
    columns: Sequence[str],
    rows: Iterable[Row],
    *,
    types: Mapping[str, str] | None = None,
) -> Path:
    """Write a table atomically: Parquet when ``path`` ends in ``.parquet``, else CSV.

    Parameters
    ----------
    path : path
        The file (its folder is created).
    columns : sequence of str
    rows : iterable of mapping or sequence
        Mappings by column name (a missing name is ``None``) or sequences in column order.
    types : mapping, optional
        Parquet column types by name (``"int"``, ``"float"``, ``"bool"``, ``"str"``); other
        columns are inferred.

    Returns
    -------
    Path
    """
    target = Path(path)
    if target.suffix != ".parquet":
        write_text(target, csv_text(columns, rows))
        return target
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = [_values(r, columns) for r in rows]
    kinds = dict(types or {})
    arrays = {c: _arrow_array([v[i] for v in data], kinds.get(c)) for i, c in enumerate(columns)}
    with atomic_path(target) as tmp:
        pq.write_table(pa.table(arrays) if columns else pa.table({}), tmp)
    return target
