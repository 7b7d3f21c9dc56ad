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
    import time

    from leadfollow.planner.errors import PlanningError
    from leadfollow.sim.analysis import check_magnitudes
    from leadfollow.sim.budget import available_memory, check_run, format_bytes, run_steps
    from leadfollow.sim.errors import ScenarioError
    from leadfollow.sim.integrator import check_dt
    from leadfollow.sim.planning import planning_problem
    from leadfollow.sim.recording import recorded_rows, row_bytes
    from leadfollow.sim.simulate import (
        check_gain,
        guarded_lambda,
        make_params,
        resolve_record_every,
        spawn_margins,
    )

    sc = load_from_args(args)
    ws = sc.workspace
    lines: list[str] = []

    def say(label: str, text: str) -> None:
        lines.append(f"  {label:<10} {text}")

    say(
        "schema",
        f"ok: {sc.dim}-D box {list(ws.lower)} .. {list(ws.upper)}, {ws.n_obstacles} obstacles",
    )
    # 1. sizes: the steps cap and the memory of everything but the recorded series; what the
    # default recording (--record-every auto) writes
    check_run(sc, record_every=10**9)
    nc = len(sc.control.den) - 1
    steps = int(run_steps(sc.sim.dt, sc.sim.duration))
    stride = resolve_record_every("auto", sc)
    row = row_bytes(sc.followers.count, sc.dim, nc)
    kept = "every step" if stride == 1 else f"one step in {stride}"
    full = "" if stride == 1 else f"every step: {format_bytes(recorded_rows(steps, 1) * row)}; "
    say(
        "size",
        f"ok: {steps} steps; --record-every auto keeps {kept}: "
        f"{format_bytes(recorded_rows(steps, stride) * row)} of positions and controller states "
        f"({full}{format_bytes(available_memory())} of memory available)",
    )
    # 2. magnitudes of k and C(s)
    check_magnitudes(sc)
    # 3. the planning problem and the goal's reachability in the exact (2-D) tangent graph
    problem = planning_problem(sc)
    margin = f" around radii + {sc.planner.clearance:g}" if sc.planner.clearance else ""
    if sc.dim == 2:
        from leadfollow.planner.optimal import shortest_path

        try:
            opt = shortest_path(problem.workspace, problem.start, problem.goal)
        except PlanningError as exc:
            raise ScenarioError(
                "leader.goal",
                list(sc.leader.goal),
                f"a goal reachable from leader.start{margin} ({exc})",
            ) from None
        reach = f"goal reachable, exact shortest path {opt.length:.2f}{margin}"
    else:
        reach = "start and goal free (no exact reachability test in 3-D)"
    say(
        "leader",
        f"ok: {list(sc.leader.start)} -> {list(sc.leader.goal)}; {reach}; "
        f"{sc.planner.algorithm}, {sc.planner.iterations} iterations, seed {sc.planner.seed}",
    )
    # 4. the followers' spawn (capacity estimate, then the draw itself)
    t0 = time.perf_counter()
    x = initial_positions(sc)
    sep, clear = spawn_margins(sc, x)
    spawn_clear = float(ws.clearance(x).min()) if ws.n_obstacles else float("inf")
    how = "listed" if sc.followers.positions is not None else "spawned"
    say(
        "followers",
        f"ok: {sc.followers.count} followers {how} in {time.perf_counter() - t0:.2f} s, min "
        f"clearance at spawn {spawn_clear:.3g}",
    )
    # 5. the gain: C(s) SNI and k inside the bound for every graph (what simulate enforces)
    gain = check_gain(sc)
    c = sc.control
    if not gain.ok:
        why = (
            f"C(s) is not SNI ({gain.report.sni_reason})"
            if not gain.sni
            else f"k inside 0 < k < k* = {gain.bound:.4g} = GM/lambda_max(H) of the initial graph "
            "(simulate refuses it without --allow-unstable-gain)"
        )
        field = "control.controller" if not gain.sni else "control.k"
        raise ScenarioError(field, c.k if gain.sni else [list(c.num), list(c.den)], why)
    say(
        "gain",
        f"ok: k = {c.k:g}, C(s) = {list(c.num)} / {list(c.den)} SNI, below k* = {gain.bound:.4g} "
        f"of the initial graph (GM/(N+1) = {gain.k_star_all_graphs:.4g}), certified switching "
        f"{gain.k_certified_switching:.4g}; "
        f"rho = {c.rho:g}, gamma = {c.gamma:g}",
    )
    # 6. the time step against the stiffest repulsion at the spawn
    try:
        hint = check_dt(
            sc.sim.dt,
            make_params(sc),
            sc.followers.count,
            method=sc.sim.integrator,
            min_separation=sep,
            min_clearance=clear,
            max_lambda=guarded_lambda(gain),
        )
    except ScenarioError as exc:
        raise ScenarioError("sim.dt", sc.sim.dt, exc.expected) from None
    say(
        "dt",
        f"ok: dt = {sc.sim.dt:g} s <= {hint.dt:.3g} ({sc.sim.integrator}, limited by "
        f"{hint.limiting}), duration = {sc.sim.duration:g} s",
    )
    print(f"{sc.source}: ok (every check that needs no simulation)")
    print("\n".join(lines))
    return 0
