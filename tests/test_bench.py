"""Planner benchmarking (leadfollow.sim.bench, leadfollow.planner.benchmark, `leadfollow bench`):
OMPL's database, CSV agreement, replays, seeds, bad input, Ctrl-C, clean stderr, the harder map
and the benchmark notebook."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import nbclient
import nbformat
import numpy as np
import pytest
from _foreground import FOREGROUND
from leadfollow.planner.optimal import shortest_path
from leadfollow.planner.registry import planner_names
from leadfollow.sim.bench.driver import run_benchmark
from leadfollow.sim.bench.files import RUNS_COLUMNS, SUMMARY_COLUMNS
from leadfollow.sim.bench.inputs import PAPER_ITERATIONS, bench_seed, parse_budgets, parse_planners
from leadfollow.sim.bench.records import RunRecord
from leadfollow.sim.bench.summary import summarise
from leadfollow.sim.cli import main
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.scenario import load_scenario

pytestmark = pytest.mark.xdist_group("bench")

ROOT = Path(__file__).resolve().parents[1]
LEADFOLLOW = str(Path(sys.executable).with_name("leadfollow"))
TIME_PLANNERS = ("rrtstar", "informed_rrtstar", "bitstar")
OMPL_TABLES = {"experiments", "plannerConfigs", "runs", "progress"}


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def timed(tmp_path_factory):
    """Time-budget benchmark on the paper map: 3 planners x 2 runs x 1 s.

    1 s, not less: the tests assert every run solves, and on a loaded 2-core machine (CI runs
    two test workers) 0.2 s was not always enough for RRT*'s first solution."""
    out = tmp_path_factory.mktemp("bench-time")
    return run_benchmark("paper", planners=TIME_PLANNERS, runs=2, time_limit=1.0, out=out)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """Iteration sweep on the paper map: RRT* at 300 and 1500 iterations x 2 seeds."""
    out = tmp_path_factory.mktemp("bench-iter")
    return run_benchmark("paper", runs=2, iterations=[1500, 300], out=out)


def _db(result):
    return sqlite3.connect(result.files["db"])


def _csv_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _num(text):
    return float(text) if text not in ("", None) else None


# ----------------------------------------------------------------------------- database and CSV


@pytest.mark.slow
@pytest.mark.parametrize("which", ["timed", "swept"])
def test_database_has_ompls_tables_and_one_row_per_run(which, request):
    result = request.getfixturevalue(which)
    con = _db(result)
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert tables >= OMPL_TABLES
    views = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='view'")}
    assert {"bestPlannerConfigs", "bestPlannerConfigsPerExperiment"} <= views  # computeViews
    assert con.execute("SELECT COUNT(*) FROM experiments").fetchone()[0] == 1
    n_runs = con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    assert n_runs == len(result.runs) == result.expected_runs
    seeds = sorted(r[0] for r in con.execute("SELECT seed FROM runs"))
    assert seeds == sorted(r.seed for r in result.runs)
    name, version, runcount, opt = con.execute(
        "SELECT name, version, runcount, optimal_length FROM experiments"
    ).fetchone()
    assert " " not in name and version.startswith("OMPL ") and runcount == 2
    assert opt == pytest.approx(result.optimal_length)
    n_configs = con.execute("SELECT COUNT(*) FROM plannerConfigs").fetchone()[0]
    assert n_configs == len(result.summary)
    n_progress = con.execute("SELECT COUNT(*) FROM progress").fetchone()[0]
    if which == "timed":
        # OMPL's progress properties: best cost over time for every AO planner's run.
        per_run = con.execute(
            "SELECT runid, COUNT(*), MIN(best_cost) FROM progress GROUP BY runid"
        ).fetchall()
        assert len(per_run) == len(result.runs)
        assert all(n >= 2 and best is not None for _, n, best in per_run)
        status = con.execute("SELECT DISTINCT status FROM runs").fetchall()
        assert status == [(6,)]  # exact solution, from OMPL's enum
        assert con.execute("SELECT COUNT(*) FROM enums WHERE name='status'").fetchone()[0] >= 8
    else:
        assert n_progress == 0
        names = [r[0] for r in con.execute("SELECT name FROM plannerConfigs ORDER BY id")]
        assert names == ["geometric_RRTstar_300", "geometric_RRTstar_1500"]


def _settings(text):
    """readBenchmarkLog stores a planner's common properties as "k = v\\n;k = v\\n;..."."""
    return dict(item.strip().split(" = ", 1) for item in text.split(";") if item.strip())


def _db_runs(con):
    """Every run of the database as a dict, with the planner and budget of its config."""
    cols = ["seed", "solved", "time", "path_length", "optimality_gap", "iterations"]
    rows = con.execute(
        f"SELECT plannerConfigs.settings, {', '.join('runs.' + c for c in cols)} "
        "FROM runs JOIN plannerConfigs ON runs.plannerid = plannerConfigs.id ORDER BY runs.id"
    ).fetchall()
    out = []
    for settings, *values in rows:
        cfg = _settings(settings)
        run = dict(zip(cols, values, strict=True))
        run.update(planner=cfg["leadfollow.planner"], budget=cfg["leadfollow.budget"])
        out.append(run)
    return out


def _csv_budget(row):
    return (
        f"{row['budget']} iterations" if row["budget"] != "0" else f"{float(row['time_limit']):g} s"
    )


@pytest.mark.slow
@pytest.mark.parametrize("which", ["timed", "swept"])
def test_csv_agrees_with_database(which, request):
    result = request.getfixturevalue(which)
    db = _db_runs(_db(result))
    by_key = {(r["planner"], r["budget"], r["seed"]): r for r in db}
    rows = _csv_rows(result.files["runs_csv"])
    assert list(rows[0]) == list(RUNS_COLUMNS)
    assert len(rows) == len(db) == len(by_key) == len(result.runs)
    for row in rows:
        r = by_key[(row["planner"], _csv_budget(row), int(row["seed"]))]
        assert bool(r["solved"]) == (row["solved"] == "1")
        assert _num(row["seconds"]) == pytest.approx(r["time"], rel=1e-12)
        assert _num(row["length"]) == r["path_length"]
        assert _num(row["gap"]) == r["optimality_gap"]
        assert int(row["iterations"]) == r["iterations"]

    summary = _csv_rows(result.files["summary_csv"])
    assert list(summary[0]) == list(SUMMARY_COLUMNS)
    assert len(summary) == len(result.summary) == len({(r["planner"], r["budget"]) for r in db})
    for row in summary:
        sel = [r for r in db if (r["planner"], r["budget"]) == (row["planner"], _csv_budget(row))]
        solved = sum(r["solved"] for r in sel)
        assert (int(row["runs"]), int(row["solved"])) == (len(sel), solved)
        assert _num(row["success_rate"]) == pytest.approx(solved / len(sel))
        assert row["seeds"].split() == [
            str(r["seed"]) for r in sorted(sel, key=lambda r: r["seed"])
        ]
        for col, key in (("time", "time"), ("length", "path_length"), ("gap", "optimality_gap")):
            values = [r[key] for r in sel if r[key] is not None]
            if not values:
                assert row[f"{col}_median"] == ""
                continue
            q1, med, q3 = np.percentile(values, [25, 50, 75])
            assert _num(row[f"{col}_median"]) == pytest.approx(med)
            assert _num(row[f"{col}_q1"]) == pytest.approx(q1)
            assert _num(row[f"{col}_iqr"]) == pytest.approx(q3 - q1, abs=1e-12)


@pytest.mark.slow
def test_log_is_read_by_ompls_converter(timed, tmp_path):
    from ompl.tools import readBenchmarkLog

    db = tmp_path / "again.db"
    with contextlib.redirect_stdout(io.StringIO()):
        readBenchmarkLog(str(db), [str(timed.files["log"])], False)
    con = sqlite3.connect(db)
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == len(timed.runs)
    text = timed.files["log"].read_text()
    assert text.startswith("OMPL version ")
    assert "3 planners\ngeometric_RRTstar\n" in text


@pytest.mark.slow
def test_figures_drawn_by_the_caller(timed, swept, tmp_path):
    """The library writes data files only; the figures come from the results."""
    from leadfollow.sim.figures.bench import save_bench_figures

    for result, keys in ((timed, {"boxplot", "best_cost"}), (swept, {"boxplot", "gap"})):
        out = result.files["log"].parent
        assert set(result.files) == {"log", "db", "runs_csv", "summary_csv"}
        assert not list(out.glob("*.png"))
        files = save_bench_figures(result, tmp_path / result.mode)
        assert set(files) == keys
        for path in files.values():
            assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_gaps_are_against_the_exact_optimum(timed, swept):
    from leadfollow.sim.planning import planning_problem

    problem = planning_problem(load_scenario("paper"))  # the workspace the planners see
    opt = shortest_path(problem.workspace, problem.start, problem.goal)
    for result in (timed, swept):
        assert result.optimal_length == pytest.approx(opt.length)
        for r in result.runs:
            if r.solved:
                assert r.length >= opt.length
                assert r.gap == pytest.approx((r.length - opt.length) / opt.length)
    bitstar = [r for r in timed.runs if r.planner == "bitstar"]
    assert all(r.gap < 0.05 for r in bitstar)


# ----------------------------------------------------------------------------- seeds and replay


def test_seed_rule():
    names = planner_names()
    assert bench_seed(7, names[0], 0) == 7
    assert bench_seed(7, "rrtstar", 3) == 7 + 1000 * names.index("rrtstar") + 3
    assert len({bench_seed(1, p, r) for p in names for r in range(10)}) == 10 * len(names)


@pytest.mark.slow
def test_seeds_recorded_and_shared_across_budgets(timed, swept):
    for r in timed.runs:
        assert r.seed == bench_seed(1, r.planner, r.run)
        assert r.properties["seed INTEGER"] == str(r.seed)
    by_budget = {}
    for r in swept.runs:
        by_budget.setdefault(r.budget, []).append(r.seed)
    assert sorted(by_budget) == [300, 1500]
    assert sorted(by_budget[300]) == sorted(by_budget[1500])


@pytest.mark.slow
def test_time_budget_runs_replay_with_leadfollow_plan(timed, capsys):
    """Each planner's first run, replayed by `leadfollow plan --seed S --iterations N` (the
    command line as recorded, run in this process: `plan` reseeds OMPL for every plan, so
    the earlier plans of the process do not matter; the benchmark ran in its worker process)."""
    first = {r.planner: r for r in timed.runs if r.run == 0}
    assert set(first) == set(TIME_PLANNERS)
    capsys.readouterr()
    for name, rec in first.items():
        assert rec.replay is not None and f"--seed {rec.seed} " in rec.replay
        argv = rec.replay.split()
        assert argv[0] == "leadfollow"
        assert main([*argv[1:], "--json"]) == 0
        replayed = json.loads(capsys.readouterr().out)
        assert replayed["iterations"] == first[name].iterations
        assert replayed["length"] == first[name].length, name  # bit for bit


@pytest.mark.slow
def test_iteration_runs_replay(swept):
    from leadfollow.sim.planning import plan_scenario

    rec = next(r for r in swept.runs if r.solved and r.budget == 1500)
    paper = load_scenario("paper")
    res = plan_scenario(paper, iterations=rec.iterations, seed=rec.seed, simplify=False)
    assert res.length == rec.length
    assert rec.replay.endswith(
        f"--seed {rec.seed} --iterations 1500 --time-limit 0 --no-simplify --restarts 1"
    )


# ----------------------------------------------------------------------------- summaries


def _record(planner="rrtstar", run=0, solved=True, seconds=1.0, length=10.0, gap=0.1):
    return RunRecord(
        planner=planner,
        time_limit=1.0,
        budget=0,
        run=run,
        seed=run,
        solved=solved,
        seconds=seconds,
        wall_seconds=seconds,
        iterations=None,
        tree_size=0,
        length=length if solved else None,
        gap=gap if solved else None,
        replay=None,
        ompl_name="geometric_RRTstar",
        properties={},
    )


def test_summary_statistics():
    recs = [
        _record(run=0, seconds=1.0, length=10.0, gap=0.1),
        _record(run=1, seconds=2.0, length=12.0, gap=0.3),
        _record(run=2, seconds=4.0, solved=False),
        _record(planner="bitstar", run=0, seconds=1.5, length=9.0, gap=0.01),
    ]
    rows = summarise(recs, ["bitstar", "rrtstar"])
    assert [r.planner for r in rows] == ["bitstar", "rrtstar"]
    rrt = rows[1]
    assert (rrt.runs, rrt.solved, rrt.seeds) == (3, 2, (0, 1, 2))
    assert rrt.success_rate == pytest.approx(2 / 3)
    assert rrt.time_median == 2.0 and rrt.time_iqr == pytest.approx(3.0 - 1.5)
    assert rrt.length_median == 11.0 and rrt.gap_median == pytest.approx(0.2)
    assert summarise([]) == ()
    unsolved = summarise([_record(solved=False)])[0]
    assert unsolved.length_median is None and unsolved.gap_iqr is None


# ----------------------------------------------------------------------------- bad input


def _cli(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors exit through the parser
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def not_a_dir(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    return str(f / "sub")


BAD_INPUT = [
    (["--planners", "astar"], "expected one of bitstar, fmt, informed_rrtstar"),
    (["--planners", "rrtstar,astar"], "planner: got 'astar'"),
    (["--planners", "rrtstar,rrtstar"], "each planner at most once"),
    (["--planners", ","], "planners: got ','"),
    (["--runs", "0"], "argument --runs: got '0'; expected a positive integer"),
    (["--runs", "-3"], "argument --runs: got '-3'"),
    (["--time-limit", "-1"], "argument --time-limit: got '-1'; expected a positive number"),
    (["--time-limit", "0"], "argument --time-limit: got '0'"),
    (["--time-limit", "inf"], "argument --time-limit: got 'inf'"),
    (["--iterations", "0,1000"], "argument --iterations: got '0,1000'"),
    (["--iterations", "1000,1000"], "argument --iterations: got '1000,1000'"),
    (["--iterations", "1e3"], "argument --iterations: got '1e3'"),
    (["--iterations", "1000", "--time-limit", "1"], "not allowed with argument"),
    (["--seed", "-1"], "argument --seed: got '-1'"),
    (["--out", "NOT_A_DIR"], "--out: got"),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUT)
def test_bad_input_one_line_exit_2(args, message, capsys, not_a_dir, tmp_path):
    args = [not_a_dir if a == "NOT_A_DIR" else a for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    code, out, err = _cli(["bench", "paper", *args], capsys)
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and err.startswith("leadfollow bench: error: ")
    assert out == ""
    assert not (tmp_path / "out" / "benchmark.log").exists()


def test_unknown_scenario_exit_2(capsys):
    code, _, err = _cli(["bench", "no-such-map"], capsys)
    assert code == 2 and "scenario" in err and err.count("\n") == 1


LIBRARY_BAD_INPUT = [
    ({"runs": 0}, ScenarioError, "runs: got 0"),
    ({"time_limit": -1.0}, ScenarioError, "time_limit: got -1.0"),
    ({"time_limit": 1.0, "iterations": [100]}, ScenarioError, "no time limit together"),
    ({"iterations": []}, ScenarioError, "iterations: got []"),
    ({"planners": ["astar"]}, ValueError, "expected one of"),
    ({"seed": -2}, ScenarioError, "seed: got -2"),
]


@pytest.mark.parametrize(("kwargs", "error", "message"), LIBRARY_BAD_INPUT)
def test_library_bad_input(kwargs, error, message):
    with pytest.raises(error, match=message.replace("[", r"\[").replace("]", r"\]")):
        run_benchmark("paper", **kwargs)


def test_parsers():
    assert parse_planners(" rrtstar ,bitstar") == ("rrtstar", "bitstar")
    assert parse_budgets("5000,1000") == (1000, 5000)
    assert parse_budgets(PAPER_ITERATIONS) == PAPER_ITERATIONS


# ----------------------------------------------------------------------------- Ctrl-C


@pytest.mark.slow
def test_interrupt_keeps_completed_runs(tmp_path):
    """A KeyboardInterrupt after 2 runs (as from Ctrl-C): valid log, database and CSVs."""

    def stop_after_two(record, done, total):
        if done == 2:
            raise KeyboardInterrupt

    res = run_benchmark(
        "paper",
        runs=3,
        iterations=[300],
        planners=["rrtstar", "bitstar"],
        out=tmp_path,
        on_run=stop_after_two,
    )
    assert res.interrupted and len(res.runs) == 2 and res.expected_runs == 6
    assert [(r.planner, r.run) for r in res.runs] == [("rrtstar", 0), ("bitstar", 0)]
    con = sqlite3.connect(res.files["db"])
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 2
    assert len(_csv_rows(tmp_path / "runs.csv")) == 2
    assert [r["runs"] for r in _csv_rows(tmp_path / "summary.csv")] == ["1", "1"]


@pytest.mark.slow
def test_ctrl_c_at_the_terminal(tmp_path):
    """SIGINT to the foreground process group mid-benchmark: exit 130, one line, files of
    the completed runs (the worker is in its own group, so only the caller sees Ctrl-C)."""
    out = tmp_path / "b"
    proc = subprocess.Popen(
        [LEADFOLLOW, "bench", "paper", "--runs", "4", "--time-limit", "0.2", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        **FOREGROUND,  # SIGINT at its default even when the suite runs as a background job
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with contextlib.suppress(FileNotFoundError):
            if len(_csv_rows(out / "runs.csv")) >= 2:
                break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, stdout, stderr)
    assert stderr.count("\n") == 1 and "interrupted after" in stderr, stderr
    assert "Traceback" not in stderr and "nanobind" not in stderr
    rows = _csv_rows(out / "runs.csv")
    assert 2 <= len(rows) < 12
    con = sqlite3.connect(out / "benchmark.db")
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == len(rows)
    assert "bench        paper" in stdout


@pytest.mark.slow
def test_stderr_clean_and_json(tmp_path):
    """BIT* under OMPL's Benchmark leaks its SpaceInformation until exit; nothing shows."""
    proc = subprocess.run(
        [
            LEADFOLLOW,
            "bench",
            "paper",
            "--planners",
            "bitstar,rrtstar",
            "--runs",
            "1",
            "--time-limit",
            "0.2",
            "--json",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0
    assert proc.stderr == ""
    data = json.loads(proc.stdout)
    assert data["mode"] == "time" and data["completed_runs"] == 2 and not data["interrupted"]
    assert {r["planner"] for r in data["runs"]} == {"bitstar", "rrtstar"}
    assert data["solve_seconds"] <= data["wall_seconds"]
    assert set(data["files"]) >= {"log", "db", "runs_csv", "summary_csv", "boxplot"}


# ----------------------------------------------------------------------------- the harder map


def test_maze_is_a_harder_map():
    maze = load_scenario("maze")
    ws = maze.workspace
    opt = shortest_path(ws, maze.leader.start, maze.leader.goal)
    straight = math.dist(maze.leader.start, maze.leader.goal)
    assert opt.exact and opt.length > 1.8 * straight
    assert not ws.segment_free(maze.leader.start, maze.leader.goal)
    # Each wall is sealed except its passage, 4.5 wide.
    for x, gap in ((17.0, (39.0, 43.5)), (33.0, (6.5, 11.0))):
        ys = np.linspace(0.0, 50.0, 2001)
        free = ws.point_free(np.column_stack([np.full_like(ys, x), ys]))
        assert free[(ys > gap[0] + 1e-6) & (ys < gap[1] - 1e-6)].all()
        assert not free[(ys < gap[0] - 1e-6) | (ys > gap[1] + 1e-6)].any()


# ----------------------------------------------------------------------------- the notebook


@pytest.mark.slow
@pytest.mark.notebook
def test_benchmark_notebook_executes(tmp_path):
    path = ROOT / "notebooks" / "planner_benchmarking.ipynb"
    nb = nbformat.read(path, as_version=4)
    # A kernel spec that is exactly this interpreter (the venv), whatever else is installed.
    spec = tmp_path / "kernels" / "python3"
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": "venv", "language": "python"})
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", str(tmp_path))
        mp.setenv("MPLBACKEND", "Agg")
        client = nbclient.NotebookClient(
            nb,
            kernel_name="python3",
            timeout=600,
            resources={"metadata": {"path": str(path.parent)}},
        )
        client.execute()  # timed by benchmarks/suite_timings.py
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    kernel = next(x for x in text.splitlines() if x.startswith("kernel python:"))
    assert os.path.realpath(kernel.split(":", 1)[1].strip()) == os.path.realpath(sys.executable)
    assert "tables ['enums', 'experiments', 'plannerConfigs', 'progress', 'runs']" in text
    assert "median gap BIT*" in text
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 6
