"""Streamed trajectories: ``.npy`` chunks on disk round-trip, memory stays at one chunk, an
interrupted run leaves nothing half-written."""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.sim.cli import main
from leadfollow.sim.recording import NpyStream, Recorder, recorded_rows
from leadfollow.sim.results import load_results
from leadfollow.sim.scenario import with_overrides
from leadfollow.sim.simulate import simulate


def _fill(rec: Recorder, rows: int, n: int, d: int, nc: int) -> np.ndarray:
    rng = np.random.default_rng(rows * 100 + n)
    pos = rng.normal(size=(rows, n + 1, d))
    for r in range(rows):
        z = np.full((n, d, nc), float(r))
        rec.add(0.1 * r, SimpleNamespace(x0=pos[r, 0], x=pos[r, 1:], z=z), r, (r, 1, 2), 1.0, 2.0)
    return pos


@settings(max_examples=25)
@given(
    rows=st.integers(1, 40),
    n=st.integers(1, 5),
    d=st.sampled_from([2, 3]),
    nc=st.integers(1, 3),
    chunk=st.integers(1, 50),
)
def test_streamed_equals_in_memory(tmp_path_factory, rows, n, d, nc, chunk):
    disk = Recorder(rows, n, d, nc, directory=tmp_path_factory.mktemp("rec"), chunk_rows=chunk)
    mem = Recorder(rows, n, d, nc)
    expected = _fill(disk, rows, n, d, nc)
    _fill(mem, rows, n, d, nc)
    a, b = disk.finish(), mem.finish()
    assert set(a.files) == {"positions", "controller_states"} and not b.files
    assert isinstance(a.arrays["positions"], np.memmap)
    np.testing.assert_array_equal(a.arrays["positions"], expected)
    for key in b.arrays:
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key])


@pytest.mark.parametrize(
    ("steps", "every"), [(1, 1), (10, 1), (10, 3), (10, 10), (10, 11), (6000, 7)]
)
def test_recorded_rows_matches_the_loop(steps, every):
    rows = 1 + sum(1 for s in range(1, steps + 1) if s % every == 0)
    rows += 0 if steps % every == 0 else 1
    assert recorded_rows(steps, every) == rows


def test_incomplete_stream_is_refused_and_abort_removes_files(tmp_path):
    rec = Recorder(3, 2, 2, 1, directory=tmp_path, chunk_rows=1)
    _fill(rec, 2, 2, 2, 1)
    with pytest.raises(ValueError, match="recorded 2 rows of 3"):
        rec.finish()
    assert list(tmp_path.iterdir()) == []
    s = NpyStream(tmp_path / "x.npy", rows=2, row_shape=(2,))
    with pytest.raises(ValueError, match="does not fit"):
        s.write(np.zeros((3, 2)))
    s.abort()
    assert list(tmp_path.iterdir()) == []


def test_simulate_streams_and_the_cli_loads_back(paper, tmp_path, capsys):
    sc = with_overrides(paper, {"sim.duration": 1.0, "planner.iterations": 1500})
    streamed = simulate(sc, record_dir=tmp_path, record_every=3)
    memory = simulate(sc, record_every=3)
    np.testing.assert_array_equal(streamed.positions, memory.positions)
    np.testing.assert_array_equal(streamed.controller_states, memory.controller_states)
    assert streamed.positions.shape[0] == recorded_rows(100, 3) == len(memory.t)
    assert all(p.parent == tmp_path and p.name.startswith(".") for p in streamed.files.values())
    out = tmp_path / "run"
    argv = ["simulate", "paper", "--duration", "1", "--no-figures", "--json", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    run = load_results(out)
    assert run.positions.shape == (101, 5, 2)
    assert run.arrays["controller_states"].shape[:3] == (101, 4, 2)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    umask = os.umask(0)
    os.umask(umask)
    assert (out / "positions.npy").stat().st_mode & 0o777 == 0o666 & ~umask


def test_failed_run_leaves_no_temporaries(paper, tmp_path):
    sc = with_overrides(paper, {"sim.duration": 1.0, "planner.iterations": 1500})

    def boom(step, total):
        if step == 50:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(sc, record_dir=tmp_path, progress=boom)
    assert list(tmp_path.iterdir()) == []
