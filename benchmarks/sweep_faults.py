"""Sweeps that survive their cluster (issue 22): the fault scenarios of
tests/test_sweep_faults.py, ``--repeats`` times in a row (20 by default), with outcome counts.

Each round runs, on a fresh ``distributed.LocalCluster`` of 2 single-threaded worker processes
hosted by a child process (tests/_dask_faults.py), the sweep ``leadfollow sweep paper --set
control.k=1,1.5 --seeds 4 --set sim.duration=10 --json`` (8 runs) and injects one fault:

* ``worker_kill``     — SIGKILL one worker process after 2 rows; expect exit 0, every run
  exactly once, equal to a local sweep;
* ``scheduler_close`` — ``Scheduler.close()`` after 2 rows; expect exit 1, one line on stderr,
  the error object (kind ``"run"``) on stdout, no fake rows, and a rerun on a new cluster that
  completes every run exactly once, equal to a local sweep;
* ``scheduler_kill``  — SIGKILL the whole cluster (scheduler, nannies, workers) after ``r``
  rows, ``r`` going through 0 .. 8 over the rounds (:data:`KILL_POINTS`: every point of the
  sweep, including before the client connected and after the last row); expect as for
  ``scheduler_close``;
* ``client_kill``     — SIGKILL the sweep client after 2 rows; expect no surviving process of
  its session, and a rerun that completes every run exactly once, equal to a local sweep.

"Equal to a local sweep" is cell for cell except ``wall_seconds``, against one reference
sweep on the local pool made at the start. Each step is bounded (60 s): a hang is an outcome,
not a stuck benchmark. Printed per scenario: ``ok`` and every distinct failure with its count.

Run ``python benchmarks/sweep_faults.py [--repeats 20] [--only scheduler_kill ...]``.

Examples
--------
>>> sorted(SCENARIOS)
['client_kill', 'scheduler_close', 'scheduler_kill', 'worker_kill']
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import _dask_faults as faults  # noqa: E402

SCENARIOS = dict(faults.FAULTS)


#: Where ``scheduler_kill`` strikes in round i (rows journaled first): every point 0 .. 8,
#: spread so that a few rounds already cover the start, the middle and the end.
KILL_POINTS = (0, 4, 8, 2, 6, 1, 3, 5, 7)


def _after(name: str, round_no: int) -> int:
    return KILL_POINTS[round_no % len(KILL_POINTS)] if name == "scheduler_kill" else 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=20, help="rounds of every scenario")
    ap.add_argument("--only", nargs="+", choices=sorted(SCENARIOS), help="these scenarios")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # end the clusters too
    try:
        return _loop(args)
    finally:
        faults.cleanup()


def _loop(args: argparse.Namespace) -> int:
    names = args.only or list(SCENARIOS)
    counts: dict[str, collections.Counter[str]] = {n: collections.Counter() for n in names}
    seconds: dict[str, list[float]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory(prefix="sweep-faults-") as tmp:
        ref_dir = Path(tmp) / "reference"
        t0 = time.perf_counter()
        reference = faults.local_rows(ref_dir)
        print(
            f"reference: {len(reference)} runs on the local pool in "
            f"{time.perf_counter() - t0:.1f} s; load {os.getloadavg()[0]:.1f}",
            flush=True,
        )
        for i in range(args.repeats):
            for name in names:
                work = Path(tempfile.mkdtemp(dir=tmp))
                after = _after(name, i)
                t0 = time.perf_counter()
                outcome = SCENARIOS[name](work, reference, after=after)
                seconds[name].append(time.perf_counter() - t0)
                key = outcome.what if not outcome.ok else _ok_key(name, outcome.details)
                counts[name][key] += 1
                print(
                    f"round {i + 1:>2} {name:<16} after {after} rows: {key} "
                    f"({seconds[name][-1]:.0f} s, load {os.getloadavg()[0]:.1f})",
                    flush=True,
                )
    print(f"\noutcomes over {args.repeats} rounds:")
    bad = 0
    for name in names:
        total = sum(counts[name].values())
        good = sum(c for k, c in counts[name].items() if k.startswith("ok"))
        bad += total - good
        print(f"  {name:<16} {good}/{total} ok (median {_median(seconds[name]):.0f} s a round)")
        for key, c in counts[name].most_common():
            print(f"      {c:>3} x {key}")
    return 0 if bad == 0 else 1


def _ok_key(name: str, details: dict) -> str:
    if "exit" not in details:
        return "ok"
    how = {0: "finished before the fault", 1: "aborted, resumed", 2: "refused (not connected)"}
    return f"ok ({how.get(details['exit'], details['exit'])})"


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else float("nan")


if __name__ == "__main__":
    sys.exit(main())
