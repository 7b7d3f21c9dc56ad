"""``leadfollow scenario list | show NAME | check FILE``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from leadfollow.sim.commands.common import add_scenario_argument, load_from_args
from leadfollow.sim.scenario import (
    builtin_names,
    builtin_text,
    dumps_toml,
    load_scenario,
)

if TYPE_CHECKING:
    from leadfollow.sim.admission import Admission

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
    """Every check :func:`leadfollow.sim.admission.admit` runs before a run, one line each."""
    from leadfollow.sim.admission import admit

    sc = load_from_args(args)
    adm = admit(sc)  # refuses exactly what simulate refuses (without --allow-unstable-gain)
    ws = sc.workspace
    lines = [
        (
            "schema",
            f"ok: {sc.dim}-D box {list(ws.lower)} .. {list(ws.upper)}, {ws.n_obstacles} obstacles",
        ),
        ("size", _size_line(adm)),
        (
            "leader",
            f"ok: {list(sc.leader.start)} -> {list(sc.leader.goal)}; {adm.leader.note}; "
            f"{sc.planner.algorithm}, {sc.planner.iterations} iterations, seed {sc.planner.seed}",
        ),
        ("followers", _followers_line(adm)),
        ("gain", _gain_line(adm)),
        *([("info", adm.leader_info.text)] if adm.leader_info and adm.leader_info.text else []),
        *_delay_lines(adm),
        (
            "dt",
            f"ok: dt = {sc.sim.dt:g} s <= {adm.dt_hint.dt:.3g} ({sc.sim.integrator}, limited "
            f"by {adm.dt_hint.limiting}), duration = {sc.sim.duration:g} s",
        ),
    ]
    print(f"{sc.source}: ok (every check that needs no simulation)")
    print("\n".join(f"  {label:<10} {text}" for label, text in lines))
    return 0


def _size_line(adm: Admission) -> str:
    """The steps, and what the default recording (``--record-every auto``) keeps."""
    from leadfollow.sim.budget import available_memory, format_bytes
    from leadfollow.sim.recording import recorded_rows, row_bytes

    sc = adm.scenario
    stride, steps = adm.record_every, adm.steps
    row = row_bytes(sc.followers.count, sc.dim, len(sc.control.den) - 1, sc.followers.nh)
    kept = "every step" if stride == 1 else f"one step in {stride}"
    full = "" if stride == 1 else f"every step: {format_bytes(recorded_rows(steps, 1) * row)}; "
    return (
        f"ok: {steps} steps; --record-every auto keeps {kept}: "
        f"{format_bytes(recorded_rows(steps, stride) * row)} of positions and controller states "
        f"({full}{format_bytes(available_memory())} of memory available)"
    )


def _followers_line(adm: Admission) -> str:
    sc = adm.scenario
    ws = sc.workspace
    spawn_clear = float(ws.clearance(adm.positions).min()) if ws.n_obstacles else float("inf")
    how = "listed" if sc.followers.positions is not None else "spawned"
    return (
        f"ok: {sc.followers.count} followers {how} in {adm.spawn_seconds:.2f} s, min "
        f"clearance at spawn {spawn_clear:.3g}"
    )


def _delay_lines(adm: Admission) -> list[tuple[str, str]]:
    """The delay margin on the initial graph (issue 20), computed also without a delay (the
    margin at the scenario's k is what a user picks a delay against)."""
    from leadfollow.sim.admission import scenario_delay
    from leadfollow.sim.delay_check import delay_lines

    r = adm.delay if adm.delay is not None else scenario_delay(adm.scenario, adm.positions)
    if r is None:
        return []
    return [(lab, "ok: " + txt if lab == "delay" else txt) for lab, txt in delay_lines(r)]


def _gain_line(adm: Admission) -> str:
    c, gain = adm.scenario.control, adm.gain
    return (
        f"ok: k = {c.k:g}, C(s) = {list(c.num)} / {list(c.den)} SNI, below k* = {gain.bound:.4g} "
        + ("(the relay's) " if c.leader_info == "relay" else "")
        + f"of the initial graph (GM/(N+1) = {gain.k_star_all_graphs:.4g}), certified switching "
        f"{gain.k_certified_switching:.4g}; rho = {c.rho:g}, gamma = {c.gamma:g}"
    )
