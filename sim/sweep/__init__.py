"""Parameter sweeps and Monte Carlo studies: many full simulations, one row each.

A sweep is the cartesian product of the values given for some scenario keys (``--set
control.k=0.1:1.0:10``), times a list of follower seeds. Every run is a full
:func:`leadfollow.sim.simulate.simulate`; its summary becomes one row of ``DIR/runs.parquet`` (or
``DIR/runs.csv`` without pyarrow).

Values
    ``start:stop:count`` is ``count`` evenly spaced values from ``start`` to ``stop``
    inclusive (like ``numpy.linspace``, rounded to 12 significant digits); ``a,b,c`` is a list
    (each item a TOML value: ``4``, ``0.5``, ``true``, ``"rk4"`` or a bare word,
    ``[[0, 0], [8, 8]]``). Keys whose scenario value is an integer take integers only.
Seeds
    ``seeds=n`` runs seeds ``0 .. n-1``; seed ``s`` sets ``followers.seed = s`` (the random
    spawn). The leader's path is planned once per distinct planning input (workspace, start,
    goal, ``[planner]``) and shared by every run with that input: with only control, follower
    and sim keys swept, one plan serves the whole sweep. ``plan="per-seed"`` also sets
    ``planner.seed = s``, so every seed has its own path too (OMPL runs are deterministic given
    the planner seed, so a shared plan is exactly the plan each run would have made).
Gains
    Runs use ``allow_unstable_gain=True``: a sweep over k is how one studies where the bound
    matters, so a k outside ``0 < k < GM/(N+1)`` is simulated, not refused; every row records
    ``k_over_k_star = k / k_star_all_graphs``.
Failures
    A run that raises (no path, an unstable integration, a spawn box too small for the seed)
    is a row whose ``error`` column is ``"ExceptionType: message"``; the sweep goes on. A lost
    connection is not a run result: a dead local worker or a Dask scheduler that went away
    (a cancelled future, a closed client, no answer within two heartbeats) stops the sweep
    with one line and exit 1, journaling nothing of the runs in flight; rerunning resumes.
    Resume drops the rows older versions journaled for such runs (``error`` ``"None"`` or a
    connection error, :func:`~leadfollow.sim.sweep.journal.is_lost`) and reruns them.
    Bad input is reported before any run starts: an unknown key, an unparsable value, a
    combination the scenario validation rejects (every combination is validated, including
    the time-step check and the planning problem), an unreachable scheduler.
Processes
    Local pool workers die with the sweep: killing its main process (SIGKILL, SIGTERM) ends
    them, the fork server and the resource tracker within a second; Ctrl-C stops busy workers
    at once and exits with 130 (:mod:`leadfollow.sim.sweep.executors`).
Execution
    By default a local pool of processes (``concurrent.futures`` with the ``forkserver`` start
    method where available, else ``spawn``: forking a process that has run OMPL's threads is
    unsafe; the fork server preloads the simulation stack so each worker starts in milliseconds
    rather than the ~2 s import). ``scheduler="tcp://host:port"`` submits the same tasks to a
    running Dask scheduler (its workers need this package installed; planning is serialised inside a
    worker process by a lock, since OMPL's seed generator is process-wide), ``"local"``
    starts a ``dask.distributed.LocalCluster`` of single-threaded worker processes. Dask's
    loggers write to ``DIR/sweep.log``, not stderr.
Output
    ``DIR/runs.jsonl`` is the journal: one JSON line per finished run, appended by the driver
    with flush and fsync, so a killed sweep loses at most the runs in flight. Rerunning the
    same sweep into the same directory skips recorded runs (a grid extended with more values
    or seeds runs only the new ones). ``DIR/runs.parquet`` / ``runs.csv`` is rebuilt from the
    journal atomically at the end (and on interruption). ``DIR/sweep.json`` records the base
    scenario and the swept keys; another sweep into the same directory is refused.

Modules, one job each
    :mod:`~leadfollow.sim.sweep.values` (the value grammar), :mod:`~leadfollow.sim.sweep.grid`
    (the runs, :func:`~leadfollow.sim.sweep.grid.build_sweep`),
    :mod:`~leadfollow.sim.sweep.tasks` (what a worker runs),
    :mod:`~leadfollow.sim.sweep.executors` (local pool, Dask),
    :mod:`~leadfollow.sim.sweep.journal` (``runs.jsonl``, the table rows),
    :mod:`~leadfollow.sim.sweep.outdir` (manifest and lock), :mod:`~leadfollow.sim.sweep.driver`
    (:func:`~leadfollow.sim.sweep.driver.run_sweep`). The table is written by
    :mod:`leadfollow.sim.table`, the figure by :mod:`leadfollow.sim.figures.sweep` (``leadfollow
    sweep`` draws it).

The public entry points are :func:`leadfollow.build_sweep`, :func:`leadfollow.run_sweep`,
:class:`leadfollow.Sweep` and :class:`leadfollow.SweepReport`; import anything else from its
module.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> from leadfollow.sim.sweep.grid import build_sweep
>>> from leadfollow.sim.sweep.values import parse_values
>>> sw = build_sweep(load_scenario("paper"), ["control.k=0.5:2:4", "followers.count=4,8"], seeds=3)
>>> [ax.values for ax in sw.axes], sw.n_runs, sw.n_plans
([(0.5, 1.0, 1.5, 2.0), (4, 8)], 24, 1)
>>> parse_values("followers.count", "4:16:4", 4)
(4, 8, 12, 16)
"""

__all__: list[str] = []
