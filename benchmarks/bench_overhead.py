"""Overhead of ``leadfollow bench``: the command's wall time against the sum of the planners' own
solve times (OMPL's ``time`` run property in time-budget mode, ``plan``'s solve time in
iteration mode), and where the difference goes.

Runs the real command in a subprocess (with ``--json`` and a temporary ``--out``), so the wall
time includes the interpreter start, the worker process, OMPL's Benchmark around every run, the
incremental log/CSV writes, the database and the figures. Prints the ratio and a breakdown:

* start-up: interpreter, imports, scenario and exact optimum (command wall minus library wall);
* worker start: spawning the worker interpreter until it has imported OMPL;
* per run, outside the solve, split (time-budget mode) into OMPL's Benchmark (the
  ``Benchmark.benchmark`` call minus the solve and minus our events: planner set-up,
  ``SimpleSetup::print``, which samples states for its statistics, the checks of the solution
  -- ``check``, clearance, smoothness -- and the planner data) and ours (building the space
  information and the SimpleSetup, the pre-run reseeding with its throw-away planner, the
  post-run path join, reading the recorded experiment). In iteration mode it is ``plan``'s
  set-up and exact optimum around its solve;
* between runs: receiving the record, rewriting the log and the CSVs (atomically, fsync);
* final files: the SQLite database (OMPL's ``readBenchmarkLog``) and the figures (Matplotlib).

    .venv/bin/python benchmarks/bench_overhead.py [--scenario paper] [--runs 5]
        [--time-limit 1 | --iterations 1000,2000,3000,5000] [--planners rrtstar,...]

Examples
--------
>>> row = measure("paper", runs=1, time_limit=0.1, planners="rrtstar")  # doctest: +SKIP
>>> row["ratio"] > 1  # doctest: +SKIP
True
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["measure", "report"]

LEADFOLLOW = str(Path(sys.executable).with_name("leadfollow"))


def measure(
    scenario: str = "paper",
    *,
    runs: int = 5,
    time_limit: float | None = None,
    iterations: str | None = None,
    planners: str | None = None,
    seed: int = 1,
) -> dict:
    """Run ``leadfollow bench`` once and return its timings (seconds)."""
    with tempfile.TemporaryDirectory(prefix="bench-overhead-") as out:
        argv = [LEADFOLLOW, "bench", scenario, "--runs", str(runs), "--seed", str(seed)]
        argv += ["--json", "--out", out]
        if iterations:
            argv += ["--iterations", iterations]
        elif time_limit is not None:
            argv += ["--time-limit", str(time_limit)]
        if planners:
            argv += ["--planners", planners]
        start = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"leadfollow bench failed ({proc.returncode}): {proc.stderr.strip()}")
    data = json.loads(proc.stdout)
    solve = sum(r["seconds"] for r in data["runs"])
    run_walls = sum(r["wall_seconds"] for r in data["runs"])
    timed = [r for r in data["runs"] if r.get("wall_parts")]
    ompl_benchmark = sum(
        r["wall_parts"]["benchmark"] - r["wall_parts"]["events"] - r["seconds"] for r in timed
    )
    timings = data["timings"]
    return {
        "command": " ".join(["leadfollow", *argv[1:]]),
        "runs": len(data["runs"]),
        "wall": wall,
        "solve": solve,
        "ratio": wall / solve,
        "startup": wall - data["wall_seconds"],
        "worker_start": timings.get("worker_start", 0.0),
        "per_run_outside_solve": run_walls - solve,
        "per_run_ompl_benchmark": ompl_benchmark if timed else None,
        "between_runs": timings.get("runs", 0.0) - run_walls,
        "final_files": timings.get("files", 0.0) + timings.get("figures", 0.0),
        "stderr": proc.stderr,
    }


def report(row: dict) -> str:
    """The printed breakdown of one :func:`measure`."""
    extra = row["wall"] - row["solve"]
    per_run = row["per_run_outside_solve"]
    if row["per_run_ompl_benchmark"] is not None:
        runs_parts = [
            ("per run, OMPL's Benchmark outside the solve", row["per_run_ompl_benchmark"]),
            ("per run, ours (set-up, events, records)", per_run - row["per_run_ompl_benchmark"]),
        ]
    else:
        runs_parts = [("per run outside the solve (plan() set-up, optimum)", per_run)]
    parts = [
        ("start-up (interpreter, imports, scenario, exact optimum)", row["startup"]),
        ("worker start (spawn, import OMPL)", row["worker_start"]),
        *runs_parts,
        ("between runs (records, incremental log + CSVs)", row["between_runs"]),
        ("final files (SQLite via readBenchmarkLog, figures)", row["final_files"]),
    ]
    lines = [
        row["command"],
        f"  wall time of the command      {row['wall']:8.2f} s  ({row['runs']} runs)",
        f"  planners' own solve time      {row['solve']:8.2f} s",
        f"  ratio wall / solve            {row['ratio']:8.3f}",
        f"  overhead                      {extra:8.2f} s, of which:",
    ]
    for label, value in parts:
        per = (
            f"   ({1000 * value / row['runs']:.0f} ms per run)"
            if "per run" in label or "between" in label
            else ""
        )
        lines.append(f"    {label:<66}{value:7.2f} s{per}")
    if row["stderr"]:
        lines.append("  stderr was not empty:\n" + row["stderr"])
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--planners", default=None)
    p.add_argument("--seed", type=int, default=1)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--time-limit", type=float, default=None)
    g.add_argument("--iterations", default=None)
    args = p.parse_args(argv)
    time_limit = args.time_limit if args.iterations is None else None
    if args.iterations is None and time_limit is None:
        time_limit = 1.0
    row = measure(
        args.scenario,
        runs=args.runs,
        time_limit=time_limit,
        iterations=args.iterations,
        planners=args.planners,
        seed=args.seed,
    )
    print(report(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
