"""The benchmark worker process, run as ``python -m leadfollow.planner.benchmark.worker FD PID``.

Started by :func:`leadfollow.planner.benchmark.client.run_worker` (see there for the protocol);
nothing imports this module. It reads ``(problem, jobs, options)`` pickled on its stdin, runs
the jobs (:mod:`leadfollow.planner.benchmark.runs`), pickles its messages to the pipe ``FD``
and ends with ``os._exit`` (no interpreter teardown: see the client's docstring). It ignores
SIGINT and dies with process ``PID`` (:func:`leadfollow.planner.benchmark.lifetime.die_with`).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import time
from collections.abc import Sequence

from leadfollow.planner.benchmark.lifetime import die_with

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> None:
    """Worker process: ``FD PID``; run the jobs from stdin, send plain records to ``FD``, then
    exit without interpreter teardown (``os._exit``); die with process ``PID``."""
    fd_text, pid_text = sys.argv[1:3] if argv is None else argv[:2]
    die_with(int(pid_text))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.dup2(2, 1)  # OMPL's info lines go to stdout; keep the caller's stdout clean (--json)
    code = 0
    out = os.fdopen(int(fd_text), "wb")

    def send(kind: str, payload: object) -> None:
        pickle.dump((kind, payload), out)
        out.flush()

    try:
        problem, jobs, options = pickle.load(sys.stdin.buffer)
        from leadfollow.planner.ompl_backend import set_log_level

        set_log_level(options.log_level)
        # Imports belong to the start-up, not to the first run.
        import leadfollow.planner.optimal  # noqa: F401
        import ompl.geometric
        import ompl.tools  # noqa: F401
        from leadfollow.planner.benchmark.runs import benchmark_run, iteration_run

        send("ready", None)
        for i, job in enumerate(jobs):
            t0 = time.perf_counter()
            if job.mode == "time":
                rec = benchmark_run(problem, job, options, context=i == 0)
            else:
                rec = iteration_run(problem, job, context=i == 0)
            rec["wall"] = time.perf_counter() - t0
            rec["index"] = job.index
            send("run", rec)
        send("done", None)
    except BrokenPipeError:  # the caller is gone
        code = 1
    except BaseException as exc:  # report anything; the caller keeps the completed runs
        code = 1
        with contextlib.suppress(Exception):
            send("error", f"{type(exc).__name__}: {exc}")
    finally:
        with contextlib.suppress(Exception):
            out.close()
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        # BIT*'s getPlannerData keeps the SpaceInformation (and our Python checkers) in a
        # static set until exit; nanobind would report them as leaked at interpreter teardown.
        os._exit(code)


if __name__ == "__main__":  # pragma: no cover - the worker process
    main()
