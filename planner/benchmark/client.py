"""The benchmark worker process, from the caller's side: every OMPL object of a benchmark lives
and dies in it.

Why a separate process
    ``Benchmark`` always calls ``getPlannerData`` after a run, and BIT*'s keeps every sample in
    a function-``static`` set "as long as the program lives" (OMPL's
    ``ImplicitGraph::getGraphAsPlannerData``); the samples hold the ``SpaceInformation``, which
    holds our Python checkers, so nanobind reports them as leaked at interpreter exit. All OMPL
    work therefore runs in a fresh interpreter that sends plain records back and ends with
    ``os._exit``; the calling process never holds an OMPL object.

Starting it
    :func:`run_worker` starts ``python -m leadfollow.planner.benchmark.worker FD PID``
    (:mod:`leadfollow.planner.benchmark.worker`; no ``multiprocessing``, so the caller's main
    module is never re-imported) in its own process group, writes ``(problem, jobs, options)``
    pickled to its stdin and yields the messages the worker pickles to the pipe ``FD``:
    ``("ready", None)`` once OMPL is imported, ``("run", record)`` per job
    (:mod:`leadfollow.planner.benchmark.runs`; ``record["index"]`` is the job's index,
    ``record["wall"]`` the run's wall time in the worker), then ``("done", None)`` or
    ``("error", "Type: message")``. The worker's stdout goes to its stderr (OMPL's info lines
    must not mix with the caller's ``--json``).

Lifetime
    The worker ignores SIGINT (Ctrl-C at the terminal interrupts only the caller, which kills
    the worker, dropping the unfinished run) and dies with the caller: it is killed by the
    kernel when the caller exits, however it exits (SIGKILL included; the signal is set
    between fork and exec, so this holds while the worker still imports), and a watchdog on the
    caller's pid backs that up (:func:`leadfollow.planner.benchmark.lifetime.die_with`). The
    caller kills it when the generator of :func:`run_worker` is closed (finished, interrupted
    or failed).

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem
>>> from leadfollow.planner.benchmark.job import BenchmarkJob, WorkerOptions
>>> problem = PlanningProblem(Workspace((0, 0), (10, 10), [(5, 5)], [2]), (1, 1), (9, 9))
>>> jobs = [BenchmarkJob(0, "rrtstar", 0, 3, PlannerConfig(iterations=300, seed=3), 0.0, 300)]
>>> [kind for kind, _ in run_worker(problem, jobs, WorkerOptions("demo"))]
['ready', 'run']
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from collections.abc import Generator, Sequence
from typing import Any

from leadfollow.planner.benchmark.job import BenchmarkJob, WorkerOptions
from leadfollow.planner.benchmark.lifetime import parent_death_signal_setter
from leadfollow.planner.ompl_backend import PlanningProblem

__all__ = ["WORKER_MODULE", "run_worker"]

#: The module ``python -m`` runs as the worker.
WORKER_MODULE = "leadfollow.planner.benchmark.worker"


def run_worker(
    problem: PlanningProblem, jobs: Sequence[BenchmarkJob], options: WorkerOptions
) -> Generator[tuple[str, Any], None, None]:
    """Start the worker and yield its messages ``(kind, payload)`` (see the module docstring).

    ``("error", ...)`` is also yielded when the worker exits before it is done. Closing the
    generator kills the worker.
    """
    read_fd, write_fd = os.pipe()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", WORKER_MODULE, str(write_fd), str(os.getpid())],
            stdin=subprocess.PIPE,
            pass_fds=(write_fd,),
            process_group=0,
            # Set between fork and exec, so the worker dies with us even while it imports.
            preexec_fn=parent_death_signal_setter(),
        )
    except BaseException:
        os.close(read_fd)
        raise
    finally:
        os.close(write_fd)
    reader = os.fdopen(read_fd, "rb")
    try:
        assert proc.stdin is not None
        with proc.stdin:
            pickle.dump((problem, list(jobs), options), proc.stdin)
        done = 0
        while done < len(jobs):
            try:
                kind, payload = pickle.load(reader)
            except EOFError:
                code = proc.wait(timeout=10)
                yield "error", f"the worker process exited (code {code})"
                return
            if kind == "done":
                return
            if kind == "error":
                yield kind, payload
                return
            done += kind == "run"
            yield kind, payload
    finally:
        reader.close()
        if proc.poll() is None:
            proc.kill()
        proc.wait()
