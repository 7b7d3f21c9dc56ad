"""What the benchmark worker is asked to do: one :class:`BenchmarkJob` per run, and the
:class:`WorkerOptions` shared by every run.

Both are plain frozen dataclasses, pickled to the worker process
(:mod:`leadfollow.planner.benchmark.worker`) on its stdin.

Examples
--------
>>> from leadfollow.planner.ompl_backend import PlannerConfig
>>> job = BenchmarkJob(0, "rrtstar", 0, 6001, PlannerConfig(iterations=500), 0.0, 500)
>>> job.mode
'iterations'
>>> WorkerOptions(experiment="demo").log_level
'none'
"""

from __future__ import annotations

from dataclasses import dataclass

from leadfollow.planner.ompl_backend import PlannerConfig

__all__ = ["DEFAULT_MAX_MEMORY", "BenchmarkJob", "WorkerOptions"]

#: OMPL's default memory limit per run (MB).
DEFAULT_MAX_MEMORY = 4096.0


@dataclass(frozen=True)
class BenchmarkJob:
    """One benchmark run.

    Attributes
    ----------
    index : int
        Position in the benchmark's list of jobs (echoed in the worker's record).
    planner : str
        Registry name (:mod:`leadfollow.planner.registry`).
    run : int
        Run index (0-based) within its planner and budget.
    seed : int
        The planner's seed (``config.seed``).
    config : PlannerConfig
        Everything :func:`leadfollow.planner.ompl_backend.plan` needs.
    time_limit : float
        Seconds per run through OMPL's Benchmark (time-budget mode), else 0.
    budget : int
        Iteration budget (iteration mode), else 0.
    """

    index: int
    planner: str
    run: int
    seed: int
    config: PlannerConfig
    time_limit: float
    budget: int

    @property
    def mode(self) -> str:
        """``"iterations"`` when the job has a budget, else ``"time"``."""
        return "iterations" if self.budget else "time"


@dataclass(frozen=True)
class WorkerOptions:
    """Options of every run of a worker.

    Attributes
    ----------
    experiment : str
        OMPL's experiment name (no spaces: ``readBenchmarkLog`` keeps its last word).
    progress_interval : float
        Seconds between OMPL's progress samples (``Request.timeBetweenUpdates``).
    max_memory : float
        OMPL's memory limit per run (MB).
    log_level : str
        OMPL's console log level in the worker (see
        :func:`leadfollow.planner.ompl_backend.set_log_level`).
    """

    experiment: str
    progress_interval: float = 0.05
    max_memory: float = DEFAULT_MAX_MEMORY
    log_level: str = "none"
