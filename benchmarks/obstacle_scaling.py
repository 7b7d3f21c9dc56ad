"""Planning among many circles: the exact optimum and RRT* on random layouts of 100, 1 000 and
10 000 circles.

Layout of ``m`` circles (seeded): radii uniform in [0.5, 1.5], centres uniform in a square box
of side ``sqrt(13.6 m)`` (about a quarter of the box covered, overlaps allowed), start at
(1, 1) and goal at the opposite corner, circles within 0.5 of either removed. For each size, in
a fresh child process (so that the peak RSS is that size's alone), it prints

* the exact optimum (:func:`leadfollow.planner.optimal.shortest_path`): seconds, length, or
  the reason it was skipped (above the documented size caps);
* RRT* (:func:`leadfollow.planner.ompl_backend.plan`, a modest budget): the solve time, the
  whole call (validity checker and motion validator set-up, the planner, the gap), the length
  and the gap to the optimum;
* the process's peak RSS, and the RSS after the imports (the baseline).

    .venv/bin/python benchmarks/obstacle_scaling.py [--sizes 100 1000 10000]
        [--iterations 20000] [--range 8] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time

import numpy as np


def layout(m: int, seed: int):
    """The benchmark workspace of ``m`` circles, its start and goal."""
    from leadfollow.planner.geometry import Workspace

    rng = np.random.default_rng(seed)
    side = math.sqrt(13.6 * m)
    centers = rng.uniform(0.0, side, (m, 2))
    radii = rng.uniform(0.5, 1.5, m)
    start, goal = np.array([1.0, 1.0]), np.array([side - 1.0, side - 1.0])
    keep = (np.linalg.norm(centers - start, axis=1) > radii + 0.5) & (
        np.linalg.norm(centers - goal, axis=1) > radii + 0.5
    )
    return Workspace((0.0, 0.0), (side, side), centers[keep], radii[keep]), start, goal


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(m: int, iterations: int, step: float, seed: int) -> dict:
    """One size, measured in this process."""
    from leadfollow.planner.errors import PlanningError
    from leadfollow.planner.ompl_backend import PlannerConfig, PlanningProblem, plan
    from leadfollow.planner.optimal import OptimumSkipped, shortest_path

    ws, start, goal = layout(m, seed)
    base = _rss_mb()
    row: dict = {"m": ws.n_obstacles, "side": ws.upper[0], "baseline_mb": base}
    t0 = time.perf_counter()
    try:
        row["optimum"] = shortest_path(ws, start, goal).length
    except OptimumSkipped as exc:
        row["optimum"], row["skipped"] = None, str(exc)
    row["optimum_s"] = time.perf_counter() - t0
    cfg = PlannerConfig(iterations=iterations, range=step, seed=seed + 1, goal_tolerance=1.0)
    t0 = time.perf_counter()
    try:
        res = plan(PlanningProblem(ws, tuple(start), tuple(goal)), cfg)
        row.update(
            length=res.length,
            gap=res.gap,
            note=res.optimum_note,
            solve_s=res.seconds,
            free=bool(ws.path_free(res.waypoints)),
        )
    except PlanningError as exc:
        row["failed"] = str(exc)
    row["plan_s"] = time.perf_counter() - t0
    row["peak_mb"] = _rss_mb()
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--iterations", type=int, default=20000, help="RRT* iterations")
    ap.add_argument("--range", type=float, default=8.0, help="RRT* steering step")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child, args.iterations, args.range, args.seed)))
        return
    print(
        f"random circles, radii U[0.5, 1.5], box side sqrt(13.6 m); RRT* {args.iterations} "
        f"iterations, range {args.range:g}, seed {args.seed}"
    )
    for m in args.sizes:
        cmd = [sys.executable, __file__, "--child", str(m), "--iterations", str(args.iterations)]
        cmd += ["--range", str(args.range), "--seed", str(args.seed)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if out.returncode != 0:
            print(f"m = {m}: child failed: {out.stderr.strip().splitlines()[-1:]}")
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        opt = (
            f"optimum {row['optimum']:.3f} in {row['optimum_s']:.2f} s"
            if row["optimum"] is not None
            else f"optimum skipped after {row['optimum_s']:.2f} s ({row['skipped']})"
        )
        if "failed" in row:
            rrt = f"RRT* failed in {row['plan_s']:.2f} s: {row['failed']}"
        else:
            gap = (
                f"gap {100 * row['gap']:+.2f} %"
                if row["gap"] is not None
                else f"gap None ({row['note']})"
            )
            rrt = (
                f"RRT* length {row['length']:.3f}, {gap}, solve {row['solve_s']:.2f} s, "
                f"plan() {row['plan_s']:.2f} s, path free: {row['free']}"
            )
        print(f"m = {row['m']} circles (box side {row['side']:.1f}):")
        print(f"  {opt}")
        print(f"  {rrt}")
        print(f"  peak RSS {row['peak_mb']:.0f} MB (after imports {row['baseline_mb']:.0f} MB)")


if __name__ == "__main__":
    main()
