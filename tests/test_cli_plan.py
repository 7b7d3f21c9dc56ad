"""The CLI for scenarios and planning: exit codes, one-line errors, JSON shape, clean stderr."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from leadfollow.sim.cli import main

pytestmark = pytest.mark.xdist_group("ompl")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_scenario_list_show_check(capsys, tmp_path):
    code, out, _ = run(capsys, "scenario", "list")
    assert code == 0 and any(line.startswith("paper ") for line in out.splitlines())
    code, out, _ = run(capsys, "scenario", "show", "paper")
    assert code == 0 and "[workspace]" in out
    mine = tmp_path / "mine.toml"
    mine.write_text(out.replace("count = 4", "count = 6"))
    code, out, _ = run(capsys, "scenario", "check", str(mine))
    assert code == 0 and "6 followers" in out
    code, out, _ = run(capsys, "scenario", "show", str(mine))
    assert code == 0 and "count = 6" in out


BAD_SCENARIOS = [
    ("[workspace\n", "malformed TOML"),
    ("name = 'x'\n", "workspace: got None; expected a [workspace] table"),
]


@pytest.mark.parametrize(("text", "message"), BAD_SCENARIOS)
def test_scenario_check_bad_file(capsys, tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    code, _out, err = run(capsys, "scenario", "check", str(f))
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_scenario_check_edited_paper(capsys, tmp_path):
    _, text, _ = run(capsys, "scenario", "show", "paper")
    f = tmp_path / "bad.toml"
    f.write_text(text.replace("start = [0.0, 0.0]", "start = [16.0, 12.0]"))
    code, _, err = run(capsys, "scenario", "check", str(f))
    assert code == 2 and err.startswith("leadfollow scenario: error: leader.start:")


def test_plan_json_shape(capsys):
    code, out, _ = run(capsys, "plan", "paper", "--iterations", "1500", "--json")
    assert code == 0
    data = json.loads(out)
    for key in (
        "planner",
        "iterations",
        "seconds",
        "length",
        "optimal_length",
        "gap",
        "waypoints",
        "seed",
    ):
        assert key in data
    assert data["iterations"] == 1500 and data["planner"] == "rrtstar"
    assert data["waypoints"][0] == [0.0, 0.0] and data["waypoints"][-1] == [49.0, 49.0]
    assert data["gap"] == pytest.approx(
        (data["length"] - data["optimal_length"]) / data["optimal_length"]
    )


def test_plan_human_out_and_plot(capsys, tmp_path):
    out_json, png = tmp_path / "p.json", tmp_path / "p.png"
    code, out, _ = run(
        capsys, "plan", "paper", "--iterations", "1000", "--out", str(out_json), "--plot", str(png)
    )
    assert code == 0 and "gap" in out and "exact optimum" in out
    assert json.loads(out_json.read_text())["iterations"] == 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


PLAN_ERRORS = [
    (["plan", "paper", "--planner", "astar"], 2, "planner: got 'astar'; expected one of"),
    (["plan", "paper", "--iterations", "-5"], 2, "expected an integer in [0, 10000000]"),
    (["plan", "paper", "--iterations", "0"], 2, "planner.iterations"),
    (["plan", "paper", "--time-limit", "abc"], 2, "expected a number in [0, 86400]"),
    (["plan", "nosuch"], 2, "scenario: got 'nosuch'"),
    (["plan", "paper", "--iterations", "30"], 1, "found no path"),
]


@pytest.mark.parametrize(("argv", "code", "message"), PLAN_ERRORS)
def test_plan_errors(capsys, argv, code, message):
    with pytest.raises(SystemExit) if code == 2 and argv[-1] in ("-5", "abc") else _null():
        got, _, err = run(capsys, *argv)
        assert got == code
        assert message in err and err.count("\n") == 1
    if argv[-1] in ("-5", "abc"):
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.slow
def test_figure_paths(capsys, tmp_path):
    png = tmp_path / "fig1.png"
    code, out, _ = run(
        capsys, "figure", "paths", "paper", "--iterations", "1000", "1500", "--out", str(png)
    )
    assert code == 0 and png.exists() and "1500 iterations" in out


@pytest.mark.slow
def test_subprocess_stderr_is_clean(tmp_path):
    """No OMPL log lines and no nanobind 'leaked' report at interpreter exit."""
    exe = Path(sys.executable).with_name("leadfollow")
    for planner in ("rrtstar", "bitstar"):
        proc = subprocess.run(
            [str(exe), "plan", "paper", "--planner", planner, "--iterations", "1500", "--json"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr == "", proc.stderr
        json.loads(proc.stdout)
    proc = subprocess.run(
        [str(exe), "plan", "paper", "--iterations", "20"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert proc.stderr.count("\n") == 1 and "leaked" not in proc.stderr
