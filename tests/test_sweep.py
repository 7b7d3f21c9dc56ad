"""Sweeps: value parsing, bad input (once, before any run), local pool vs Dask LocalCluster
(identical rows), failing runs recorded, kill-and-resume, table formats, figure.

The simulations are cut short (``sim.duration`` 0.05-0.5 s, ``planner.iterations`` 1500) so
the whole file runs in well under a minute on two cores; the full-size runs are in the PR."""

from __future__ import annotations

import csv
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from leadfollow.sim.cli import main
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.scenario import dumps_toml, load_scenario, with_overrides
from leadfollow.sim.sweep.driver import run_sweep
from leadfollow.sim.sweep.grid import build_sweep
from leadfollow.sim.sweep.journal import read_journal, table_rows
from leadfollow.sim.sweep.tasks import METRIC_COLUMNS, METRIC_TYPES
from leadfollow.sim.sweep.values import parse_values
from leadfollow.sim.table import write_table

pytestmark = pytest.mark.xdist_group("sweep")

FAST = {"sim.duration": 0.05, "planner.iterations": 1500}
K_VALUES = "control.k=0.5:2:4"
#: Seeds per value of k: 4 x 5 = 20 runs, enough for both pool workers to take several; the
#: properties (one row per run, resume, extend, table formats, Dask equals local) do not depend
#: on the count.
SEEDS = 5


@pytest.fixture(scope="module")
def fast_base():
    return with_overrides(load_scenario("paper"), FAST)


@pytest.fixture(scope="module")
def fast_toml(tmp_path_factory, fast_base):
    path = tmp_path_factory.mktemp("scenario") / "fast.toml"
    path.write_text(dumps_toml(fast_base.to_dict()))
    return str(path)


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory, fast_base):
    """4 values of k x SEEDS seeds on the paper scenario, on the local pool (2 workers)."""
    out = tmp_path_factory.mktemp("local")
    sweep = build_sweep(fast_base, [K_VALUES], seeds=SEEDS)
    report = run_sweep(sweep, out, workers=2)
    return sweep, report, out


def _rows(out: Path, sweep) -> list[dict]:
    order = {r.run_id: r.index for r in sweep.runs}
    return table_rows(read_journal(out), sweep.keys, order)


def _without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_seconds"} for r in rows]


# --------------------------------------------------------------------------- parsing

VALUES = [
    ("control.k", "0.1:1.0:10", 1.5, (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)),
    ("control.k", "0.5", 1.5, (0.5,)),
    ("control.k", "1,2", 1.5, (1.0, 2.0)),
    ("followers.count", "4,8,16", 4, (4, 8, 16)),
    ("followers.count", "4:16:4", 4, (4, 8, 12, 16)),
    ("followers.count", "4.0,8", 4, (4, 8)),
    ("sim.integrator", "rk4,euler", "rk4", ("rk4", "euler")),
    ("sim.integrator", '"rk4"', "rk4", ("rk4",)),
    ("planner.simplify", "true,false", False, (True, False)),
    (
        "followers.spawn_box",
        "[[0, 0], [8, 8]],[[0, 0], [12, 12]]",
        None,
        ([[0, 0], [8, 8]], [[0, 0], [12, 12]]),
    ),
]


@pytest.mark.parametrize(("key", "text", "current", "expected"), VALUES)
def test_parse_values(key, text, current, expected):
    got = parse_values(key, text, current)
    assert got == expected
    assert [type(v) for v in got] == [type(v) for v in expected]


BAD_SETS = [
    ("control.k=0.1:1.0", "start:stop:count"),
    ("control.k=a:b:3", "start:stop:count"),
    ("control.k=0:1:0", "start:stop:count"),
    ("control.k=0:inf:3", "start:stop:count"),
    ("control.k=", "a value"),
    ("control.k=1,,2", "without empty items"),
    ("control.k=1,1.0", "distinct values"),
    ("followers.count=1:2:3", "integers (followers.count is an integer key; got 1.5)"),
    ("followers.count=4,8.5", "integer key"),
    ("control.k", "KEY=VALUES"),
    ("followers.seed=1,2", "use --seeds N"),
    ("control.kk=1,2", "control.kk: got 1; expected a known key of [control]"),
    ("controll.k=1", "controll.k: got 1; expected a key of the form section.key"),
    ("control.gamma=0.5,1.5", "control.gamma: got 1.5; expected a finite number in (0, 1)"),
    ("sim.dt=0.01,0.04", "sim.dt: got 0.04; expected at most"),
]


@pytest.mark.parametrize(("spec", "message"), BAD_SETS)
def test_bad_set(fast_base, spec, message):
    with pytest.raises(ScenarioError, match=None) as err:
        build_sweep(fast_base, [spec], seeds=2)
    assert message in str(err.value)


def test_combination_named_in_message(fast_base):
    with pytest.raises(ScenarioError) as err:
        build_sweep(fast_base, ["control.gamma=0.5,1.5", "control.k=1,2"])
    assert "(at control.gamma=1.5, control.k=1.0)" in str(err.value)


def test_repeated_key_and_plan_modes(fast_base):
    with pytest.raises(ScenarioError, match="each key at most once"):
        build_sweep(fast_base, ["control.k=1,2", "control.k=3"])
    shared = build_sweep(fast_base, ["control.k=1,2", "followers.count=4,8"], seeds=3)
    assert (shared.n_runs, shared.n_plans) == (12, 1)
    assert "1 leader path (planner.seed = 4) shared by all 12 runs" in shared.describe_plans()
    by_seed = build_sweep(fast_base, ["planner.seed=1,2,3", "control.k=1,2"], seeds=2)
    assert (by_seed.n_runs, by_seed.n_plans) == (12, 3)
    assert "3 leader paths" in by_seed.describe_plans() and "planner.seed" in (
        by_seed.describe_plans()
    )
    per_seed = build_sweep(fast_base, ["control.k=1,2"], seeds=4, plan="per-seed")
    assert per_seed.n_plans == 4
    assert per_seed.runs[5].overrides(per_seed) == {
        "control.k": 2.0,
        "followers.seed": 1,
        "planner.seed": 1,
    }
    unseeded = build_sweep(fast_base, ["control.k=1,2"])
    assert [r.seed for r in unseeded.runs] == [3, 3] and not unseeded.seeded


def test_plan_result_pickles(fast_base):
    from leadfollow.sim.planning import plan_scenario

    plan = plan_scenario(fast_base)
    back = pickle.loads(pickle.dumps(plan))
    assert (back.waypoints == plan.waypoints).all() and back.length == plan.length


# --------------------------------------------------------------------------- CLI bad input


def _cli(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


CLI_BAD = [
    (["--set", "control.kk=1,2"], 2, "control.kk: got 1; expected a known key of [control]"),
    (["--set", "control.k=0.1:1.0"], 2, "expected start:stop:count"),
    (["--set", "control.gamma=0.5,1.5"], 2, "control.gamma: got 1.5"),
    (["--set", "followers.count=1:2:3"], 2, "integer key"),
    (["--workers", "0"], 2, "--workers: got '0'; expected a positive integer"),
    (["--seeds", "-1"], 2, "expected a positive integer"),
    (["--plan", "never"], 2, "invalid choice"),
]


@pytest.mark.parametrize(("argv", "code", "message"), CLI_BAD)
def test_cli_bad_input(capsys, tmp_path, fast_toml, argv, code, message):
    out = tmp_path / "o"
    got, _out, err = _cli(capsys, ["sweep", fast_toml, "--out", str(out), *argv])
    assert got == code
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (out / "runs.jsonl").exists()


def test_cli_out_not_writable(capsys, tmp_path, fast_toml):
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = _cli(capsys, ["sweep", fast_toml, "--out", str(f / "sub")])
    assert code == 2 and "--out" in err and "writable directory" in err


def test_cli_missing_dask(capsys, tmp_path, fast_toml, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if not installed
    out = tmp_path / "o"
    code, _, err = _cli(capsys, ["sweep", fast_toml, "--scheduler", "local", "--out", str(out)])
    assert code == 2
    assert "pip install 'leadfollow[dask]'" in err and err.count("\n") == 1
    assert not (out / "runs.jsonl").exists()


DASK_BAD = [
    (["--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"], 2, "a reachable Dask"),
    (["--scheduler", "nowhere"], 2, "'local' or a scheduler address"),
]


@pytest.mark.parametrize(("argv", "code", "message"), DASK_BAD)
def test_cli_bad_scheduler(capsys, tmp_path, fast_toml, argv, code, message):
    pytest.importorskip("distributed", reason="dask.distributed not installed (leadfollow[dask])")
    out = tmp_path / "o"
    # (how long the connect timeout takes: benchmarks/suite_timings.py)
    got, _, err = _cli(capsys, ["sweep", fast_toml, "--out", str(out), *argv])
    assert got == code
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (out / "runs.jsonl").exists() and not (out / "sweep.json").exists()


# --------------------------------------------------------------------------- runs


@pytest.mark.slow
def test_local_sweep(local_sweep):
    sweep, report, out = local_sweep
    assert report.n_runs == report.ran == report.rows == 4 * SEEDS
    assert report.table == out / "runs.parquet" or report.table == out / "runs.csv"
    rows = _rows(out, sweep)
    assert [(r["control.k"], r["seed"]) for r in rows] == [
        (k, s) for k in (0.5, 1.0, 1.5, 2.0) for s in range(SEEDS)
    ]
    assert all(r["error"] is None for r in rows)
    assert {r["k_over_k_star"] for r in rows} == {0.5 / 8, 1.0 / 8, 1.5 / 8, 2.0 / 8}
    assert list(rows[0]) == ["control.k", *METRIC_COLUMNS]
    # rerun: everything is already recorded, nothing is started
    again = run_sweep(sweep, out, workers=2)
    assert (again.ran, again.skipped, again.rows) == (0, 4 * SEEDS, 4 * SEEDS)
    assert again.executor.startswith("none")


@pytest.mark.slow
def test_localcluster_identical_rows(local_sweep, tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed not installed (leadfollow[dask])")
    sweep, _report, local_out = local_sweep
    report = run_sweep(sweep, tmp_path, scheduler="local", workers=2)
    assert report.executor.startswith("Dask LocalCluster") and report.ran == 4 * SEEDS
    assert _without_wall(_rows(tmp_path, sweep)) == _without_wall(_rows(local_out, sweep))


@pytest.mark.slow
def test_table_formats(local_sweep, tmp_path):
    sweep, _report, out = local_sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "runs.parquet").unlink(missing_ok=True)
    report = run_sweep(sweep, copy, parquet=False)
    assert report.table == copy / "runs.csv" and report.table_format == "csv"
    with open(copy / "runs.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert len(got) == 4 * SEEDS and list(got[0]) == ["control.k", *METRIC_COLUMNS]
    assert got[0]["error"] == "" and got[0]["arrived"] == "0"
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow not installed")
    path = write_table(
        copy / "runs.parquet", sweep.columns(), _rows(copy, sweep), types=METRIC_TYPES
    )
    table = pq.read_table(path)
    assert table.num_rows == 4 * SEEDS and table.column_names == list(sweep.columns())
    assert str(table.schema.field("seed").type) == "int64"


@pytest.mark.slow
def test_extend_and_refuse_other_sweep(local_sweep, fast_base, tmp_path, capsys, fast_toml):
    _sweep, _report, out = local_sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    bigger = build_sweep(fast_base, [K_VALUES], seeds=SEEDS + 1)
    report = run_sweep(bigger, copy, workers=2)
    assert (report.ran, report.skipped, report.rows) == (4, 4 * SEEDS, 4 * (SEEDS + 1))
    code, _, err = _cli(
        capsys, ["sweep", fast_toml, "--set", "followers.count=4,5", "--out", str(copy)]
    )
    assert code == 2 and "holds a sweep of 'paper' over ['control.k']" in err
    assert len(read_journal(copy)) == 4 * (SEEDS + 1)


@pytest.mark.slow
def test_failing_runs_are_rows(fast_base, tmp_path, capsys, fast_toml):
    out = tmp_path / "o"
    code, text, err = _cli(
        capsys,
        [
            "sweep",
            fast_toml,
            "--set",
            "planner.iterations=20,1500",
            "--set",
            "control.k=1,40",
            "--set",
            "sim.duration=0.2",
            "--seeds",
            "2",
            "--workers",
            "2",
            "--out",
            str(out),
        ],
    )
    assert code == 0, err
    assert "plans: 2 leader paths" in text and "1 of 2 failed" in text
    assert "results: 8 runs of this sweep, 3 ok, 5 failed" in text
    assert "runs.parquet" in text or "runs.csv" in text
    assert (out / "sweep.png").stat().st_size > 0
    recs = {
        (r["values"]["planner.iterations"], r["values"]["control.k"], r["seed"]): r
        for r in read_journal(out)
    }
    assert len(recs) == 8
    for s in (0, 1):
        for k in (1.0, 40.0):
            assert recs[(20, k, s)]["error"].startswith("PlanningError: rrtstar found no path")
    assert recs[(1500, 40.0, 1)]["error"].startswith("SimulationError: an agent jumped")
    assert recs[(1500, 40.0, 1)]["k_over_k_star"] == 5.0 and not recs[(1500, 40.0, 1)]["arrived"]
    assert recs[(1500, 1.0, 0)]["error"] is None and recs[(1500, 1.0, 0)]["collisions"] == 0


@pytest.mark.slow
def test_json_output(local_sweep, capsys, tmp_path, fast_toml):
    _sweep, _report, out = local_sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    code, text, _ = _cli(
        capsys,
        [
            "sweep",
            fast_toml,
            "--set",
            K_VALUES,
            "--seeds",
            str(SEEDS),
            "--out",
            str(copy),
            "--json",
        ],
    )
    data = json.loads(text)
    assert code == 0 and data["rows"] == 4 * SEEDS and data["ran"] == 0
    assert data["keys"] == ["control.k"] and data["figure"].endswith("sweep.png")
    assert data["plans"].startswith("plans: 1 leader path")


@pytest.mark.slow
def test_kill_and_resume(fast_base, tmp_path, fast_toml):
    """Kill a sweep (its whole process group) after some rows; the rerun records every run
    exactly once, also after a write that was cut mid-line."""
    out = tmp_path / "o"
    argv = ["sweep", fast_toml, "--set", "control.k=1,1.5", "--set", "sim.duration=0.3"]
    argv += ["--seeds", "8", "--out", str(out), "--no-figure"]
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(
        [sys.executable, "-m", "leadfollow.sim.cli", *argv, "--workers", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    journal = out / "runs.jsonl"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if journal.exists() and journal.read_text().count("\n") >= 3:
                break
            assert proc.poll() is None, "the sweep ended before it was killed"
            time.sleep(0.05)
        else:
            pytest.fail("no rows within 60 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = read_journal(out)
    assert 3 <= len(before) < 16
    with open(journal, "a") as fh:  # a write cut by the kill
        fh.write('{"run_id": "[[\\"control.k\\", 1.5')
    assert main([*argv, "--workers", "2"]) == 0
    lines = journal.read_text().splitlines()
    ids = [json.loads(line)["run_id"] for line in lines]
    assert len(ids) == len(set(ids)) == 16
    sweep = build_sweep(fast_base, ["control.k=1,1.5", "sim.duration=0.3"], seeds=8)
    assert set(ids) == {r.run_id for r in sweep.runs}
    assert ids[: len(before)] == [r["run_id"] for r in before]


# --------------------------------------------------------------------------- figure


@pytest.mark.slow
def test_figure(local_sweep):
    from leadfollow.sim.figures.sweep import key_stats, sweep_figure

    sweep, _report, out = local_sweep
    rows = _rows(out, sweep)
    fig = sweep_figure(rows, sweep.keys)
    assert len(fig.axes) == 2
    rows = [
        {"a": 1, "b": "x", "arrived": True, "arrival_time": 10.0, "error": None},
        {"a": 1, "b": "y", "arrived": True, "arrival_time": 20.0, "error": None},
        {"a": 2, "b": "x", "arrived": False, "arrival_time": None, "error": "SimulationError"},
        {"a": 2, "b": "y", "arrived": True, "arrival_time": 30.0, "error": None},
    ]
    st = key_stats(rows, "a")
    assert st["values"] == [1, 2] and st["success"] == [1.0, 0.5]
    assert st["median"] == [15.0, 30.0] and st["q1"] == [12.5, 30.0]
    assert len(sweep_figure(rows, ["a", "b"]).axes) == 4
