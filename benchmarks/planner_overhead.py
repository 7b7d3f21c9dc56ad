"""Cost of our validity checking: RRT* on the paper map with our checker and exact motion
validator, against the same OMPL RRT* with ``AllValidStateValidityChecker`` (every state valid,
OMPL's own discrete motion validator).

Prints the median solve time of each over several seeds and the ratio (target: <= 1.5x).

    .venv/bin/python benchmarks/planner_overhead.py [--iterations 5000] [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

from leadfollow.planner.ompl_backend import (
    PlannerConfig,
    PlanningProblem,
    build_planner,
    set_log_level,
    termination_condition,
)
from leadfollow.planner.registry import planner_info
from leadfollow.sim.planning import planning_problem
from leadfollow.sim.scenario import load_scenario


def solve_time(problem: PlanningProblem, config: PlannerConfig, exact: bool) -> float:
    """The planner's solve time, set up exactly as :func:`leadfollow.planner.ompl_backend.plan`
    does."""
    _space, _si, _pdef, planner, keep = build_planner(problem, config, exact=exact)
    clock = [time.perf_counter()]
    ptc, _used = termination_condition(planner, planner_info(config.algorithm), config, clock)
    clock[0] = time.perf_counter()
    planner.solve(ptc)
    dt = time.perf_counter() - clock[0]
    planner.clear()
    del keep
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=5000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--scenario", default="paper")
    args = ap.parse_args()
    set_log_level("none")
    sc = load_scenario(args.scenario)
    problem = planning_problem(sc)
    ours, base = [], []
    for r in range(args.runs):
        cfg = PlannerConfig(iterations=args.iterations, seed=100 + r)
        ours.append(solve_time(problem, cfg, True))
        base.append(solve_time(problem, cfg, False))
    mo, mb = statistics.median(ours), statistics.median(base)
    print(f"scenario {args.scenario}: RRT*, {args.iterations} iterations, {args.runs} seeds")
    print(
        f"  exact checker + exact motion validator : median {mo:.3f} s  "
        f"(min {min(ours):.3f}, max {max(ours):.3f})"
    )
    print(
        f"  AllValidStateValidityChecker (baseline): median {mb:.3f} s  "
        f"(min {min(base):.3f}, max {max(base):.3f})"
    )
    print(f"  ratio ours / baseline: {mo / mb:.2f}x  (target <= 1.5x)")


if __name__ == "__main__":
    main()
