"""What the second thread gives, and how much of it is the machine's: the compiled loop's
kernel and a plain memory-bound ``prange`` pass, timed with 1 and 2 threads in alternation.

One short ``leadfollow simulate`` run (the CLI, as a user runs it) gives a final state; then
each of ``--rounds`` rounds times, back to back, with 1 thread and with 2:

* ``kernel``: bare integration steps of the compiled loop on that state
  (:class:`e2e_scaling.KernelCase`, the ``kernel`` column of ``benchmarks/e2e_scaling.py``);
* ``pass``: :func:`e2e_scaling.gather_ceiling`'s pass of the same size (``N`` rows of 35
  sorted random neighbours, a count within a radius: no serial part, nothing shared between
  the threads but the inputs).

Each round prints both gains (1-thread time / 2-thread time). The pass has no serial part, so
its gain is what the machine's second CPU gave in that second; when the two gains rise and
fall together (their correlation is printed at the end), the kernel's gain is bounded by the
machine, not by its own serial work. On the 2-core VM of issue 21 the pass itself moved
between about 1.1x and 2.3x from one round to the next.

Usage::

    .venv/bin/python benchmarks/thread_gain.py                       # swarm10k, 10 000
    .venv/bin/python benchmarks/thread_gain.py --case swarm:1000 --rounds 20
    .venv/bin/python benchmarks/thread_gain.py --case scaled:100000 --rounds 6
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from e2e_scaling import (
    KernelCase,
    RefusedRun,
    case_scenario,
    gather_counts,
    run_cli,
    second_thread_gain,
)
from leadfollow.consensus.jit import set_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="swarm10k:10000", help="SCENARIO:N (default %(default)s)")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of the run")
    ap.add_argument("--rounds", type=int, default=12, help="rounds of 1 and 2 threads")
    args = ap.parse_args()
    name, _, count = args.case.rpartition(":")
    if not name or not count.isdigit() or int(count) < 1:
        ap.error(f"--case: got {args.case!r}; expected SCENARIO:N with N a positive integer")
    if args.rounds < 3:
        ap.error(f"--rounds: got {args.rounds}; expected at least 3")
    if numba.config.NUMBA_NUM_THREADS < 2:
        ap.error(f"needs 2 threads; numba has {numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")
    n = int(count)
    before = set_threads(None)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        try:
            run_cli(case_scenario(name, n, Path(tmp)), n, args.duration, out, "auto", 2)
        except RefusedRun as exc:
            print(f"thread_gain.py: {args.case} not run: {exc}", file=sys.stderr)
            raise SystemExit(1) from None
        k = KernelCase.of(out)
    batch = max(1, min(50, 2_000_000 // max(1, n * 200)))  # steps per kernel call
    gather = gather_counts(n)
    k.steps(batch)  # (compiled, warm)
    call = k.steps(batch) * batch  # seconds per kernel call
    calls = max(3, round(0.04 / call))  # about 40 ms per timing
    reps = max(1, round(calls * call / max(gather.seconds(), 1e-6)))
    print(f"{args.case}: {calls * batch} kernel steps against {reps} passes per timing")
    print(f"{'round':>5} {'kernel':>7} {'pass':>7}")
    ks, ps = [], []
    for r in range(args.rounds):
        ks.append(second_thread_gain(lambda: k.steps(batch), calls))
        ps.append(second_thread_gain(gather.run, reps))
        print(f"{r:>5} {ks[-1]:>6.2f}x {ps[-1]:>6.2f}x", flush=True)
    set_threads(before)
    corr = float(np.corrcoef(ks, ps)[0, 1])
    print(
        f"kernel: median {np.median(ks):.2f}x (from {min(ks):.2f}x to {max(ks):.2f}x); "
        f"pass: median {np.median(ps):.2f}x (from {min(ps):.2f}x to {max(ps):.2f}x); "
        f"correlation {corr:.2f}"
    )


if __name__ == "__main__":
    main()
