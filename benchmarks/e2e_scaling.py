"""End to end: ``leadfollow simulate`` on the large-group scenarios at growing N, as a user runs it.

For each case the CLI runs in its own process (``leadfollow simulate SCENARIO --followers N
--duration T --no-figures --json --out TMP``, the default ``--record-every auto``), so the
figures are those of the user's command:

* set-up before the first step (load, plan, spawn, gain analysis, dt check), from
  ``summary.json``'s ``setup_seconds``, and the process's whole wall time;
* ``simulate``'s cost per step (``step_seconds``: the loop with metrics and recording) next to
  the kernel-only cost per step, measured here on the run's own final state with the same
  neighbour candidates the loop uses (a Verlet list; every pair up to
  ``leadfollow.sim.stepper.ALL_PAIRS_N`` followers): ``kernel`` is the compiled loop's own
  right-hand side, bare integration steps of :func:`leadfollow.sim.stepper.kernel_steps` (what
  ``simulate(loop="compiled")``, the default, integrates), ``py-kernel`` one RK4 step of
  :func:`leadfollow.sim.dynamics.rhs` from Python (what the reference Python loop integrates);
  ``ratio`` is step / kernel;
* the recording stride ``auto`` chose (``every``), the process's peak RSS (``wait4``'s
  ``ru_maxrss``), arrival (time or "no") and collision steps.

The default cases: ``swarm`` at 100 and 1 000 followers, ``swarm10k`` at 10 000 (60 simulated
seconds each) and, at 100 000 followers, ``swarm10k``'s layout rule applied to a formation of
that size (:func:`scaled_swarm`: the workspace, start, goal and obstacle columns grow with the
formation's radius; 10 simulated seconds).

Targets at 10 000 followers on the 2-core machine (issue 9): set-up <= 10 s, per-step cost
<= 1.5x the kernel-only cost, peak RSS <= 2 GB.

Usage::

    .venv/bin/python benchmarks/e2e_scaling.py                     # the default cases
    .venv/bin/python benchmarks/e2e_scaling.py --cases swarm:100,swarm:1000
    .venv/bin/python benchmarks/e2e_scaling.py --cases paper:4 --duration 60
    .venv/bin/python benchmarks/e2e_scaling.py --cases swarm10k:10000 --record-every 1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from leadfollow.consensus.kernels import rate_constants
from leadfollow.consensus.neighbors import refresh_candidates
from leadfollow.sim.dynamics import State, make_params, rhs
from leadfollow.sim.integrator import rk4_step
from leadfollow.sim.results import load_results
from leadfollow.sim.scenario import dumps_toml, load_scenario, with_overrides
from leadfollow.sim.stepper import ALL_PAIRS_N, all_pairs, kernel_steps

LEADFOLLOW = str(Path(sys.executable).with_name("leadfollow"))


class RefusedRun(RuntimeError):
    """The CLI refused or failed the run (its one-line message)."""


def run_cli(
    scenario: str, n: int, duration: float, out: Path, record_every: str = "auto"
) -> tuple[dict, float, float]:
    """Run the CLI; return (summary, wall seconds, peak RSS in MB)."""
    cmd = [LEADFOLLOW, "simulate", scenario, "--followers", str(n), "--duration", str(duration)]
    cmd += ["--record-every", str(record_every), "--no-figures", "--json", "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    stdout, stderr = proc.stdout.read(), proc.stderr.read()  # type: ignore[union-attr]
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RefusedRun(f"exit {proc.returncode}: {stderr.strip() or stdout.strip()}")
    return json.loads(stdout), wall, usage.ru_maxrss / 1024


def scaled_swarm(n: int, path: Path) -> str:
    """Write ``swarm10k`` laid out for ``n`` followers to ``path`` (returns it): the rule that
    lays out swarm10k for 10 000 followers, with the grid formation's radius
    ``R = ceil(spacing sqrt(n / pi))`` (198 there): the leader starts at ``(R + 42, R + 102)``, two
    obstacle columns ``R + 32`` and ``R + 40`` ahead of it hold a disk of radius 1.5 between
    every 8th pair of the grid's rows over 0.93 R either side (none in the leader's band), the
    goal is ``R + 34`` past the second column, and the box ends ``R + 52`` beyond the goal.
    """
    base = load_scenario("swarm10k")
    spacing = base.followers.spacing
    r = spacing * math.sqrt(n / math.pi)
    rr = math.ceil(r)
    sx, yc = rr + 42, rr + 102
    xa, xb = sx + rr + 32, sx + rr + 40
    gx = xb + rr + 34
    top = int(0.93 * r / spacing)
    radius = float(base.workspace.radii[0])
    obstacles = [
        {"center": [float(x), yc + spacing * (m + 0.5)], "radius": radius}
        for x, rem in ((xa, 0), (xb, 4))
        for m in range(-top, top + 1)
        if m % 8 == rem and m != 0
    ]
    sc = with_overrides(
        base,
        {
            "name": f"swarm{n}",
            "description": f"swarm10k laid out for {n} followers (benchmarks/e2e_scaling.py)",
            "workspace.bounds": [[0.0, 0.0], [float(gx + rr + 52), 2.0 * yc]],
            "workspace.obstacles": obstacles,
            "leader.start": [float(sx), float(yc)],
            "leader.goal": [float(gx), float(yc)],
            "followers.count": n,
        },
    )
    path.write_text(dumps_toml(sc.to_dict()), encoding="utf-8")
    return str(path)


def kernel_step_seconds(out: Path, reps: int) -> tuple[float, float]:
    """One step of the closed loop alone on the run's final state (median of ``reps``): the
    compiled loop's right-hand side, and RK4 over :func:`leadfollow.sim.dynamics.rhs`."""
    run = load_results(out)
    sc = run.scenario
    # the paper's law (a relay run's packets are not recorded): the kernel cost of direct mode
    params = dataclasses.replace(make_params(sc), leader_info="direct")
    pos = np.asarray(run.positions[-1])
    z = np.asarray(run.arrays["controller_states"][-1])
    state = State.pack(pos[0], pos[1:], z)
    wp = np.asarray(run.waypoints[-1])
    cand = refresh_candidates(None, state.x, params.rho, 1.0)

    def f(t: float, s: State) -> State:
        return rhs(t, s, params, wp, neighbors=cand)

    rk4_step(f, 0.0, state, sc.sim.dt)  # warm-up (JIT, caches)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        rk4_step(f, 0.0, state, sc.sim.dt)
        times.append(time.perf_counter() - t0)
    n, d = state.n, state.dim
    consts = rate_constants(params, d)  # the run's own constants (leader repulsion, walls)
    i, j = all_pairs(n) if n <= ALL_PAIRS_N else (cand.i, cand.j)
    rk4 = sc.sim.integrator == "rk4"
    y = state.flat.copy()
    kernel_steps(y, n, i, j, wp, consts, sc.sim.dt, rk4=rk4)  # warm-up (JIT cache)
    batch = max(1, min(200, 20_000_000 // max(1, n * 200)))  # steps per timed call
    compiled = []
    for _ in range(reps):
        y = state.flat.copy()
        t0 = time.perf_counter()
        kernel_steps(y, n, i, j, wp, consts, sc.sim.dt, rk4=rk4, steps=batch)
        compiled.append((time.perf_counter() - t0) / batch)
    return float(np.median(compiled)), float(np.median(times))


DEFAULT_CASES = "swarm:100,swarm:1000,swarm10k:10000,scaled:100000"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--cases",
        default=DEFAULT_CASES,
        help="comma-separated SCENARIO:N; SCENARIO 'scaled' is swarm10k laid out for N "
        f"(default {DEFAULT_CASES})",
    )
    ap.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds (default: 60 up to 10 000 followers, 10 above)",
    )
    ap.add_argument("--reps", type=int, default=30, help="kernel-only repetitions")
    ap.add_argument(
        "--record-every", default="auto", help="the CLI's --record-every (default auto, the CLI's)"
    )
    args = ap.parse_args()
    print(
        f"{'scenario':>12} {'N':>7} {'T (s)':>6} {'setup (s)':>9} {'wall (s)':>8} "
        f"{'step (ms)':>9} {'kernel (ms)':>11} {'ratio':>6} {'py-kernel (ms)':>14} "
        f"{'every':>5} {'peak RSS (MB)':>13}  arrival, collisions"
    )
    for case in args.cases.split(","):
        name, _, count = case.rpartition(":")
        n = int(count)
        duration = args.duration or (60.0 if n <= 10_000 else 10.0)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            scenario = scaled_swarm(n, Path(tmp) / "scaled.toml") if name == "scaled" else name
            try:
                summary, wall, rss = run_cli(scenario, n, duration, out, args.record_every)
            except RefusedRun as exc:  # e.g. a formation that does not fit the workspace
                print(f"{name:>12} {n:>7} {duration:>6g}  not run: {exc}", flush=True)
                continue
            kernel, py_kernel = kernel_step_seconds(out, args.reps)
        step = summary["step_seconds"]
        arrival = f"{summary['arrival_time']:.1f} s" if summary["arrived"] else "no"
        print(
            f"{name:>12} {n:>7} {duration:>6g} {summary['setup_seconds']:>9.2f} {wall:>8.1f} "
            f"{1e3 * step:>9.3f} {1e3 * kernel:>11.3f} {step / kernel:>6.2f} "
            f"{1e3 * py_kernel:>14.3f} {summary['record_every']:>5} {rss:>13.0f}  "
            f"{arrival}, {summary['collisions']}",
            flush=True,
        )


if __name__ == "__main__":
    main()
