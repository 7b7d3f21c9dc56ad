"""``leadfollow scenario list | show NAME | check FILE``."""

from __future__ import annotations

import argparse
from pathlib import Path

from leadfollow.sim.commands.common import add_scenario_argument, load_from_args
from leadfollow.sim.scenario import (
    builtin_names,
    builtin_text,
    dumps_toml,
    initial_positions,
    load_scenario,
)

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``scenario`` and its three actions."""
    p = sub.add_parser(
        "scenario",
        help="list, show or check scenarios",
        description="List the built-in scenarios, print one as loadable TOML, "
        "or validate a scenario file.",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    lst = actions.add_parser("list", help="list built-in scenarios")
    lst.set_defaults(func=_list)
    show = actions.add_parser("show", help="print a scenario as TOML (`show paper > mine.toml`)")
    add_scenario_argument(show)
    show.set_defaults(func=_show)
    check = actions.add_parser("check", help="validate a scenario and summarise it")
    add_scenario_argument(check)
    check.set_defaults(func=_check)


def _list(args: argparse.Namespace) -> int:
    for name in builtin_names():
        sc = load_scenario(name)
        print(f"{name:<12} {sc.description}")
    return 0


def _show(args: argparse.Namespace) -> int:
    if args.scenario in builtin_names() and not Path(args.scenario).is_file():
        print(builtin_text(args.scenario), end="")
    else:
        print(dumps_toml(load_from_args(args).to_dict()), end="")
    return 0


def _check(args: argparse.Namespace) -> int:
    sc = load_from_args(args)
    x = initial_positions(sc)
    ws = sc.workspace
    print(f"{sc.source}: ok")
    print(f"  {sc.dim}-D box {list(ws.lower)} .. {list(ws.upper)}, {ws.n_obstacles} obstacles")
    print(
        f"  leader {list(sc.leader.start)} -> {list(sc.leader.goal)}; "
        f"{sc.planner.algorithm}, {sc.planner.iterations} iterations, seed {sc.planner.seed}"
    )
    print(
        f"  {sc.followers.count} followers, min clearance at spawn "
        f"{float(ws.clearance(x).min()) if ws.n_obstacles else float('inf'):.3g}"
    )
    c = sc.control
    print(
        f"  k = {c.k:g}, C(s) = {list(c.num)} / {list(c.den)}, rho = {c.rho:g}, gamma = {c.gamma:g}"
    )
    print(f"  dt = {sc.sim.dt:g} s, duration = {sc.sim.duration:g} s, {sc.sim.integrator}")
    return 0
