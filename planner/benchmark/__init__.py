"""Planner benchmarking with OMPL's ``Benchmark``: the worker process, the run events, OMPL's
log format and its SQLite database.

Public interface (each in its module):

* :class:`~leadfollow.planner.benchmark.job.BenchmarkJob` and
  :class:`~leadfollow.planner.benchmark.job.WorkerOptions`: what to run;
* :func:`~leadfollow.planner.benchmark.client.run_worker`: run jobs in a fresh worker process
  (``python -m leadfollow.planner.benchmark.worker``) and yield its plain records;
* :func:`~leadfollow.planner.benchmark.runs.benchmark_run` and
  :func:`~leadfollow.planner.benchmark.runs.iteration_run`: one run, time or iteration budget
  (what the worker calls);
* :class:`~leadfollow.planner.benchmark.hooks.RunEvents`: the pre-run (replayable seeds) and
  post-run (our path) events on ``Benchmark``;
* :func:`~leadfollow.planner.benchmark.log.format_log`: OMPL's benchmark log text;
* :func:`~leadfollow.planner.benchmark.database.log_to_database`: the log as Planner Arena's
  SQLite database, by OMPL's own ``readBenchmarkLog``;
* :func:`~leadfollow.planner.benchmark.lifetime.die_with`: worker processes that die with their
  parent.

Scenarios, seeds, statistics, CSV files and figures are the simulation side's
(:mod:`leadfollow.sim.bench`).
"""

__all__: list[str] = []
