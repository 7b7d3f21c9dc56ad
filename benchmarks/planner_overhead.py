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

from ompl import base as ob

from planner.ompl_backend import (
    PlannerConfig,
    _reseed,
    build_space_information,
    configure_planner,
    set_log_level,
)
from sim.scenario import load_scenario


def solve_time(ws, start, goal, config: PlannerConfig, exact: bool) -> tuple[float, int]:
    _reseed(config.seed)
    space, si, keep = build_space_information(ws, exact=exact)
    s, g = space.allocState(), space.allocState()
    for i in range(ws.dim):
        s[i], g[i] = start[i], goal[i]
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(s, g, config.goal_tolerance)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = configure_planner(si, config)
    planner.setProblemDefinition(pdef)
    planner.setup()
    n = config.iterations
    ptc = ob.PlannerTerminationCondition(lambda: planner.numIterations() >= n)
    t0 = time.perf_counter()
    planner.solve(ptc)
    dt = time.perf_counter() - t0
    iterations = planner.numIterations()
    planner.clear()
    del keep
    return dt, iterations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=5000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--scenario", default="paper")
    args = ap.parse_args()
    set_log_level("none")
    sc = load_scenario(args.scenario)
    ours, base = [], []
    for r in range(args.runs):
        cfg = PlannerConfig(iterations=args.iterations, seed=100 + r)
        ours.append(solve_time(sc.workspace, sc.leader.start, sc.leader.goal, cfg, True)[0])
        base.append(solve_time(sc.workspace, sc.leader.start, sc.leader.goal, cfg, False)[0])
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
