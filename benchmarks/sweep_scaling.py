"""Sweep throughput: runs per second with 1 and 2 local worker processes and on a Dask
LocalCluster (2 single-threaded worker processes), and the 2-worker speedup over 1.

The sweep is the paper scenario with ``control.k`` in {1, 1.5} times ``--seeds`` seeds, each
run ``--duration`` simulated seconds (RK4, dt = 0.01) on one shared leader path
(``planner.iterations`` 1500). Two rates are printed per configuration:

* ``runs/s``       — runs finished / time from the first run submitted to the last finished
  (after the pool is up, every worker has imported the stack and the path is planned);
* ``runs/s total`` — runs finished / the whole call (pool or cluster start-up included).

``overhead/run`` is the time per run that no worker spent simulating: (workers x ``run s`` -
the runs' own wall times summed) / runs, in milliseconds (dispatch, pickling, result transfer,
journaling, idle workers at the tail). The last lines compare the Dask LocalCluster (2 process
workers) with the local pool of 2 on the same grid: wall time of the whole call and per-run
overhead, best round of each.

``busy`` is the workers' occupancy (the runs' own wall times summed, over workers x ``run s``:
1.00 means no worker ever waited for the driver) and ``s/run`` the median wall time of one
run inside its worker: when two workers are busy throughout yet each run takes longer than
with one, the shortfall is the machine's, not the pool's.

Other processes on the machine take CPU time from the workers. Before every round the
benchmark measures what the machine gives two processes at that moment (two pure-Python busy
loops in parallel against one; 2.0x on two idle cores), so a low speedup can be told apart
from a contended machine. The configurations are run in turn ``--repeats`` times
(interleaved, so a burst of load hits them alike), the best rate of each is reported with the
worst beside it, and the load average around every measurement is printed. The fork server of
the local pool is started by the first local configuration (its start-up counts there) and
reused by the next.

Run ``python benchmarks/sweep_scaling.py [--seeds 20] [--duration 2] [--repeats 3]
[--no-dask]``.

Examples
--------
>>> rows = run(seeds=1, duration=0.05, configs=(("local", 1),))
>>> rows[0]["runs"]
2
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from leadfollow.sim.scenario import load_scenario, with_overrides
from leadfollow.sim.sweep.driver import run_sweep
from leadfollow.sim.sweep.executors import have_dask
from leadfollow.sim.sweep.grid import build_sweep
from leadfollow.sim.sweep.journal import read_journal

CONFIGS = (("local", 1), ("local", 2), ("dask", 2))


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_speedup(n: int = 10_000_000) -> float:
    """What two processes get out of this machine right now: the throughput of two copies of a
    pure-Python busy loop run in parallel over one run alone (2.0 on two idle cores)."""
    import multiprocessing

    one = _burn(n)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1000, 1000])  # start both workers before timing
        t0 = time.perf_counter()
        pool.map(_burn, [n, n], chunksize=1)
        two = time.perf_counter() - t0
    return 2 * one / two


def run(
    *, seeds: int = 20, duration: float = 2.0, configs=CONFIGS, iterations: int = 1500
) -> list[dict]:
    """One sweep per configuration (fresh output directory each); returns one row each."""
    base = with_overrides(
        load_scenario("paper"), {"sim.duration": duration, "planner.iterations": iterations}
    )
    sweep = build_sweep(base, ["control.k=1,1.5"], seeds=seeds)
    rows = []
    for kind, workers in configs:
        with tempfile.TemporaryDirectory(prefix="sweep-bench-") as out:
            load0 = os.getloadavg()[0]
            rep = run_sweep(
                sweep, out, workers=workers, scheduler="local" if kind == "dask" else None
            )
            load1 = os.getloadavg()[0]
            in_worker = [r["wall_seconds"] for r in read_journal(out)]
        rows.append(
            {
                "config": f"{kind} x{workers}",
                "runs": rep.ran,
                "failed": rep.failed,
                "run_seconds": rep.run_seconds,
                "startup_seconds": rep.startup_seconds,
                "seconds": rep.seconds,
                "runs_per_second": rep.runs_per_second,
                "runs_per_second_total": rep.ran / rep.seconds,
                "busy": sum(in_worker) / (workers * rep.run_seconds),
                "overhead_ms": 1e3 * (workers * rep.run_seconds - sum(in_worker)) / rep.ran,
                "median_run": statistics.median(in_worker),
                "load_before": load0,
                "load_after": load1,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per k value (2 k values)")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved trials per config")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster")
    args = ap.parse_args(argv)
    configs = [c for c in CONFIGS if not (c[0] == "dask" and (args.no_dask or not have_dask()))]
    if len(configs) < len(CONFIGS) and not args.no_dask:
        print("dask.distributed not installed: skipping the LocalCluster (leadfollow[dask])")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(
        f"paper scenario, 2 k values x {args.seeds} seeds = {2 * args.seeds} runs of "
        f"{args.duration:g} s (dt 0.01, RK4), one shared path; {cpus} CPUs"
    )
    print(
        f"{'config':<9} {'runs':>5} {'runs/s':>7} {'run s':>7} {'startup s':>9} "
        f"{'total s':>8} {'runs/s total':>12} {'busy':>5} {'s/run':>6} {'ovh/run ms':>10} "
        f"{'load before/after':>18}"
    )
    trials: dict[str, list[dict]] = {}
    machine: list[float] = []
    for _ in range(args.repeats):
        machine.append(machine_speedup())
        print(f"machine: 2 busy-loop processes at {machine[-1]:.2f}x one", flush=True)
        for r in run(seeds=args.seeds, duration=args.duration, configs=configs):
            trials.setdefault(r["config"], []).append(r)
            print(
                f"{r['config']:<9} {r['runs']:>5} {r['runs_per_second']:>7.2f} "
                f"{r['run_seconds']:>7.1f} {r['startup_seconds']:>9.1f} {r['seconds']:>8.1f} "
                f"{r['runs_per_second_total']:>12.2f} {r['busy']:>5.2f} {r['median_run']:>6.3f} "
                f"{r['overhead_ms']:>10.1f} "
                f"{r['load_before']:>8.2f} / {r['load_after']:<7.2f}",
                flush=True,
            )
    best = {c: max(t, key=lambda r: r["runs_per_second"]) for c, t in trials.items()}
    worst = {c: min(t, key=lambda r: r["runs_per_second"]) for c, t in trials.items()}
    print(f"best of {args.repeats} (worst):")
    for c in best:
        print(
            f"  {c:<9} {best[c]['runs_per_second']:.2f} runs/s ({worst[c]['runs_per_second']:.2f})"
        )
    if "local x1" in best and "local x2" in best:
        one, two = best["local x1"], best["local x2"]
        print(
            f"2-worker speedup over 1 (best of {args.repeats} each): "
            f"{two['runs_per_second'] / one['runs_per_second']:.2f}x; target >= 1.8x; the "
            f"machine itself gave two processes {min(machine):.2f}x-{max(machine):.2f}x "
            "meanwhile (2.00x when idle)"
        )
    if "local x2" in best and "dask x2" in best:
        for c in ("local x2", "dask x2"):
            walls = [r["seconds"] for r in trials[c]]
            ovh = [r["overhead_ms"] for r in trials[c]]
            print(
                f"{c:<9} wall {min(walls):.1f} s (worst {max(walls):.1f} s, start-up "
                f"{best[c]['startup_seconds']:.1f} s), per-run overhead {min(ovh):.1f} ms "
                f"(worst {max(ovh):.1f} ms)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
