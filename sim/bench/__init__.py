"""Planner benchmarking of a scenario: OMPL's Benchmark, its log and SQLite database, and the
gap to the exact optimum.

Two modes, one per call of :func:`~leadfollow.sim.bench.driver.run_benchmark` (and of
``leadfollow bench``):

time budget (``time_limit``)
    Every run is one ``ompl.tools.Benchmark`` experiment with our validity checker and exact
    motion validator; OMPL records its run and progress properties (``best cost`` over time).
iteration budget (``iterations``)
    The paper's sweep: each budget ``n`` (e.g. 1000, 2000, 3000, 5000) and each seed runs
    :func:`leadfollow.planner.ompl_backend.plan` (OMPL's Benchmark knows only time limits).

The OMPL side (the worker process, the run events that make time-budget runs replayable, the
log format and the database conversion) is :mod:`leadfollow.planner.benchmark`. This package
is the scenario side, one module per job:

* :mod:`~leadfollow.sim.bench.inputs`: defaults, the seed rule
  (:func:`~leadfollow.sim.bench.inputs.bench_seed`), parsing of planners and budgets;
* :mod:`~leadfollow.sim.bench.driver`: :func:`~leadfollow.sim.bench.driver.run_benchmark`;
* :mod:`~leadfollow.sim.bench.records`: :class:`~leadfollow.sim.bench.records.RunRecord`,
  :class:`~leadfollow.sim.bench.records.SummaryRow`,
  :class:`~leadfollow.sim.bench.records.BenchmarkResult`;
* :mod:`~leadfollow.sim.bench.summary`: the statistics
  (:func:`~leadfollow.sim.bench.summary.summarise`);
* :mod:`~leadfollow.sim.bench.files`: ``runs.csv``, ``summary.csv``, ``benchmark.db``.

Files (all atomic, see :mod:`leadfollow.sim.outputs`)
    ``benchmark.log`` in OMPL's benchmark log format, ``benchmark.db`` converted from it by
    OMPL's own ``readBenchmarkLog`` and ``computeViews`` (Planner Arena opens it; tables
    ``experiments``, ``plannerConfigs``, ``enums``, ``runs``, ``progress``), ``runs.csv`` (one
    row per run) and ``summary.csv`` (one row per planner x budget). ``leadfollow bench`` adds
    the figures of :mod:`leadfollow.sim.figures.bench`.

Our path and its gap
    Every run also gets the length of *our* path (OMPL's solution joined to the exact goal by a
    checked segment, as :func:`~leadfollow.planner.ompl_backend.plan` returns it) and its gap
    to the exact optimum of :func:`leadfollow.planner.optimal.shortest_path`; both are extra
    run properties in the log and database (``path length``, ``optimality gap``), next to
    OMPL's ``solution length`` (a path that ends within ``goal_tolerance`` of the goal, so it
    can be shorter than the optimum).

Seeds and replays
    Run ``r`` of planner ``p`` uses ``seed + 1000 * k + r``
    (:func:`~leadfollow.sim.bench.inputs.bench_seed`). The seed is a run property (``seed``) in
    the log, the database and ``runs.csv``, with the ``leadfollow plan`` command that replays
    the run: ``--seed S --iterations N``, with ``N`` the budget (iteration mode: the very call
    that ran) or the iterations the run made (time mode; see
    :mod:`leadfollow.planner.benchmark.hooks` for how the pre-run event makes that exact; the
    test suite checks rrtstar, informed_rrtstar and bitstar). Planners that count no iterations
    (rrt, rrtconnect) or grow a roadmap in a thread (prmstar) get no replay command in
    time-budget mode.

What OMPL's Python Benchmark cannot do, and how this works around it
    * no iteration budgets (``Request`` has only ``maxTime``/``maxMem``): the iteration mode
      runs ``plan`` and writes the log itself, in the same format;
    * no per-run seed: one ``Benchmark`` per run, and the pre-run reseeding;
    * the post-run event receives a *copy* of the run properties: our properties are computed
      in the event and merged into the recorded ones in Python;
    * one experiment per ``Benchmark``: the per-run experiments are merged into one log (one
      planner block per planner x budget);
    * BIT*'s planner data outlives its run: all OMPL work runs in a worker process
      (:mod:`leadfollow.planner.benchmark.worker`). Ctrl-C interrupts only the caller, which
      kills the worker (dropping the unfinished run), keeps the completed runs and finalises
      the files; a killed caller takes the worker with it;
    * our exact motion validator does not count valid/invalid motions, so OMPL's ``valid
      segment fraction`` is 0.

The public entry points are :func:`leadfollow.run_benchmark` and
:class:`leadfollow.BenchmarkResult`; import anything else from its module.

Examples
--------
>>> from leadfollow.sim.bench.inputs import bench_seed, parse_budgets
>>> bench_seed(1, "rrtstar", 2)
6003
>>> parse_budgets("1000,2000")
(1000, 2000)
"""

__all__: list[str] = []
