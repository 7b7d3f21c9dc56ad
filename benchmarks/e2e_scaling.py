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

Threads (issue 21): ``--threads 1,2`` runs each case once per count (the CLI's ``--threads``)
and first prints the machine's ceiling (a compute-bound ``prange`` loop with 1 and 2 threads);
with both 1 and 2 in the list, each case then prints what the second thread gave its step and
its kernel, next to what it gives a memory-bound ``prange`` pass of the case's size measured
right after (:func:`gather_ceiling`: on a VM whose second CPU is shared, that varies by the
minute, and the loop's gain follows it);
``--baseline CLI`` also runs each case with another checkout's ``leadfollow`` (a git worktree
of an older commit with its own venv), back to back; ``--split`` prints the kernel's time split
(the candidate pairs, the obstacles, the rest; the loop's metrics, rebuilds and recording are
``step - kernel``). Case ``denseK:N`` is swarm10k's field (laid out for N) with K small disks
(:func:`dense_field`).

Usage::

    .venv/bin/python benchmarks/e2e_scaling.py                     # the default cases
    .venv/bin/python benchmarks/e2e_scaling.py --cases swarm:100,swarm:1000
    .venv/bin/python benchmarks/e2e_scaling.py --cases paper:4 --duration 60
    .venv/bin/python benchmarks/e2e_scaling.py --cases swarm10k:10000 --record-every 1
    .venv/bin/python benchmarks/e2e_scaling.py --cases swarm10k:10000,dense1000:10000 \
        --duration 10 --threads 1,2 --split --baseline ../wt/base/.venv/bin/leadfollow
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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.consensus.adjacency import build_adjacency
from leadfollow.consensus.jit import set_threads
from leadfollow.consensus.kernels import obstacle_reach2, rate_constants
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
    scenario: str,
    n: int,
    duration: float,
    out: Path,
    record_every: str = "auto",
    threads: int | None = None,
    cli: str = LEADFOLLOW,
) -> tuple[dict, float, float]:
    """Run the CLI (``cli``: another checkout's, for a back-to-back comparison); return
    (summary, wall seconds, peak RSS in MB)."""
    cmd = [cli, "simulate", scenario, "--followers", str(n), "--duration", str(duration)]
    cmd += ["--record-every", str(record_every), "--no-figures", "--json", "--out", str(out)]
    if threads is not None:
        cmd += ["--threads", str(threads)]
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
    The planner gets ``max(3000, 6 ceil(|goal - start| / range))`` iterations: 3000 up to
    100 000 followers (swarm10k's), 8052 at 1 000 000, where swarm10k's 3000 end short of
    the goal in the larger box.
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
            "planner.iterations": max(
                base.planner.iterations, 6 * math.ceil((gx - sx) / base.planner.range)
            ),
        },
    )
    path.write_text(dumps_toml(sc.to_dict()), encoding="utf-8")
    return str(path)


@dataclasses.dataclass(frozen=True)
class KernelCase:
    """The compiled loop's bare integration steps on a run's final state, with the
    candidate pairs (and, above ``ALL_PAIRS_N`` followers, the rows and obstacle lists of the
    threaded passes) the loop would use: what :func:`kernel_step_seconds` times."""

    state: State
    waypoint: np.ndarray
    consts: Any
    i: np.ndarray
    j: np.ndarray
    adj: Any
    rk4: bool
    dt: float

    @property
    def n(self) -> int:
        return self.state.n

    @classmethod
    def of(cls, out: Path, run: Any = None, params: Any = None, state: Any = None,
           wp: Any = None, cand: Any = None) -> KernelCase:  # fmt: skip
        """From the run in ``out`` (the other arguments: what the caller has loaded already)."""
        if run is None:
            run = load_results(out)
        sc = run.scenario
        if params is None:  # the paper's law (a relay run's packets are not recorded)
            params = dataclasses.replace(make_params(sc), leader_info="direct")
        if state is None:
            pos = np.asarray(run.positions[-1])
            z = np.asarray(run.arrays["controller_states"][-1])
            state = State.pack(pos[0], pos[1:], z)
        wp = np.asarray(run.waypoints[-1]) if wp is None else wp
        if cand is None:
            cand = refresh_candidates(None, state.x, params.rho, 1.0)
        n, d = state.n, state.dim
        consts = rate_constants(params, d)  # the run's own constants (leader repulsion, walls)
        i, j = all_pairs(n) if n <= ALL_PAIRS_N else (cand.i, cand.j)
        adj = None
        if n > ALL_PAIRS_N:
            xt = np.ascontiguousarray(state.x.T)
            reach2 = obstacle_reach2(consts)
            adj = build_adjacency(i, j, xt, consts.centers, consts.radii, reach2, 0.5)
        return cls(state, wp, consts, i, j, adj, sc.sim.integrator == "rk4", sc.sim.dt)

    def steps(self, count: int, consts: Any = None, i: Any = None, j: Any = None,
              adj: Any = "same") -> float:  # fmt: skip
        """Seconds per step of ``count`` steps from the final state (``consts``, ``i``, ``j``,
        ``adj``: other constants or candidates, e.g. without pairs or obstacles)."""
        c = self.consts if consts is None else consts
        ii, jj = (self.i, self.j) if i is None else (i, j)
        a = self.adj if isinstance(adj, str) else adj
        y = self.state.flat.copy()
        t0 = time.perf_counter()
        kernel_steps(y, self.n, ii, jj, self.waypoint, c, self.dt, rk4=self.rk4, steps=count,
                     adjacency=a)  # fmt: skip
        return (time.perf_counter() - t0) / count


def kernel_step_seconds(out: Path, reps: int, split: bool = False) -> tuple[float, float]:
    """One step of the closed loop alone on the run's final state (median of ``reps``): the
    compiled loop's right-hand side (with the per-follower rows and obstacle lists of the
    threaded passes above ``ALL_PAIRS_N`` followers, as the loop), and RK4 over
    :func:`leadfollow.sim.dynamics.rhs`. ``split`` also prints the kernel's time split."""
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
    k = KernelCase.of(out, run, params, state, wp, cand)
    n, consts, adj = k.n, k.consts, k.adj

    def timed(c: Any, ii: Any, jj: Any, a: Any) -> float:
        k.steps(1, c, ii, jj, a)  # warm-up (JIT)
        batch = max(1, min(200, 20_000_000 // max(1, n * 200)))  # steps per timed call
        return float(np.median([k.steps(batch, c, ii, jj, a) for _ in range(reps)]))

    kernel = timed(consts, k.i, k.j, adj)
    if split:
        none = np.empty(0, dtype=np.intp)
        free = consts._replace(centers=consts.centers[:0], radii=consts.radii[:0])
        free = free._replace(reach2=consts.reach2[:0])
        lone = None  # the same passes with every row empty (threaded above ALL_PAIRS_N)
        if adj is not None:
            lone = adj._replace(ptr=np.zeros_like(adj.ptr), nbr=adj.nbr[:0])
        no_pairs = timed(consts, none, none, lone)
        if lone is not None:
            lone = lone._replace(optr=np.zeros_like(adj.optr), oidx=adj.oidx[:0])
        bare = timed(free, none, none, lone)
        print(
            f"{'':>12} kernel split (ms per step): pairs {1e3 * (kernel - no_pairs):.3f}, "
            f"obstacles {1e3 * (no_pairs - bare):.3f}, controller, leader and RK4 "
            f"{1e3 * bare:.3f}; the loop's metrics, rebuilds and recording "
            "= step - kernel",
            flush=True,
        )
    return kernel, float(np.median(times))


DEFAULT_CASES = "swarm:100,swarm:1000,swarm10k:10000,scaled:100000"


def dense_field(n: int, count: int, path: Path, seed: int = 0) -> str:
    """``swarm10k`` (or its layout for ``n`` followers) with ``count`` small disks (radius
    0.3) at random in the band the group crosses, none within 3 of the leader's line: the
    obstacle-dense case where the index matters. Written to ``path`` (returned)."""
    base = load_scenario(scaled_swarm(n, path) if n != 10_000 else "swarm10k")
    rng = np.random.default_rng(seed)
    (sx, yc), (gx, _) = base.leader.start, base.leader.goal
    r = base.followers.spacing * math.sqrt(n / math.pi)
    obstacles: list[dict] = []
    while len(obstacles) < count:
        x, y = rng.uniform(sx + r + 10.0, gx - 10.0), rng.uniform(yc - r, yc + r)
        if abs(y - yc) > 3.0:
            obstacles.append({"center": [float(x), float(y)], "radius": 0.3})
    sc = with_overrides(base, {"name": f"dense{count}", "workspace.obstacles": obstacles})
    path.write_text(dumps_toml(sc.to_dict()), encoding="utf-8")
    return str(path)


def thread_ceiling() -> str:
    """What a second thread gives on this machine: a compute-bound ``prange`` loop (no memory
    traffic, no serial part) timed with 1 and 2 threads, best and median of 20. On a VM whose
    two CPUs share a core or a host, this bounds any speed-up of the step loop."""
    import numba

    @numba.njit(parallel=True, cache=False)
    def spin(a: np.ndarray) -> None:
        for i in numba.prange(a.shape[0]):
            s = 0.0
            for j in range(2000):
                s += math.sin(a[i] + j)
            a[i] = s

    a = np.random.default_rng(0).random(2000)
    spin(a)
    before = set_threads(None)
    out = []
    for th in (1, 2):
        set_threads(th)
        ts = []
        for _ in range(20):
            t0 = time.perf_counter()
            spin(a)
            ts.append(time.perf_counter() - t0)
        out.append((min(ts), float(np.median(ts))))
    set_threads(before)
    return (
        f"machine ceiling: a compute-bound prange loop runs {out[0][0] / out[1][0]:.2f}x "
        f"faster with 2 threads (best of 20; median {out[0][1] / out[1][1]:.2f}x)"
    )


@dataclasses.dataclass(frozen=True)
class GatherPass:
    """A memory-bound ``prange`` pass of the step loop's shape: ``n`` rows of ``row`` sorted
    random neighbours (swarm10k's mean candidate row), counting those within a radius (the
    degree pass). No serial part: its gain from a second thread is what the machine gives a
    pass of that size at that moment (a measurement, not a bound: one round is noisy)."""

    xt: np.ndarray
    ptr: np.ndarray
    nbr: np.ndarray
    out: np.ndarray
    kernel: Any

    def run(self) -> None:
        self.kernel(self.xt, self.ptr, self.nbr, self.out)

    def seconds(self) -> float:
        """One pass with the current threads (after a warm-up)."""
        self.run()
        t0 = time.perf_counter()
        self.run()
        return time.perf_counter() - t0


def case_scenario(name: str, n: int, tmp: Path) -> str:
    """The scenario (a name or a file written in ``tmp``) of case ``name``: ``scaled`` is
    :func:`scaled_swarm` for ``n``, ``denseK`` :func:`dense_field` with K disks (default
    1000), anything else a built-in name or a TOML path as given."""
    if name == "scaled":
        return scaled_swarm(n, tmp / "scaled.toml")
    if name.startswith("dense"):  # denseK: K small disks in swarm10k's field
        return dense_field(n, int(name[5:] or 1000), tmp / "dense.toml")
    return name


def gather_counts(n: int, row: int = 35) -> GatherPass:
    """The :class:`GatherPass` of ``n`` rows (compiled on first call)."""
    import numba

    @numba.njit(parallel=True, cache=False)
    def count(xt: np.ndarray, ptr: np.ndarray, nbr: np.ndarray, out: np.ndarray) -> None:
        for p in numba.prange(xt.shape[1]):
            c = 0
            for r in range(ptr[p], ptr[p + 1]):
                q = nbr[r]
                t0, t1 = xt[0, p] - xt[0, q], xt[1, p] - xt[1, q]
                c += t0 * t0 + t1 * t1 <= 0.25
            out[p] = c

    rng = np.random.default_rng(0)
    nbr = rng.integers(0, n, (n, row))
    nbr.sort(axis=1)  # in place: one (n, row) array (280 MB at 10^6 rows)
    nbr = nbr.reshape(-1)
    return GatherPass(
        rng.random((2, n)), np.arange(0, n * row + 1, row), nbr, np.zeros(n, np.int64), count
    )


def second_thread_gain(f: Callable[[], object], reps: int) -> float:
    """1-thread time over 2-thread time of ``reps`` calls of ``f``, back to back (each count
    warmed up by one call). Leaves numba at 2 threads: callers restore their count."""
    t = []
    for th in (1, 2):
        set_threads(th)
        f()
        t0 = time.perf_counter()
        for _ in range(reps):
            f()
        t.append(time.perf_counter() - t0)
    return t[0] / t[1]


def gather_ceiling(n: int, rounds: int = 15) -> tuple[float, float]:
    """What a second thread gives :class:`GatherPass` of ``n`` rows now
    (:func:`second_thread_gain` in each of ``rounds`` rounds); the best and the median of the
    rounds' ratios: what the machine gave such a pass just then, to read the loop's gain
    against."""
    g = gather_counts(n)
    batch = max(1, 2_000_000 // g.nbr.size)
    before = set_threads(None)
    ratios = [second_thread_gain(g.run, batch) for _ in range(rounds)]
    set_threads(before)
    return max(ratios), float(np.median(ratios))


def _row(label: str, n: int, duration: float, threads: str, summary: dict, wall: float,
         rss: float, kernel: float, py_kernel: float) -> str:  # fmt: skip
    step = summary["step_seconds"]
    arrival = f"{summary['arrival_time']:.1f} s" if summary.get("arrived") else "no"
    ratio = f"{step / kernel:>6.2f}" if kernel == kernel else f"{'':>6}"
    return (
        f"{label:>12} {n:>7} {duration:>6g} {threads:>7} {summary['setup_seconds']:>9.2f} "
        f"{wall:>8.1f} {1e3 * step:>9.3f} {1e3 * kernel:>11.3f} {ratio} "
        f"{1e3 * py_kernel:>14.3f} {summary['record_every']:>5} {rss:>13.0f}  "
        f"{arrival}, {summary['collisions']}"
    )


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
    ap.add_argument(
        "--threads",
        default="default",
        help="comma-separated --threads values, one run each (default: numba's setting)",
    )
    ap.add_argument(
        "--baseline",
        metavar="CLI",
        help="another checkout's leadfollow executable (e.g. a git worktree's "
        ".venv/bin/leadfollow): each case is also run with it, back to back (its own scenario "
        "files; no kernel timing)",
    )
    ap.add_argument(
        "--split", action="store_true", help="print the kernel's time split for each case"
    )
    args = ap.parse_args()
    if args.threads != "default":
        print(thread_ceiling(), flush=True)
    print(
        f"{'scenario':>12} {'N':>7} {'T (s)':>6} {'threads':>7} {'setup (s)':>9} {'wall (s)':>8} "
        f"{'step (ms)':>9} {'kernel (ms)':>11} {'ratio':>6} {'py-kernel (ms)':>14} "
        f"{'every':>5} {'peak RSS (MB)':>13}  arrival, collisions"
    )
    for case in args.cases.split(","):
        name, _, count = case.rpartition(":")
        n = int(count)
        duration = args.duration or (60.0 if n <= 10_000 else 10.0)
        with tempfile.TemporaryDirectory() as tmp:
            scenario = case_scenario(name, n, Path(tmp))
            base_step = math.nan
            if args.baseline:
                try:
                    got = run_cli(scenario, n, duration, Path(tmp) / "base", args.record_every,
                                  cli=args.baseline)  # fmt: skip
                    base_step = got[0]["step_seconds"]
                    print(_row("baseline", n, duration, "-", *got, math.nan, math.nan))
                except RefusedRun as exc:
                    print(f"{'baseline':>12} {n:>7} {duration:>6g}  not run: {exc}", flush=True)
            costs: dict[str, tuple[float, float]] = {}
            for th in args.threads.split(","):
                threads = None if th == "default" else int(th)
                out = Path(tmp) / f"run{th}"
                try:
                    got = run_cli(scenario, n, duration, out, args.record_every, threads)
                except RefusedRun as exc:  # e.g. a formation that does not fit the workspace
                    print(f"{name:>12} {n:>7} {duration:>6g}  not run: {exc}", flush=True)
                    continue
                if threads is not None:
                    set_threads(threads)
                kernel, py_kernel = kernel_step_seconds(out, args.reps, args.split)
                costs[th] = (got[0]["step_seconds"], kernel)
                print(_row(name, n, duration, th, *got, kernel, py_kernel), flush=True)
            if "1" in costs and "2" in costs:
                best, median = gather_ceiling(n)
                (s1, k1), (s2, k2) = costs["1"], costs["2"]
                print(
                    f"{'':>12} second thread: step {s1 / s2:.2f}x, kernel {k1 / k2:.2f}x; a "
                    f"memory-bound prange pass of {n} rows, right after: {best:.2f}x best, "
                    f"{median:.2f}x median of 15 rounds",
                    flush=True,
                )
            if base_step == base_step and costs:
                print(
                    f"{'':>12} step against the baseline: "
                    + ", ".join(
                        f"{th} threads {s / base_step:.2f}x" for th, (s, _) in costs.items()
                    ),
                    flush=True,
                )


if __name__ == "__main__":
    main()
