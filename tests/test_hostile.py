"""Hostile input to every command: one line, the right exit status, no traceback, no output.

Each row of :data:`CASES` is ``(argv, exit status, text the error must contain)``; ``{tmp}`` in
argv is a fresh folder, ``{dir}`` an existing directory in it, ``{file}`` an existing file and
``{bad:NAME}`` a scenario file from :data:`BAD_FILES`. Every row checks, in process:

* the exit status (2 bad input, 1 failed run),
* stderr: one line (two at most), naming the field or path, no ``Traceback``,
* stdout: nothing (no partial or mixed output), no file written where one was asked for,

and every row of a command that has ``--json`` runs a second time with it: stdout is then exactly
one ``{"error": {"kind", "field", "message"}}`` object. Signals and memory limits need a real
process and run as subprocesses at the end.
"""

from __future__ import annotations

import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _foreground import FOREGROUND
from leadfollow.sim.cli import MAX_ECHO, main
from leadfollow.sim.scenario import dumps_toml, load_scenario

LEADFOLLOW = str(Path(sys.executable).with_name("leadfollow"))
JSON_COMMANDS = {"plan", "gain", "simulate", "sweep", "bench"}


def _paper() -> dict:
    return load_scenario("paper").to_dict()


def _with(**changes) -> dict:
    """The paper scenario with dotted keys replaced (``followers__count`` -> followers.count)."""
    data = _paper()
    for key, value in changes.items():
        *path, last = key.split("__")
        table = data
        for part in path:
            table = table.setdefault(part, {})
        if value is None:
            table.pop(last, None)
        else:
            table[last] = value
    return data


ENCLOSED = [  # two overlapping discs cut the corner around the goal off the rest of the box
    {"center": [50.0, 40.0], "radius": 9.5},
    {"center": [40.0, 50.0], "radius": 9.5},
]

#: name -> scenario file content (a dict written with dumps_toml, or raw TOML text).
BAD_FILES: dict[str, dict | str] = {
    "malformed": "[workspace\nbounds = 1",
    "simulation_section": dumps_toml(_paper()) + "\n[simulation]\ndt = 0.01\n",
    "count_huge": _with(followers__count=10**9),
    "count_zero": _with(followers__count=0),
    "count_text": _with(followers__count="four"),
    "spawn_100000": _with(followers__count=100_000),
    "spawn_20000": _with(followers__count=20_000),
    "dt_tiny": _with(sim__dt=1e-12),
    "duration_huge": _with(sim__duration=1e9),
    "dt_large": _with(sim__dt=0.5),
    "mu_c_huge": _with(control__mu_c=1e12),
    "clearance_huge": _with(planner__clearance=100.0),
    "improper": _with(control__controller={"num": [1.0, 1.0, 1.0], "den": [1.0, 1.0]}),
    "num_zero": _with(control__controller={"num": [0.0], "den": [0.0025, 0.1, 1.0]}),
    "not_sni": _with(control__controller={"num": [1.0], "den": [1.0, 0.0, 1.0]}),
    "k_100": _with(control__k=100.0),
    "k_1e308": _with(control__k=1e308),
    "den_tiny": _with(control__controller={"num": [1e308], "den": [1e-308, 1.0, 1.0]}),
    "start_goal": _with(leader__goal=[0.0, 0.0]),
    "goal_enclosed": _with(
        workspace__obstacles=ENCLOSED,
        leader__goal=[49.9, 49.9],
        planner__clearance=0.0,
        planner__iterations=500,
    ),
    "positions_equal": _with(
        followers__spawn_box=None, followers__positions=[[3, 3], [3, 3], [5, 5], [7, 7]]
    ),
    "position_on_leader": _with(
        followers__spawn_box=None, followers__positions=[[0, 0], [3, 3], [5, 5], [7, 7]]
    ),
    "iterations_huge": _with(planner__iterations=10**12),
    "time_limit_huge": _with(planner__time_limit=1e300),
    "name_empty": _with(name=""),
    "bounds_inverted": _with(workspace__bounds=[[50.0, 50.0], [0.0, 0.0]]),
    "not_utf8": b"\xff\xfe\x00bad",  # type: ignore[dict-item]
}

#: For each bad file: (what the error names, commands that must refuse it, status).
#: "check", "simulate" and "sweep" must refuse everything that needs no simulation.
ALL = ("check", "simulate", "sweep", "plan", "gain", "bench")
SIM = ("check", "simulate", "sweep")
FILE_EXPECTATIONS: dict[str, tuple[str, tuple[str, ...], int]] = {
    "malformed": ("malformed TOML", ALL, 2),
    "simulation_section": ("[sim]", ALL, 2),
    "count_huge": ("followers.count", ALL, 2),
    "count_zero": ("followers.count", ALL, 2),
    "count_text": ("followers.count", ALL, 2),
    "spawn_100000": ("followers.count", (*SIM, "gain"), 2),
    "spawn_20000": ("followers.count", (*SIM, "gain"), 2),
    "dt_tiny": ("sim.dt", SIM, 2),
    "duration_huge": ("sim.duration", SIM, 2),
    "dt_large": ("sim.dt", SIM, 2),
    "mu_c_huge": ("sim.dt", SIM, 2),
    "clearance_huge": ("planner.clearance", (*SIM, "plan", "bench"), 2),
    "improper": ("controller", (*SIM, "gain"), 2),
    "num_zero": ("control", (*SIM, "gain"), 2),
    "not_sni": ("control.controller", ("check", "simulate"), 2),
    "k_100": ("control.k", ("check", "simulate"), 2),
    "k_1e308": ("control.k", (*SIM, "gain"), 2),
    "den_tiny": ("control.controller.den", (*SIM, "gain"), 2),
    "start_goal": ("leader.goal", ALL, 2),
    "goal_enclosed": ("leader.goal", SIM, 2),
    "positions_equal": ("followers.positions[1]", ALL, 2),
    "position_on_leader": ("followers.positions[0]", ALL, 2),
    "iterations_huge": ("planner.iterations", ALL, 2),
    "time_limit_huge": ("planner.time_limit", ALL, 2),
    "name_empty": ("name", ALL, 2),
    "bounds_inverted": ("workspace.bounds", ALL, 2),
    "not_utf8": ("UTF-8", ALL, 2),
}

_COMMAND_ARGV = {
    "check": ["scenario", "check"],
    "simulate": ["simulate"],
    "sweep": ["sweep"],
    "plan": ["plan"],
    "gain": ["gain"],
    "bench": ["bench"],
}
_TAIL = {  # options that keep a command fast (and outputs inside tmp) should it get further
    "simulate": ["--out", "{tmp}/o", "--no-figures"],
    "sweep": ["--out", "{tmp}/o", "--no-figure"],
    "plan": [],
    "gain": ["--no-switching"],
    "bench": ["--out", "{tmp}/o", "--runs", "1", "--time-limit", "0.1"],
    "check": [],
}

FILE_CASES = [
    ([*_COMMAND_ARGV[cmd], f"{{bad:{name}}}", *_TAIL[cmd]], status, needle)
    for name, (needle, commands, status) in FILE_EXPECTATIONS.items()
    for cmd in commands
]

BIG = "99999999999999999999"
E = ["--edges", "0-1,1-2"]
C = ["--num", "1", "--den", "1,2,1"]

OPTION_CASES = [
    # scenario list / show / check
    (["scenario", "show", "nosuch"], 2, "scenario"),
    (["scenario", "show", "{dir}"], 2, "scenario"),
    (["scenario", "check", "{tmp}/missing.toml"], 2, "missing.toml"),
    (["scenario", "check", "{dir}"], 2, "scenario"),
    (["scenario", "list", "extra"], 2, "unrecognized"),
    (["scenario"], 2, "ACTION"),
    (["scenario", "frobnicate"], 2, "frobnicate"),
    # plan: output paths checked before planning
    (["plan", "paper", "--out", "/proc/x/plan.json"], 2, "--out"),
    (["plan", "paper", "--out", "{dir}"], 2, "directory"),
    (["plan", "paper", "--out", "{tmp}/plan.txt"], 2, ".json"),
    (["plan", "paper", "--out", "{file}/sub/plan.json"], 2, "--out"),
    (["plan", "paper", "--plot", "{tmp}/p.xyz"], 2, "--plot"),
    (["plan", "paper", "--plot", "/proc/x/p.png"], 2, "--plot"),
    (["plan", "paper", "--plot", "{dir}"], 2, "directory"),
    (["plan", "paper", "--planner", "nosuch"], 2, "planner"),
    (["plan", "paper", "--iterations", "-5"], 2, "--iterations"),
    (["plan", "paper", "--iterations", BIG], 2, "MAX_ITERATIONS"),
    (["plan", "paper", "--time-limit", "abc"], 2, "--time-limit"),
    (["plan", "paper", "--time-limit", "1e300"], 2, "MAX_TIME_LIMIT"),
    (["plan", "paper", "--time-limit", "nan"], 2, "--time-limit"),
    (["plan", "paper", "--seed", "-1"], 2, "--seed"),
    (["plan", "nosuch"], 2, "scenario"),
    (["plan", "paper", "--iterations", "30"], 1, "no path"),
    (["plan"], 2, "SCENARIO"),
    (["plan", "paper", "--bogus"], 2, "--bogus"),
    # figure paths / gain
    (["figure", "paths", "paper", "--out", "/proc/x/f.png"], 2, "--out"),
    (["figure", "paths", "paper", "--out", "{tmp}/f.xyz"], 2, "--out"),
    (["figure", "paths", "paper", "--out", "{dir}"], 2, "directory"),
    (["figure", "paths", "paper", "--out", "{tmp}/f.png", "--iterations", "0"], 2, "iterations"),
    (["figure", "paths", "paper", "--out", "{tmp}/f.png", "--iterations", BIG], 2, "MAX_ITER"),
    (["figure", "paths", "nosuch", "--out", "{tmp}/f.png"], 2, "scenario"),
    (["figure", "paths", "paper"], 2, "--out"),
    (["figure", "gain", *C, *E, "--out", "{tmp}/g.xyz"], 2, "--out"),
    (["figure", "gain", *C, *E, "--out", "/proc/x/g.png"], 2, "--out"),
    (["figure", "gain", *C, *E, "--out", "{dir}"], 2, "directory"),
    (["figure", "gain", *C, *E, "--k", "1e308", "--out", "{tmp}/g.png"], 2, "k"),
    (
        ["figure", "gain", "--num", "1e308", "--den", "1e-308,1,1", *E, "--out", "{tmp}/g.png"],
        2,
        "controller.den",
    ),
    (["figure", "gain", "paper", *C, "--out", "{tmp}/g.png"], 2, "SCENARIO"),
    (["figure", "nosuch"], 2, "nosuch"),
    (["figure"], 2, "KIND"),
    # gain: magnitudes, sizes, parsing
    (["gain", *C, *E, "--k", "1e308"], 2, "k"),
    (["gain", *C, *E, "--k", "1e13"], 2, "k"),
    (["gain", *C, *E, "--k", "0"], 2, "--k"),
    (["gain", *C, *E, "--k", "-1"], 2, "--k"),
    (["gain", *C, *E, "--k", "nan"], 2, "--k"),
    (["gain", *C, *E, "--k", "inf"], 2, "--k"),
    (["gain", "--num", "1e308", "--den", "1e-308,1,1", *E], 2, "controller.den"),
    (["gain", "--num", "1e300", "--den", "1,1"], 2, "--edges"),
    (["gain", "--num", "1e300", "--den", "1,1", *E], 2, "controller.num"),
    (["gain", *C, "--edges", f"0-{BIG}"], 2, "edges"),
    (["gain", *C, "--edges", "0-100000"], 2, "edges"),
    (["gain", *C, *E, "--followers", "100000"], 2, "followers"),
    (["gain", *C, *E, "--followers", BIG], 2, "followers"),
    (["gain", *C, *E, "--followers", "0"], 2, "followers"),
    (["gain", *C, *E, "--followers", "-1"], 2, "followers"),
    (["gain", *C, *E, "--followers", "1"], 2, "edges"),
    (["gain", *C, "--edges", ""], 2, "edges"),
    (["gain", *C, "--edges", "0-x"], 2, "edges"),
    (["gain", *C, "--edges", "0-1,1-3"], 2, "edges"),
    (["gain", *C, "--edges", "0-0"], 2, "edges"),
    (["gain", *C, *E, "--weights", "-1,1"], 2, "weights"),
    (["gain", *C, *E, "--weights", "1"], 2, "weights"),
    (["gain", *C, *E, "--weights", "1e308,1"], 2, "weights"),
    (["gain", *C, *E, "--weights", "x,1"], 2, "weights"),
    (["gain", "--num", "x", "--den", "1,1", *E], 2, "controller.num"),
    (["gain", "--num", "1", "--den", "0,1", *E], 2, "den"),
    (["gain", "--num", "1,1,1", "--den", "1,1", *E], 2, "proper"),
    (["gain", "--num", "1", "--den", "", *E], 2, "controller.den"),
    (["gain", "--num", "1,,2", "--den", "1,1", *E], 2, "controller.num"),
    (["gain", "--num", "1", "--den", "1,nan", *E], 2, "den"),
    (["gain", "paper", *C], 2, "SCENARIO"),
    (["gain", "--num", "1"], 2, "--den"),
    (["gain"], 2, "SCENARIO"),
    (["gain", "nosuch"], 2, "scenario"),
    (["gain", "paper", "--k", "1e308"], 2, "k"),
    # simulate: sizes before allocating, paths before computing
    (["simulate", "paper", "--followers", BIG, "--out", "{tmp}/o"], 2, "followers.count"),
    (["simulate", "paper", "--followers", "1000000000", "--out", "{tmp}/o"], 2, "followers.count"),
    (["simulate", "paper", "--followers", "100000", "--out", "{tmp}/o"], 2, "followers.count"),
    (["simulate", "paper", "--followers", "0"], 2, "--followers"),
    (["simulate", "paper", "--followers", "x"], 2, "--followers"),
    (["simulate", "paper", "--duration", "1e9", "--out", "{tmp}/o"], 2, "sim.duration"),
    (["simulate", "paper", "--duration", "1e308", "--out", "{tmp}/o"], 2, "sim.duration"),
    (["simulate", "paper", "--dt", "1e-12", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["simulate", "paper", "--dt", "1e-300", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["simulate", "paper", "--dt", "0.5", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["simulate", "paper", "--dt", "100", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["simulate", "paper", "--dt", "0"], 2, "--dt"),
    (["simulate", "paper", "--dt", "nan"], 2, "--dt"),
    (["simulate", "paper", "--dt", "-0.01"], 2, "--dt"),
    (["simulate", "paper", "--duration", "inf"], 2, "--duration"),
    (["simulate", "paper", "--record-every", "0"], 2, "--record-every"),
    (["simulate", "paper", "--seed", "-1"], 2, "--seed"),
    (["simulate", "paper", "--out", "/proc/x"], 2, "--out"),
    (["simulate", "paper", "--out", "{file}"], 2, "--out"),
    (["simulate", "paper", "--out", "{file}/sub"], 2, "--out"),
    (["simulate", "nosuch"], 2, "scenario"),
    (["simulate"], 2, "SCENARIO"),
    # sweep: every run checked before dispatch
    (["sweep", "paper", "--set", "sim.dt=1e-12", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["sweep", "paper", "--set", "sim.duration=1e9", "--out", "{tmp}/o"], 2, "sim.duration"),
    (["sweep", "paper", "--set", "control.k=1e308", "--out", "{tmp}/o"], 2, "control.k"),
    (
        ["sweep", "paper", "--set", "followers.count=1000000000", "--out", "{tmp}/o"],
        2,
        "followers.count",
    ),
    (
        ["sweep", "paper", "--set", "followers.count=100000", "--out", "{tmp}/o"],
        2,
        "followers.count",
    ),
    (["sweep", "paper", "--seeds", "1000000000", "--out", "{tmp}/o"], 2, "--seeds"),
    (["sweep", "paper", "--seeds", BIG, "--out", "{tmp}/o"], 2, "--seeds"),
    (["sweep", "paper", "--set", "control.k=0.1:1:1000000000", "--out", "{tmp}/o"], 2, "--set"),
    (
        [
            "sweep",
            "paper",
            "--set",
            "control.k=0.1:1:1001",
            "--set",
            "sim.dt=0.001:0.01:1000",
            "--out",
            "{tmp}/o",
        ],
        2,
        "--set",
    ),
    (["sweep", "paper", "--set", "nosuch.key=1", "--out", "{tmp}/o"], 2, "nosuch.key"),
    (["sweep", "paper", "--set", "simulation.dt=1", "--out", "{tmp}/o"], 2, "sections"),
    (["sweep", "paper", "--set", "sim.dt=abc", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["sweep", "paper", "--set", "control.k=", "--out", "{tmp}/o"], 2, "--set"),
    (["sweep", "paper", "--set", "control.k", "--out", "{tmp}/o"], 2, "--set"),
    (["sweep", "paper", "--set", "control.k=1,1", "--out", "{tmp}/o"], 2, "--set"),
    (["sweep", "paper", "--set", "control.k=-1", "--out", "{tmp}/o"], 2, "control.k"),
    (["sweep", "paper", "--set", "sim.dt=0.5", "--out", "{tmp}/o"], 2, "sim.dt"),
    (["sweep", "paper", "--set", "followers.count=4.5", "--out", "{tmp}/o"], 2, "--set"),
    (["sweep", "paper", "--workers", "0"], 2, "--workers"),
    (["sweep", "paper", "--seeds", "0"], 2, "--seeds"),
    (["sweep", "paper", "--plan", "bogus"], 2, "--plan"),
    (["sweep", "paper", "--out", "{file}"], 2, "--out"),
    (["sweep", "paper", "--connect-timeout", "-1"], 2, "--connect-timeout"),
    (["sweep", "nosuch"], 2, "scenario"),
    # bench: caps before any run
    (["bench", "paper", "--iterations", BIG, "--out", "{tmp}/o"], 2, "MAX_ITERATIONS"),
    (["bench", "paper", "--iterations", "0"], 2, "--iterations"),
    (["bench", "paper", "--iterations", "a,b"], 2, "--iterations"),
    (["bench", "paper", "--iterations", "1000,1000"], 2, "--iterations"),
    (["bench", "paper", "--runs", "0"], 2, "--runs"),
    (["bench", "paper", "--runs", BIG], 2, "--runs"),
    (["bench", "paper", "--time-limit", "0"], 2, "--time-limit"),
    (["bench", "paper", "--time-limit", "1e300"], 2, "MAX_TIME_LIMIT"),
    (["bench", "paper", "--time-limit", "1", "--iterations", "1000"], 2, "--iterations"),
    (["bench", "paper", "--planners", "nosuch", "--out", "{tmp}/o"], 2, "nosuch"),
    (["bench", "paper", "--planners", "", "--out", "{tmp}/o"], 2, "planners"),
    (["bench", "paper", "--seed", "-1"], 2, "--seed"),
    (["bench", "paper", "--out", "{file}"], 2, "--out"),
    (["bench", "nosuch"], 2, "scenario"),
    # the top level
    ([], 2, "COMMAND"),
    (["nosuch"], 2, "nosuch"),
    (["-vvv", "nosuch"], 2, "nosuch"),
]

CASES = OPTION_CASES + FILE_CASES


def _materialise(argv: list[str], tmp: Path) -> list[str]:
    (tmp / "adir").mkdir(exist_ok=True)
    (tmp / "afile").write_text("not a directory\n")
    out = []
    for a in argv:
        if a.startswith("{bad:"):
            name = a[5:-1]
            content = BAD_FILES[name]
            path = tmp / f"{name}.toml"
            if isinstance(content, bytes):
                path.write_bytes(content)
            else:
                path.write_text(content if isinstance(content, str) else dumps_toml(content))
            a = str(path)
        out.append(
            a.replace("{tmp}", str(tmp))
            .replace("{dir}", str(tmp / "adir"))
            .replace("{file}", str(tmp / "afile"))
        )
    return out


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``main(argv)`` -> (status, stdout, stderr); argparse's SystemExit included."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _files(tmp: Path) -> set[str]:
    return {str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()}


def _ids(case) -> str:
    argv = " ".join(case[0])
    return argv if len(argv) < 70 else argv[:67] + "..."


def test_enough_cases():
    assert len(CASES) >= 150
    commands = {c[0][0] if c[0] else "" for c in CASES}
    assert {"scenario", "plan", "gain", "figure", "simulate", "bench", "sweep"} <= commands


@pytest.mark.parametrize(("argv", "status", "needle"), CASES, ids=[_ids(c) for c in CASES])
def test_hostile_input(argv, status, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    real = _materialise(argv, tmp_path)
    before = _files(tmp_path)
    code, out, err = run(real, capsys)
    lines = err.strip().splitlines()
    assert code == status, (code, err)
    assert 1 <= len(lines) <= 2, err
    assert "Traceback" not in err and not re.search(r"\b[A-Z][a-z]+(Error|Exception)\b", err)
    assert needle in err, err
    assert max(len(line) for line in lines) < 1000, "echoed values are capped"
    assert out == "", f"partial output: {out!r}"
    assert _files(tmp_path) == before, "a failed command wrote files"
    if real and real[0] in JSON_COMMANDS:
        code, out, err = run([*real, "--json"], capsys)
        assert code == status
        assert "Traceback" not in err and 1 <= len(err.strip().splitlines()) <= 2
        obj = json.loads(out)
        assert set(obj) == {"error"}
        assert set(obj["error"]) == {"kind", "field", "message"}
        assert obj["error"]["kind"] == ("input" if status == 2 else "run")
        assert obj["error"]["message"]


# --------------------------------------------------------------------------- the fixes


def test_echoed_values_are_capped(capsys):
    code, _, err = run(
        ["gain", *C, "--edges", "0-1," + ",".join(f"{i}-{i}x" for i in range(9999))], capsys
    )
    assert code == 2 and len(err) < 3 * MAX_ECHO + 200
    code, _, err = run(
        ["gain", *C, "--edges", "0-1,1-3" + ",5-6" * 20000, "--no-switching"], capsys
    )
    assert code == 2 and "..." in err and len(err) < 600


def test_negative_coefficients_parse(capsys):
    code, out, err = run(["gain", "--num", "-1,1", "--den", "1,1", *E, "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["num"] == [-1.0, 1.0]
    code, out, _ = run(["gain", "--num", "1", "--den", "1,2,1", *E, "--weights", "-1,1"], capsys)
    assert code == 2  # a negative weight still fails, as a weight


def test_conditionally_stable_verdicts_do_not_contradict(capsys):
    argv = ["gain", "--num", "1,0.2,0.01", "--den", "1,1,0,0", "--edges", "0-1", "--k", "1"]
    code, out, _ = run(argv, capsys)
    assert code == 0
    assert "stable k       (0.0625, inf)" in out
    assert "EXCEEDED     k = 1 >= k* = 0" not in out
    assert "BEYOND k*" in out and "closed loop  stable" in out
    code, out, _ = run([*argv[:-1], "0.01"], capsys)  # below the interval: unstable, says so
    assert "closed loop  UNSTABLE" in out and "EXCEEDED" in out


def test_scenario_check_prints_what_it_checked(capsys):
    code, out, _ = run(["scenario", "check", "paper"], capsys)
    assert code == 0
    for label in ("schema", "size", "leader", "followers", "gain", "dt"):
        assert any(line.split()[0] == label for line in out.splitlines()[1:]), label
    assert "goal reachable" in out and "SNI" in out


def test_a_directory_does_not_shadow_a_builtin(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    code, out, _ = run(["scenario", "check", "paper"], capsys)
    assert code == 0 and out.startswith("paper: ok")
    (tmp_path / "paper").rmdir()
    (tmp_path / "paper").write_text(dumps_toml(_with(name="mine", followers__count=3)))
    code, out, _ = run(["scenario", "check", "paper"], capsys)  # a FILE named paper wins
    assert code == 0 and "3 followers" in out


FAST = ["--duration", "0.3"]


def _fast_file(tmp: Path, **changes) -> str:
    path = tmp / "fast.toml"
    path.write_text(dumps_toml(_with(planner__iterations=1000, **changes)))
    return str(path)


def test_scenario_name_is_a_label_not_a_path(tmp_path, monkeypatch, capsys):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    f = _fast_file(tmp_path, name="../../escape_dir")
    code, _, err = run(["simulate", f, *FAST, "--no-figures"], capsys)
    assert code == 0, err
    assert (work / "out" / "escape_dir" / "summary.json").is_file()
    assert not (tmp_path / "escape_dir").exists()


def test_reused_out_holds_one_run(tmp_path, capsys):
    f = _fast_file(tmp_path)
    out = tmp_path / "X"
    assert run(["simulate", f, *FAST, "--out", str(out), "--seed", "1"], capsys)[0] == 0
    assert (out / "snapshots.png").is_file()
    (out / ".results.npz.killed.npz").write_bytes(b"x" * 1000)  # left by a killed run
    (out / "notes.txt").write_text("mine")
    code, _, err = run(
        ["simulate", f, *FAST, "--out", str(out), "--seed", "2", "--no-figures"], capsys
    )
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "controller_states.npy",
        "notes.txt",
        "positions.npy",
        "results.npz",
        "scenario.toml",
        "summary.json",
    ]
    assert json.loads((out / "summary.json").read_text())["seed"] == 2


def test_unstable_gain_failure_blames_the_gain(tmp_path, capsys):
    f = _fast_file(tmp_path, control__k=100.0)
    code, _, err = run(
        [
            "simulate",
            f,
            "--duration",
            "5",
            "--allow-unstable-gain",
            "--out",
            str(tmp_path / "o"),
            "--no-figures",
        ],
        capsys,
    )
    assert code == 1, err
    assert "control.k" in err and "smaller dt" not in err and len(err.splitlines()) <= 2


def test_stdout_write_errors_are_one_line():
    for cmd in (["scenario", "show", "paper"], ["scenario", "list"]):
        with open("/dev/full", "w") as full:
            proc = subprocess.run(
                [LEADFOLLOW, *cmd], stdout=full, stderr=subprocess.PIPE, text=True, timeout=60
            )
        assert proc.returncode == 1
        assert proc.stderr.count("\n") == 1 and "No space left" in proc.stderr
    proc = subprocess.run(
        f"{LEADFOLLOW} scenario show paper | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0 and proc.stderr == ""


@pytest.mark.parametrize("delay", [0.2, 0.3, 0.6])
def test_ctrl_c_during_start_up(delay):
    """SIGINT while the interpreter imports the heavy libraries: one line, exit 130."""
    proc = subprocess.Popen(
        [LEADFOLLOW, "gain", "paper"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **FOREGROUND,  # SIGINT at its default even when the suite runs as a background job
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:  # pragma: no cover - finished before the signal
        pytest.skip("finished before the signal")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines() == ["leadfollow gain: interrupted"]


@pytest.mark.parametrize("chain", ["cause", "context"])
@pytest.mark.parametrize(
    "wrapper",
    [
        (ImportError, "initialization failed"),  # seen with scipy.spatial under load
        (RuntimeError, "Error calling __set_name__ on 'deprecate_privatize_attribute'"),  # mpl
    ],
    ids=["extension-init", "class-body"],
)
def test_ctrl_c_inside_an_import_is_an_interruption(monkeypatch, capsys, chain, wrapper):
    """A SIGINT during an import can surface as another exception chained to the
    ``KeyboardInterrupt`` (a C extension's initialisation, a class body's ``__set_name__``):
    one line, exit 130."""
    import leadfollow.sim.cli as cli

    def interrupted_import(argv, as_json):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            err = wrapper[0](wrapper[1])  # a new instance: no chain left from another case
            if chain == "cause":
                raise err from ki
            raise err  # noqa: B904 - the implicit chain (__context__) is what is tested

    monkeypatch.setattr(cli, "_main", interrupted_import)
    assert cli.main(["gain", "paper"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["leadfollow gain: interrupted"]


@pytest.mark.parametrize("error", [ImportError, RuntimeError])
def test_an_error_that_is_not_an_interruption_still_raises(monkeypatch, error):
    import leadfollow.sim.cli as cli

    def broken(argv, as_json):
        raise error("no module named nothing")

    monkeypatch.setattr(cli, "_main", broken)
    with pytest.raises(error, match="nothing"):
        cli.main(["gain", "paper"])


def test_an_error_raised_from_none_during_an_interrupt_still_raises(monkeypatch):
    """``raise ... from None`` ends the chain (as Python prints it): a real fault raised while
    a KeyboardInterrupt unwinds is not reported as the interruption."""
    import leadfollow.sim.cli as cli

    def broken(argv, as_json):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("a real fault") from None

    monkeypatch.setattr(cli, "_main", broken)
    with pytest.raises(RuntimeError, match="a real fault"):
        cli.main(["gain", "paper"])


def _limited(limit_bytes: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return apply


ABSURD = [
    (["simulate", "paper", "--followers", "1000000000"], "followers.count"),
    (["simulate", "paper", "--followers", BIG], "followers.count"),
    (["simulate", "paper", "--dt", "1e-12"], "sim.dt"),
    (["simulate", "paper", "--duration", "1e9"], "sim.duration"),
    # 20 M steps of 10 000 followers streamed every step: ~9.6 TB of positions, refused on disk
    (["simulate", "swarm10k", "--duration", "200000", "--record-every", "1"], "record_every"),
    (["sweep", "paper", "--seeds", "1000000000"], "--seeds"),
    (["sweep", "paper", "--set", "sim.dt=1e-12"], "sim.dt"),
    (["gain", *C, "--edges", f"0-{BIG}"], "edges"),
    (["gain", *C, *E, "--followers", "100000"], "followers"),
    (["bench", "paper", "--iterations", BIG], "--iterations"),
]


def test_absurd_sizes_refused_fast_without_allocating(tmp_path):
    """Under a 1.5 GB address-space limit, every absurd size is refused quickly (no
    MemoryError, no "Unable to allocate"), naming the field."""
    limit = 1_500 * 2**20
    started = []
    for argv, field in ABSURD[::3]:  # a few in real processes (start-up is slow), all below
        proc = subprocess.Popen(
            [LEADFOLLOW, *argv, "--out", str(tmp_path / "o")]
            if argv[0] != "gain"
            else [LEADFOLLOW, *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=_limited(limit),
            env={**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
        )
        started.append((argv, field, proc))
    for argv, field, proc in started:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (argv, err)
        assert field in err and "allocate" not in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1, err
    # the refusal itself, in process under an address-space limit 1 GiB above what this
    # process already maps: each is refused at once, long before anything could be allocated
    vm = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (vm + 2**30, hard))
    try:
        for timed in (False, True):  # the first pass imports the commands' modules
            for argv, _ in ABSURD:
                t0 = time.perf_counter()
                try:
                    code = main(
                        [*argv, "--out", str(tmp_path / "o")] if argv[0] != "gain" else argv
                    )
                except SystemExit as exc:
                    code = exc.code
                assert code == 2, argv
                assert not timed or time.perf_counter() - t0 < 2.0, argv
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
