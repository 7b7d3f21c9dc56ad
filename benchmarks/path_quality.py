"""Leader path quality with restarts: the gap to the exact optimum, seed by seed and layout by
layout, and the planning time per restart against OMPL's accept-all floor.

1. The paper scenario, RRT* at 5000 iterations per restart, ``--simplify``, the default
   ``planner.restarts``: the gap of every seed 1..20 (target: every gap <= 1 %).
2. The same over random layouts of 6-8 disks (seeded) in the paper's box, planned around the
   radii grown by the paper's ``planner.clearance``.
3. The solve time of each restart against the same RRT* with OMPL's
   ``AllValidStateValidityChecker`` (every state valid; ``benchmarks/planner_overhead.py``):
   restarts leave the per-run overhead factor unchanged.

    .venv/bin/python benchmarks/path_quality.py [--restarts R] [--seeds 20] [--layouts 20]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np
from leadfollow.planner.errors import PlanningError
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import PlanningProblem, plan, set_log_level
from leadfollow.planner.optimal import shortest_path
from leadfollow.planner.restarts import plan_restarts
from leadfollow.sim.planning import planner_config, planning_problem
from leadfollow.sim.scenario import SCHEMA, load_scenario, with_overrides
from planner_overhead import solve_time


def random_layout(seed: int, clearance: float) -> PlanningProblem:
    """6-8 disks of radius 1.5-4 in [0, 50]^2 between (0, 0) and (49, 49), radii grown by
    ``clearance``; redrawn until start and goal are free and connected."""
    rng = np.random.default_rng(seed)
    while True:
        m = int(rng.integers(6, 9))
        centers = rng.uniform(5.0, 45.0, size=(m, 2))
        radii = rng.uniform(1.5, 4.0, size=m) + clearance
        ws = Workspace((0.0, 0.0), (50.0, 50.0), centers=centers, radii=radii)
        if not ws.point_free([(0.0, 0.0), (49.0, 49.0)]).all():
            continue
        try:
            opt = shortest_path(ws, (0.0, 0.0), (49.0, 49.0))
        except PlanningError:
            continue
        if not ws.segment_free((0.0, 0.0), (49.0, 49.0)) and opt.exact:
            return PlanningProblem(ws, (0.0, 0.0), (49.0, 49.0))


def table(title: str, rows: list[tuple[int, float, list[float], float]]) -> list[float]:
    if not rows:
        return []
    print(title)
    print(f"  {'seed':>6}  {'gap %':>7}  {'hybrid':>8}  restart lengths")
    for s, gap, lengths, hyb in rows:
        print(f"  {s:>6}  {100 * gap:7.3f}  {hyb:8.3f}  " + " ".join(f"{v:.2f}" for v in lengths))
    gaps = [r[1] for r in rows]
    within = sum(g <= 0.01 for g in gaps)
    print(
        f"  worst {100 * max(gaps):.3f} %, median {100 * statistics.median(gaps):.3f} %, "
        f"{within} of {len(gaps)} within 1 %"
    )
    return gaps


def main() -> None:
    default_r = SCHEMA["planner"]["restarts"][0]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--restarts", type=int, default=default_r)
    ap.add_argument("--iterations", type=int, default=5000)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--layouts", type=int, default=20)
    ap.add_argument("--floor-runs", type=int, default=3, help="plans timed against the floor")
    args = ap.parse_args()
    set_log_level("none")
    sc = with_overrides(load_scenario("paper"), {"planner.restarts": args.restarts})
    clearance = sc.planner.clearance
    print(
        f"RRT*, {args.iterations} iterations per restart, --simplify, restarts = {args.restarts}"
        f" (default {default_r}), clearance {clearance:g}"
    )
    t0 = time.perf_counter()
    rows = []
    problem = planning_problem(sc)
    for s in range(1, args.seeds + 1):
        cfg = planner_config(sc, seed=s, simplify=True, iterations=args.iterations)
        res = plan_restarts(problem, cfg, args.restarts)
        runs = res.restarts or (res,)
        rows.append((s, res.gap, [r.length for r in runs], res.raw_length))
    paper_gaps = table(f"paper scenario, seeds 1..{args.seeds}:", rows)
    rows = []
    for k in range(args.layouts):
        lp = random_layout(1000 + k, clearance)
        cfg = planner_config(sc, seed=1 + k, simplify=True, iterations=args.iterations)
        res = plan_restarts(lp, cfg, args.restarts)
        runs = res.restarts or (res,)
        rows.append((1000 + k, res.gap, [r.length for r in runs], res.raw_length))
    layout_gaps = table(
        f"{args.layouts} random layouts of 6-8 disks (layout seed 1000 + k, planner seed 1 + k):",
        rows,
    )
    wall = time.perf_counter() - t0
    # Timing. Each restart is one plan() call with its sub-seed; it is re-run alone (checked to be
    # the same run: same length) right next to the same seed's solve with OMPL's accept-all
    # checker (the floor), so the machine's load hits each pair alike; the factor is the median
    # of the paired ratios.
    inside, alone, floor, ratios, extra = [], [], [], [], []
    for k in range(args.floor_runs):
        cfg = planner_config(sc, seed=100 + k, simplify=True, iterations=args.iterations)
        t1 = time.perf_counter()
        res = plan_restarts(problem, cfg, args.restarts)
        runs = res.restarts or (res,)
        extra.append(time.perf_counter() - t1 - sum(r.seconds for r in runs))
        for r in runs:
            again = plan(problem, replace(cfg, seed=r.seed))
            assert again.length == r.length, "a restart is not reproducible"
            base = solve_time(problem, planner_config(sc, seed=r.seed), False)
            inside.append(r.seconds)
            alone.append(again.seconds)
            floor.append(base)
            ratios.append(again.seconds / base)
    med = statistics.median
    print(f"planning time per restart (solve only), paper map, {len(inside)} restarts:")
    print(f"  each restart inside plan_restarts     : median {med(inside):.3f} s")
    print(f"  the same run again (paired)            : median {med(alone):.3f} s")
    print(f"  the same seed, accept-all floor (pair) : median {med(floor):.3f} s")
    print(
        f"  overhead factor per restart: {med(ratios):.2f}x (median of paired ratios, "
        f"quartiles {np.percentile(ratios, 25):.2f}-{np.percentile(ratios, 75):.2f}); "
        f"hybridization + simplification + gap add a median {med(extra):.2f} s per plan; "
        f"wall time of the tables {wall:.0f} s"
    )
    if paper_gaps + layout_gaps:
        worst = max(paper_gaps + layout_gaps)
        print(f"worst gap over both tables: {100 * worst:.3f} %")


if __name__ == "__main__":
    main()
