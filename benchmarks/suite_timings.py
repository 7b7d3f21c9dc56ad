"""Wall times the test suite used to assert, measured and printed here instead.

Timed assertions inside unit tests flake on a loaded machine (the suite shares 2 cores with other
jobs), so the tests check behaviour only and this script prints the numbers, each beside the
budget the test used to enforce:

* ``plan, time limit only``: ``plan_scenario(paper, iterations=0, time_limit=1.0)``, the seconds
  OMPL reports (budget 3 s: the time limit is honoured);
* ``exact shortest path``: :func:`leadfollow.planner.optimal.shortest_path` on a 4-disk layout of
  the paper's workspace, best of 3 (budget 0.1 s);
* ``sweep, unreachable scheduler``: ``leadfollow sweep ... --scheduler tcp://127.0.0.1:9
  --connect-timeout 1``, which must fail with exit 2 (budget 10 s: the timeout is honoured);
* ``notebook <name>``: executing ``notebooks/planner_benchmarking.ipynb`` (budget 60 s) and
  ``notebooks/sni_gain_analysis.ipynb`` (budget 120 s) with nbclient in this interpreter.

Run ``python benchmarks/suite_timings.py [--skip-notebooks] [--json]``. The exit status is 0
whatever the times are: this script reports, it does not judge.

Examples
--------
>>> row = time_shortest_path(repeats=1)
>>> row["name"], row["budget_s"], row["seconds"] > 0
('exact shortest path', 0.1, True)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _row(name: str, seconds: float, budget: float, **extra: Any) -> dict[str, Any]:
    return {"name": name, "seconds": seconds, "budget_s": budget, **extra}


def time_plan_time_limit() -> dict[str, Any]:
    """OMPL with a 1 s time limit and no iteration budget (the paper scenario)."""
    from leadfollow.sim.planning import plan_scenario
    from leadfollow.sim.scenario import load_scenario

    res = plan_scenario(load_scenario("paper"), iterations=0, time_limit=1.0)
    return _row("plan, time limit only", res.seconds, 3.0, iterations=res.iterations)


def time_shortest_path(repeats: int = 3) -> dict[str, Any]:
    """The exact shortest path among 4 disks in [0, 50]^2, best of ``repeats``."""
    import numpy as np
    from leadfollow.planner.geometry import Workspace
    from leadfollow.planner.optimal import shortest_path

    ws = Workspace(
        lower=(0, 0),
        upper=(50, 50),
        centers=[(12, 15), (30, 22), (22, 36), (40, 40)],
        radii=[5, 6, 4, 4],
    )
    s, g = np.array([0.0, 0.0]), np.array([49.0, 49.0])
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        shortest_path(ws, s, g)
        best = min(best, time.perf_counter() - t0)
    return _row("exact shortest path", best, 0.1)


def time_sweep_unreachable_scheduler() -> dict[str, Any]:
    """``leadfollow sweep`` against a scheduler that is not there, with a 1 s connect timeout."""
    exe = str(Path(sys.executable).with_name("leadfollow"))
    unreachable = ["--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [exe, "sweep", "paper", "--out", str(Path(tmp) / "o"), *unreachable],
            capture_output=True,
            text=True,
            timeout=300,
        )
        seconds = time.perf_counter() - t0
    return _row("sweep, unreachable scheduler", seconds, 10.0, exit_status=proc.returncode)


def time_notebook(name: str, budget: float) -> dict[str, Any]:
    """Execute ``notebooks/<name>`` in this interpreter (a kernel spec pointing at it)."""
    import nbclient
    import nbformat

    path = ROOT / "notebooks" / name
    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "kernels" / "python3"
        spec.mkdir(parents=True)
        argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
        (spec / "kernel.json").write_text(
            json.dumps({"argv": argv, "display_name": "venv", "language": "python"})
        )
        env = {"JUPYTER_PATH": tmp, "MPLBACKEND": "Agg"}
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            client = nbclient.NotebookClient(
                nb,
                kernel_name="python3",
                timeout=900,
                resources={"metadata": {"path": str(path.parent)}},
            )
            t0 = time.perf_counter()
            client.execute()
            seconds = time.perf_counter() - t0
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    return _row(f"notebook {name}", seconds, budget)


def run(notebooks: bool = True) -> list[dict[str, Any]]:
    """Every timing, in the order printed."""
    rows = [time_plan_time_limit(), time_shortest_path(), time_sweep_unreachable_scheduler()]
    if notebooks:
        rows.append(time_notebook("planner_benchmarking.ipynb", 60.0))
        rows.append(time_notebook("sni_gain_analysis.ipynb", 120.0))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-notebooks", action="store_true", help="skip the two notebooks")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    rows = run(notebooks=not args.skip_notebooks)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'what':<45} {'seconds':>9} {'budget':>8}  within")
    for r in rows:
        within = "yes" if r["seconds"] <= r["budget_s"] else "NO"
        print(f"{r['name']:<45} {r['seconds']:>9.3f} {r['budget_s']:>8g}  {within}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
