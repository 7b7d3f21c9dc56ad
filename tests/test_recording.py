"""Streamed trajectories: ``.npy`` chunks on disk round-trip, memory stays at one chunk, an
interrupted run leaves nothing half-written."""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from leadfollow.sim import budget
from leadfollow.sim.budget import check_run
from leadfollow.sim.cli import main
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.recording import (
    AUTO_RECORD_BYTES,
    NpyStream,
    Recorder,
    auto_record_every,
    recorded_rows,
    row_bytes,
)
from leadfollow.sim.results import SERIES, SimulationResult, Summary, load_results
from leadfollow.sim.scenario import load_scenario, with_overrides
from leadfollow.sim.simulate import resolve_record_every, simulate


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


# -- the default stride ("auto") and the budget of a streamed run ----------------------------


@settings(max_examples=60)
@given(
    steps=st.integers(1, 10**6),
    n=st.integers(1, 200_000),
    d=st.sampled_from([2, 3]),
    nc=st.integers(0, 4),
)
def test_auto_stride_is_the_smallest_that_fits(steps, n, d, nc):
    """``auto`` records every step when it fits in AUTO_RECORD_BYTES, and otherwise the
    smallest stride that fits (unless even t = 0 and the last row overflow it)."""
    k = auto_record_every(steps, n, d, nc)
    row = row_bytes(n, d, nc)
    assert 1 <= k <= max(steps, 1)
    if recorded_rows(steps, k) * row > AUTO_RECORD_BYTES:  # only when nothing fits
        assert recorded_rows(steps, steps) * row > AUTO_RECORD_BYTES or k == steps
    if k > 1:
        assert recorded_rows(steps, k - 1) * row > AUTO_RECORD_BYTES


def test_auto_stride_of_the_builtins():
    """The paper run keeps every step; the swarms are thinned to ~256 MiB; the stride is in
    the summary."""
    assert resolve_record_every("auto", load_scenario("paper")) == 1
    swarm = load_scenario("swarm")  # 15 000 steps of 1 000 followers: 720 MB every step
    k = resolve_record_every("auto", swarm)
    n, d = swarm.followers.count, swarm.dim
    steps = round(swarm.sim.duration / swarm.sim.dt)
    assert k == 3 and recorded_rows(steps, k) * row_bytes(n, d, 2) <= AUTO_RECORD_BYTES
    assert recorded_rows(steps, k - 1) * row_bytes(n, d, 2) > AUTO_RECORD_BYTES
    sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.5, "planner.iterations": 1500})
    assert simulate(sc).summary.record_every == 1
    assert resolve_record_every(np.int64(3), sc) == 3  # any integer type


BAD_STRIDES = [
    (0, ScenarioError, "record_every: got 0; expected an integer >= 1 or 'auto'"),
    (-3, ScenarioError, "record_every: got -3"),
    (True, ScenarioError, "record_every: got True"),
    (2.5, ScenarioError, "record_every: got 2.5"),
    ("sometimes", ScenarioError, "record_every: got 'sometimes'"),
    (np.array([3, 4]), ScenarioError, "record_every: got "),
    (None, ScenarioError, "record_every: got None"),
]


@pytest.mark.parametrize(("value", "error", "message"), BAD_STRIDES)
def test_bad_stride(value, error, message):
    with pytest.raises(error) as info:
        resolve_record_every(value, load_scenario("paper"))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_cli_stride_words(tmp_path, capsys):
    argv = ["simulate", "paper", "--duration", "0.5", "--no-figures", "--json"]
    assert main([*argv, "--record-every", "auto", "--out", str(tmp_path / "a")]) == 0
    assert json.loads(capsys.readouterr().out)["record_every"] == 1
    with pytest.raises(SystemExit) as info:
        main([*argv, "--record-every", "never", "--out", str(tmp_path / "b")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--record-every" in err and "'never'" in err and "'auto'" in err


def _disk(free: float):
    return lambda path: SimpleNamespace(total=2 * free, used=free, free=free)


def test_a_streamed_run_needs_disk_not_memory(monkeypatch, tmp_path):
    """Streamed to disk, a run's recording costs its write buffers in memory and its size on
    disk: a run too big for memory is admitted when the disk has room, and refused on
    ``record_every`` with a stride that fits when it has not."""
    sc = with_overrides(load_scenario("swarm10k"), {"sim.duration": 600.0})  # 29 GB, stride 1
    monkeypatch.setattr(budget, "available_memory", lambda: 8 * 2**30)
    with pytest.raises(ScenarioError, match=r"^record_every: got 1; expected a size that fits"):
        check_run(sc, 1)  # in memory: refused
    monkeypatch.setattr(budget.shutil, "disk_usage", _disk(2.0**40))
    est = check_run(sc, 1, stream_dir=tmp_path)  # streamed, 1 TiB free: admitted
    assert est.record_rows * est.row_bytes > 8 * 2**30
    monkeypatch.setattr(budget.shutil, "disk_usage", _disk(2.0**30))
    with pytest.raises(ScenarioError) as info:
        check_run(sc, 1, stream_dir=tmp_path)
    msg = str(info.value)
    assert msg.startswith("record_every: got 1; expected a recording that fits on disk")
    assert str(tmp_path) in msg and "\n" not in msg
    stride = int(msg.rsplit("--record-every ", 1)[1].rstrip(")"))
    check_run(sc, stride, stream_dir=tmp_path)  # the suggested stride fits
    monkeypatch.setattr(budget, "available_memory", lambda: 2**20)  # the buffers still count
    with pytest.raises(ScenarioError, match=r"^followers.count: got 10000; .*recording buffers"):
        check_run(sc, stride, stream_dir=tmp_path)


def test_a_failed_background_write_surfaces_and_leaves_nothing(tmp_path, monkeypatch):
    """Chunks are written by a background thread; its error (a full disk) is raised in the
    run at the next chunk or at the end, and aborting removes the temporaries."""
    calls = []
    real = NpyStream.write

    def flaky(self, block):
        calls.append(len(block))
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(self, block)

    monkeypatch.setattr(NpyStream, "write", flaky)
    rec = Recorder(6, 2, 2, 1, directory=tmp_path, chunk_rows=1)
    with pytest.raises(OSError, match="No space left"):
        _fill(rec, 6, 2, 2, 1)
        rec.finish()
    rec.abort()
    assert list(tmp_path.iterdir()) == []


# ---- one result type: load_results returns what simulate returned ------------------------------


@pytest.fixture(scope="module")
def written(paper, tmp_path_factory):
    """A 0.5 s paper run in memory and the directory it was written to."""
    from leadfollow.sim.commands.simulate import write_outputs

    sc = with_overrides(paper, {"sim.duration": 0.5, "planner.iterations": 1500})
    out = tmp_path_factory.mktemp("written")
    res = simulate(sc, record_dir=out)
    write_outputs(sc, res, out, figures=False)
    return res, out


def test_load_results_is_the_result_simulate_returned(written):
    res, out = written
    run = load_results(out)
    assert type(run) is SimulationResult and isinstance(run.summary, Summary)
    assert run.plan is None and run.gain is None and run.files == {}
    assert isinstance(run.positions, np.memmap) and isinstance(run.controller_states, np.memmap)
    assert set(run.arrays) == set(res.arrays) == {*SERIES, "optimal_path", "leader_lag"}
    for name, array in res.arrays.items():
        np.testing.assert_array_equal(run.arrays[name], array, err_msg=name)
        assert run.arrays[name].dtype == array.dtype, name
    np.testing.assert_array_equal(run.optimal_path, res.plan.optimal_path)
    assert run.summary.to_dict() == res.summary.to_dict()
    assert run.summary.to_dict() == json.loads((out / "summary.json").read_text())
    assert run.summary.reference == res.summary.reference
    assert run.scenario.to_dict() == res.scenario.to_dict()


def test_summary_round_trips_through_json(written):
    """Every field survives to_dict -> JSON -> from_dict; infinities come back as inf."""
    s = written[0].summary
    back = Summary.from_dict(json.loads(json.dumps(s.to_dict())))
    assert back.to_dict() == s.to_dict()
    for f in dataclasses.fields(Summary):
        a, b = getattr(s, f.name), getattr(back, f.name)
        if isinstance(a, float) and not math.isfinite(a) and f.type == "float":
            assert b == math.inf, f.name
        elif not (isinstance(a, float) and math.isnan(a)):
            assert type(a) is type(b) and a == b, f.name
    no_obstacle = Summary.from_dict({**s.to_dict(), "min_obstacle_clearance": None})
    assert no_obstacle.min_obstacle_clearance == math.inf


BAD_SUMMARIES = [
    (lambda d: d.pop("arrived"), "summary.json has no arrived"),
    (lambda d: d.update(collisions="0"), "summary.json collisions: got '0'; expected int"),
    (lambda d: d.update(collisions=True), "summary.json collisions: got True; expected int"),
    (lambda d: d.update(k="1.5"), "summary.json k: got '1.5'; expected float"),
    (lambda d: d.update(arrived=None), "summary.json arrived: got null; expected bool"),
    (lambda d: d.update(reference=[1]), "summary.json reference: got [1]; expected a table"),
    (lambda d: d.update(reference={"x": 1}), "unexpected keyword argument 'x'"),
]


@pytest.mark.parametrize(("mutate", "message"), BAD_SUMMARIES)
def test_a_bad_summary_is_one_line(written, tmp_path, mutate, message):
    import shutil

    _, out = written
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    data = json.loads((bad / "summary.json").read_text())
    mutate(data)
    (bad / "summary.json").write_text(json.dumps(data))
    with pytest.raises(ScenarioError) as info:
        load_results(bad)
    text = str(info.value)
    assert "\n" not in text and text.startswith("results: got ") and message in text
    assert "expected a complete run directory" in text


def test_an_unknown_summary_key_is_ignored(written, tmp_path):
    import shutil

    _, out = written
    newer = tmp_path / "newer"
    shutil.copytree(out, newer)
    data = json.loads((newer / "summary.json").read_text())
    (newer / "summary.json").write_text(json.dumps({**data, "from_a_newer_version": 1}))
    assert load_results(newer).summary.to_dict() == data


def test_recording_is_internal():
    import leadfollow.sim.recording as recording

    import leadfollow

    assert "Recording" not in recording.__all__ and not hasattr(recording, "Recording")
    assert "RunData" not in leadfollow.__all__
    assert leadfollow.SimulationResult is SimulationResult and leadfollow.Summary is Summary
