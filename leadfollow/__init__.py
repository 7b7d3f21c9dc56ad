"""leadfollow: leader-follower multi-agent navigation.

The leader's path is planned with OMPL's RRT* around circular (2-D) or spherical (3-D)
obstacles (:mod:`leadfollow.planner`), the followers track it with an SNI-filtered consensus
protocol over a switching ρ-radius graph (:mod:`leadfollow.consensus`), and the simulation,
scenarios, outputs, experiments and the CLI compose the two (:mod:`leadfollow.sim`).

This module is the public API. Every call takes a :class:`Scenario`, a built-in scenario name
(``"paper"``, ...) or the path of a TOML file.

Examples
--------
>>> import leadfollow as lf
>>> sc = lf.load_scenario("paper")
>>> sc.followers.count, sc.dim
(4, 2)
>>> a = lf.analyse(sc, switching=False)
>>> a.report.sni, round(a.report.k_star_all_graphs, 3)
(True, 8.0)
>>> res = lf.simulate(lf.with_overrides(sc, {"sim.duration": 0.5, "planner.iterations": 1500}))
>>> res.summary.steps, res.positions.shape[1:]
(50, (5, 2))

A finished run directory (``leadfollow simulate --out DIR``) is read back by
:func:`load_results` as the same :class:`SimulationResult`, and replayed in a browser by the
self-contained page :func:`write_replay` writes (from the run in memory or its directory).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: The version: the one place it is written. The wheel reads it (pyproject.toml's dynamic
#: ``version``), and so do the docs (docs/conf.py), CITATION.cff and CHANGELOG.md repeat it
#: (tests/test_packaging.py checks that they agree).
__version__ = "0.1.0"

if TYPE_CHECKING:
    import os

    from leadfollow.consensus.controller import Controller
    from leadfollow.consensus.gain import GainReport
    from leadfollow.planner.ompl_backend import PlanResult
    from leadfollow.planner.optimal import OptimalPath
    from leadfollow.sim.analysis import GainAnalysis, analyse_edges
    from leadfollow.sim.bench.driver import run_benchmark
    from leadfollow.sim.bench.records import BenchmarkResult
    from leadfollow.sim.delay_onset import DelayOnset, delay_onset
    from leadfollow.sim.replay import Replay, write_replay
    from leadfollow.sim.results import SimulationResult, Summary, load_results
    from leadfollow.sim.scenario import Scenario, builtin_names, load_scenario, with_overrides
    from leadfollow.sim.sweep.driver import SweepReport, run_sweep
    from leadfollow.sim.sweep.grid import Sweep, build_sweep

    ScenarioLike = Scenario | str | os.PathLike[str]

#: Public name -> the module defining it. Imported on first use (PEP 562), so that
#: ``import leadfollow`` (and the ``leadfollow`` command, which must handle Ctrl-C from its first
#: instant) does not pay for NumPy, OMPL and python-control up front.
_LAZY = {
    "Controller": "leadfollow.consensus.controller",
    "GainReport": "leadfollow.consensus.gain",
    "PlanResult": "leadfollow.planner.ompl_backend",
    "OptimalPath": "leadfollow.planner.optimal",
    "GainAnalysis": "leadfollow.sim.analysis",
    "analyse_edges": "leadfollow.sim.analysis",
    "BenchmarkResult": "leadfollow.sim.bench.records",
    "run_benchmark": "leadfollow.sim.bench.driver",
    "DelayOnset": "leadfollow.sim.delay_onset",
    "delay_onset": "leadfollow.sim.delay_onset",
    "Replay": "leadfollow.sim.replay",
    "write_replay": "leadfollow.sim.replay",
    "load_results": "leadfollow.sim.results",
    "Scenario": "leadfollow.sim.scenario",
    "builtin_names": "leadfollow.sim.scenario",
    "load_scenario": "leadfollow.sim.scenario",
    "with_overrides": "leadfollow.sim.scenario",
    "SimulationResult": "leadfollow.sim.results",
    "Summary": "leadfollow.sim.results",
    "Sweep": "leadfollow.sim.sweep.grid",
    "SweepReport": "leadfollow.sim.sweep.driver",
    "build_sweep": "leadfollow.sim.sweep.grid",
    "run_sweep": "leadfollow.sim.sweep.driver",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'leadfollow' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "BenchmarkResult",
    "Controller",
    "DelayOnset",
    "GainAnalysis",
    "GainReport",
    "OptimalPath",
    "PlanResult",
    "Replay",
    "Scenario",
    "SimulationResult",
    "Summary",
    "Sweep",
    "SweepReport",
    "__version__",
    "analyse",
    "analyse_edges",
    "build_sweep",
    "builtin_names",
    "delay_onset",
    "load_results",
    "load_scenario",
    "plan",
    "run_benchmark",
    "run_sweep",
    "simulate",
    "with_overrides",
    "write_replay",
]


def _scenario(scenario: Any) -> Scenario:
    from pathlib import Path

    from leadfollow.sim.scenario import Scenario, load_scenario

    return scenario if isinstance(scenario, Scenario) else load_scenario(Path(scenario))


def plan(scenario: ScenarioLike, **overrides: Any) -> PlanResult:
    """Plan the leader's path of a scenario (OMPL, with the exact optimum and gap in 2-D).

    Parameters
    ----------
    scenario : Scenario, str or path
        A scenario, a built-in name or a TOML file.
    **overrides
        :class:`~leadfollow.planner.ompl_backend.PlannerConfig` fields (``seed``, ``iterations``,
        ``algorithm``, ``simplify``, ...).

    Returns
    -------
    PlanResult
        The path (from the start to exactly the goal), its length, the exact optimum and the
        gap (2-D), timings.

    Raises
    ------
    leadfollow.planner.errors.PlanningError
        No path was found within the budget.

    Examples
    --------
    >>> import leadfollow as lf
    >>> p = lf.plan("paper", iterations=1500, seed=3)
    >>> p.waypoints.shape[1], p.length > p.optimal_length
    (2, True)
    """
    from leadfollow.sim.planning import plan_scenario

    return plan_scenario(_scenario(scenario), **overrides)


def analyse(
    scenario: ScenarioLike, k: float | None = None, *, switching: bool = True
) -> GainAnalysis:
    """The gain analysis of Theorem 1 for a scenario's C(s), k and initial graph.

    Parameters
    ----------
    scenario : Scenario, str or path
        A scenario, a built-in name or a TOML file; its ``C(s)``, ``k`` and initial graph
        (the followers' start positions within ``rho``) are analysed.
    k : float, optional
        Override the scenario's ``control.k``.
    switching : bool
        Also compute the switching certificate (an SDP bisection).

    Returns
    -------
    GainAnalysis
        ``report`` (SNI verdict, GM, k*, GM/(N+1), certified switching bound, verdicts at k)
        and the graph it was computed on.

    Examples
    --------
    >>> import leadfollow as lf
    >>> lf.analyse("paper", switching=False).report.gain_margin
    40.0
    """
    from leadfollow.sim.analysis import analyse_scenario

    return analyse_scenario(_scenario(scenario), k, switching=switching)


def simulate(scenario: ScenarioLike, **kwargs: Any) -> SimulationResult:
    """Run a scenario end to end: plan, check the gain, integrate, measure.

    Parameters
    ----------
    scenario : Scenario, str or path
        A scenario, a built-in name or a TOML file.
    **kwargs
        See :func:`leadfollow.sim.simulate.simulate` (``plan``, ``allow_unstable_gain``,
        ``record_every``, ``progress``).

    Returns
    -------
    SimulationResult
        The recorded time series and the :class:`Summary`.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        ``k`` is outside the bound for every graph (unless ``allow_unstable_gain=True``), or
        the time step is beyond the repulsion's stability limit.
    leadfollow.sim.errors.SimulationError
        The integration blew up (the message names the time and a smaller dt to try).

    Examples
    --------
    >>> import leadfollow as lf
    >>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.1})
    >>> lf.simulate(sc).summary.steps
    10
    """
    from leadfollow.sim.simulate import simulate as run

    return run(_scenario(scenario), **kwargs)
