"""The shared table writer (leadfollow.sim.table): one cell format for every CSV, typed Parquet,
atomic writes."""

from __future__ import annotations

import csv
import math

import pytest
from leadfollow.sim.table import cell, csv_text, write_table

CELLS = [
    (None, ""),
    (True, "1"),
    (False, "0"),
    (3, "3"),
    (0.1, "0.1"),
    (1e-300, "1e-300"),
    (math.nan, ""),
    (math.inf, ""),
    ("a,b", "a,b"),
    ([[0, 0], [8, 8]], "[[0, 0], [8, 8]]"),
    ({"k": 1}, '{"k": 1}'),
]


@pytest.mark.parametrize(("value", "text"), CELLS)
def test_cell(value, text):
    assert cell(value) == text


def test_float_cells_round_trip():
    values = [0.1 + 0.2, 1 / 3, 2.0**-1074, 1.7976931348623157e308]
    assert [float(cell(v)) for v in values] == values


def test_csv_rows_by_name_or_position(tmp_path):
    rows = [{"a": 1, "b": "x,y"}, (2, None), {"b": True}]
    path = write_table(tmp_path / "t.csv", ["a", "b"], rows)
    with open(path, newline="") as fh:
        got = list(csv.DictReader(fh))
    assert got == [{"a": "1", "b": "x,y"}, {"a": "2", "b": ""}, {"a": "", "b": "1"}]
    assert path.read_text() == csv_text(["a", "b"], rows)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left


def test_row_of_the_wrong_length():
    with pytest.raises(ValueError, match="a row of 1 values for 2 columns"):
        csv_text(["a", "b"], [(1,)])


def test_parquet_types(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow not installed")
    rows = [
        {"i": 1, "f": 1, "b": True, "s": "x", "l": [1, 2], "t": 3},
        {"i": None, "f": 2.5, "b": None, "s": None, "l": None, "t": None},
    ]
    path = write_table(tmp_path / "t.parquet", list(rows[0]), rows, types={"t": "float"})
    table = pq.read_table(path)
    kinds = {f.name: str(f.type) for f in table.schema}
    assert kinds == {
        "i": "int64",
        "f": "double",
        "b": "bool",
        "s": "string",
        "l": "string",
        "t": "double",
    }
    assert table.to_pylist() == [
        {"i": 1, "f": 1.0, "b": True, "s": "x", "l": "[1, 2]", "t": 3.0},
        {"i": None, "f": 2.5, "b": None, "s": None, "l": None, "t": None},
    ]
