"""``leadfollow plan SCENARIO``: the leader's path from OMPL, with its optimality gap."""

from __future__ import annotations

import argparse
from typing import Any

from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.exact_path import EXACT_PLANNER
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.planner.registry import planner_info, planner_names
from leadfollow.sim.commands.common import (
    add_json_argument,
    add_scenario_argument,
    iterations_int,
    load_from_args,
    nonneg_int,
    positive_int,
    print_json,
    time_limit_float,
)
from leadfollow.sim.outputs import FIGURE_FORMATS, check_output_file, save_figure, write_json
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.scenario import Scenario

__all__ = ["plan_lines", "plan_summary", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``plan``."""
    p = sub.add_parser(
        "plan",
        help="plan the leader's path (OMPL) and report its gap to the exact optimum",
        description="Plan the leader's path with an OMPL planner through our exact validity "
        "checker and motion validator; report its length against the exact shortest path.",
    )
    add_scenario_argument(p)
    p.add_argument(
        "--planner",
        metavar="NAME",
        help="one of "
        + ", ".join((*planner_names(), EXACT_PLANNER))
        + " (default: the scenario's; exact: the 2-D tangent-graph optimum)",
    )
    p.add_argument(
        "--iterations",
        type=iterations_int,
        metavar="N",
        help="iteration budget (0: time limit only)",
    )
    p.add_argument("--time-limit", type=time_limit_float, metavar="S", help="seconds (0: none)")
    p.add_argument("--seed", type=nonneg_int, metavar="S", help="planner seed")
    p.add_argument(
        "--restarts",
        type=positive_int,
        metavar="R",
        help="seeded planner runs hybridized into one path (default: planner.restarts)",
    )
    p.add_argument(
        "--simplify",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="shortcut and smooth with OMPL's PathSimplifier",
    )
    add_json_argument(p)
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON to FILE.json")
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="draw the path over the obstacles (.png, .pdf, .svg, ...)",
    )
    p.set_defaults(func=_run)


def plan_summary(result: PlanResult, scenario: Scenario) -> dict[str, Any]:
    """The JSON object of ``plan --json``.

    ``clearance`` is the path's distance to the real obstacle surfaces; the planner kept
    ``planner_clearance`` (``planner.clearance``) more than that to its inflated obstacles.
    """
    ws = scenario.workspace
    physical = float(ws.path_clearance(result.waypoints).min()) if ws.n_obstacles else None
    restarts = [
        {
            "seed": r.seed,
            "length": r.length,
            "raw_length": r.raw_length,
            "iterations": r.iterations,
            "seconds": r.seconds,
        }
        for r in result.restarts
    ]
    return {
        "scenario": scenario.name,
        "planner": result.planner,
        "seed": result.seed,
        "iterations": result.iterations,
        "seconds": result.seconds,
        "length": result.length,
        "raw_length": result.raw_length,
        "optimal_length": result.optimal_length,
        "gap": result.gap,
        "optimal_exact": result.optimal_exact,
        "optimum_note": result.optimum_note,
        "restarts": restarts,
        "hybrid_length": result.hybrid_length,
        "failed_restarts": list(result.failed_seeds),
        "simplified": result.simplified,
        "clearance": physical,
        "planner_clearance": scenario.planner.clearance,
        "n_vertices": result.n_vertices,
        "waypoints": result.waypoints.tolist(),
    }


def _run(args: argparse.Namespace) -> int:
    if args.out:
        check_output_file(args.out, "--out", (".json",))
    if args.plot:
        check_output_file(args.plot, "--plot", FIGURE_FORMATS)
    sc = load_from_args(args)
    names = (*planner_names(), EXACT_PLANNER)
    if args.planner is not None and args.planner not in names:
        raise PlannerInputError("planner", args.planner, "one of " + ", ".join(names))
    result = plan_scenario(
        sc,
        algorithm=args.planner,
        iterations=args.iterations,
        time_limit=args.time_limit,
        seed=args.seed,
        simplify=args.simplify,
        record_tree=bool(args.plot),
        restarts=args.restarts,
    )
    summary = plan_summary(result, sc)
    if args.out:
        write_json(args.out, summary)
    if args.plot:
        from leadfollow.sim.figures.paths import draw_plan

        save_figure(draw_plan(sc, result), args.plot, dpi=120)
    if args.json:
        print_json(summary)
        return 0
    for line in plan_lines(result, sc, summary):
        print(line)
    for name in ("out", "plot"):
        if getattr(args, name):
            print(f"wrote        {getattr(args, name)}")
    return 0


def _gap_text(result: PlanResult) -> str:
    if result.gap is None:
        return result.optimum_note or "no optimum"
    if result.optimal_exact:
        return f"exact optimum {result.optimal_length:.3f}, gap {100 * result.gap:+.2f} %"
    return (
        f"straight-line lower bound {result.optimal_length:.3f}, gap at most "
        f"{100 * result.gap:+.2f} %"
    )


def _restart_lines(result: PlanResult) -> list[str]:
    if not result.restarts:
        return []
    lengths = ", ".join(f"{r.length:.3f}" for r in result.restarts)
    seeds = ", ".join(str(r.seed) for r in result.restarts)
    failed = (
        f"; {len(result.failed_seeds)} more found no path (seeds "
        + ", ".join(map(str, result.failed_seeds))
        + ")"
        if result.failed_seeds
        else ""
    )
    return [
        f"restarts     {len(result.restarts)} (seeds {seeds}){failed}",
        f"             lengths {lengths}; hybrid {result.hybrid_length:.3f}",
    ]


def plan_lines(result: PlanResult, sc: Scenario, summary: dict[str, Any]) -> list[str]:
    """The text report of a plan (what ``leadfollow plan`` prints before the files)."""
    if result.planner == EXACT_PLANNER:
        lines = [
            f"planner      exact (tangent-graph optimum, waypoints at range {sc.planner.range:g})",
            f"budget       none (deterministic), time {result.seconds:.3f} s",
        ]
    else:
        info = planner_info(result.planner)
        lines = [
            f"planner      {result.planner} ({info.description}), seed {result.seed}",
            f"budget       {result.iterations} {info.budget}, solve time {result.seconds:.3f} s",
        ]
    lines += _restart_lines(result)
    lines.append(f"length       {result.length:.3f}  ({_gap_text(result)})")
    if result.simplified:
        lines.append(f"             {result.raw_length:.3f} before simplification")
    size = "n/a" if result.n_vertices is None else result.n_vertices
    margin = f" (planned around radii + {sc.planner.clearance:g})" if sc.planner.clearance else ""
    clear = "inf" if summary["clearance"] is None else f"{summary['clearance']:.3g}"
    lines.append(
        f"waypoints    {len(result.waypoints)}, tree size {size}, clearance {clear} to the "
        f"obstacles{margin}"
    )
    return lines
