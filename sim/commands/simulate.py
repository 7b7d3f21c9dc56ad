"""``leadfollow simulate SCENARIO``: the full leader-follower run, its data and its figures."""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from pathlib import Path

from leadfollow.sim.commands.common import (
    add_json_argument,
    add_scenario_argument,
    add_threads_argument,
    load_from_args,
    nonneg_int,
    positive_float,
    positive_int,
    print_json,
    record_stride,
)
from leadfollow.sim.outputs import (
    clean_stale_temporaries,
    ensure_output_dir,
    replace_run_files,
    safe_label,
    save_figure,
    save_npy,
    save_npz,
    write_json,
    write_text,
)
from leadfollow.sim.recording import STREAMED
from leadfollow.sim.results import SimulationResult, Summary
from leadfollow.sim.scenario import Scenario, dumps_toml, with_overrides
from leadfollow.sim.simulate import simulate, tty_progress

__all__ = ["RUN_FILES", "register", "summary_lines", "write_outputs"]

#: Every file a run may write into --out. A new run into the same folder removes the ones it
#: does not write (a previous run's figures never sit next to this run's results) and any
#: temporary file a killed run left behind; other files in the folder are not touched.
RUN_FILES = (
    "positions.npy",
    "controller_states.npy",
    "headings.npy",
    "results.npz",
    "summary.json",
    "scenario.toml",
    "snapshots.png",
    "tracking_error.png",
    "graph.png",
    "animation.gif",
    "animation.mp4",
    "replay.html",
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate``."""
    p = sub.add_parser(
        "simulate",
        help="run the leader-follower simulation and write its data and figures",
        description="Plan the leader's path, check the gain against Theorem 1's bound, integrate "
        "the followers over the switching rho-graph, and write positions.npy, "
        "controller_states.npy, results.npz, summary.json and "
        "the figures (snapshots, tracking error, graph) to --out. The folder holds one run: "
        "rerunning into it replaces the previous run's files (those this run does not write, "
        "e.g. figures after --no-figures, are deleted, as are temporary files of a killed "
        "run); other files are left alone.",
    )
    add_scenario_argument(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory, replacing the previous run's files in it (default: "
        "out/<scenario name>, made a safe file name)",
    )
    p.add_argument("--followers", type=positive_int, metavar="N", help="number of followers")
    p.add_argument("--seed", type=nonneg_int, metavar="S", help="seed of the followers' spawn")
    p.add_argument("--duration", type=positive_float, metavar="T", help="simulated seconds")
    p.add_argument("--dt", type=positive_float, metavar="DT", help="integration step (s)")
    p.add_argument(
        "--record-every",
        type=record_stride,
        default="auto",
        metavar="K",
        help="record every K-th step (metrics use every step); positions and controller "
        "states stream to DIR/positions.npy and controller_states.npy during the run. "
        "Default auto: every step while those files stay within 256 MiB, else the smallest "
        "K that keeps them there (printed, and record_every in summary.json)",
    )
    p.add_argument("--animate", action="store_true", help="also write animation.gif (and .mp4)")
    p.add_argument(
        "--view", action="store_true", help="also write replay.html (see `leadfollow view`)"
    )
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="write only the data (.npy, results.npz, summary.json, scenario.toml)",
    )
    add_json_argument(p, help="print the summary as one JSON object")
    add_threads_argument(
        p,
        help="threads of the compiled loop above 64 followers (default: numba's, "
        "NUMBA_NUM_THREADS or every CPU); the results are the same bits with any count",
    )
    p.add_argument(
        "--allow-unstable-gain",
        action="store_true",
        help="run even when k >= k* of the initial graph, and go on through visited graphs "
        "that are unstable when frozen (warns; summary.json worst_gain_ratio >= 1)",
    )
    p.set_defaults(func=_run)


def write_outputs(
    scenario: Scenario,
    result: SimulationResult,
    out: Path,
    *,
    figures: bool = True,
    animate: bool = False,
) -> list[Path]:
    """Write every output of a run into ``out`` (each file atomically); return the paths."""
    written: list[Path] = []
    arrays = result.arrays
    for name in STREAMED:  # the per-agent series: one .npy each, streamed during the run or not
        if name not in arrays:  # the headings of point followers
            continue
        target = out / f"{name}.npy"
        if name in result.files:
            os.replace(result.files[name], target)
        else:
            save_npy(target, arrays[name])
        written.append(target)
    names = [p.name for p in written] + ["results.npz", "summary.json", "scenario.toml"]
    if figures:
        names += ["snapshots.png", "tracking_error.png", "graph.png"]
    if animate:
        names += ["animation.gif", "animation.mp4"]
    # after the streamed files are in place: their temporaries are not stale
    replace_run_files(out, RUN_FILES, keep=tuple(names))
    save_npz(out / "results.npz", **{k: v for k, v in arrays.items() if k not in STREAMED})
    written.append(out / "results.npz")
    write_json(out / "summary.json", result.summary.to_dict())
    written.append(out / "summary.json")
    write_text(out / "scenario.toml", dumps_toml(scenario.to_dict()))
    written.append(out / "scenario.toml")
    if figures:
        from leadfollow.sim.figures.run import graph_figure, snapshots_figure, tracking_error_figure

        for name, fig in (
            ("snapshots.png", snapshots_figure(scenario, result)),
            (
                "tracking_error.png",
                tracking_error_figure(
                    result,
                    scenario.followers.offsets_array(scenario.dim),
                    scenario.sim.collision_distance,
                ),
            ),
            ("graph.png", graph_figure(result)),
        ):
            save_figure(fig, out / name, dpi=110)
            written.append(out / name)
    if animate:
        from leadfollow.sim.figures.run import save_animation

        written += save_animation(scenario, result, out / "animation.gif")
    return written


def _scenario(args: argparse.Namespace) -> Scenario:
    """The scenario with the command line's overrides."""
    sc = load_from_args(args)
    overrides = {
        "followers.count": args.followers,
        "followers.seed": args.seed,
        "sim.duration": args.duration,
        "sim.dt": args.dt,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return with_overrides(sc, overrides) if overrides else sc


def _simulate(sc: Scenario, args: argparse.Namespace, out: Path) -> SimulationResult:
    """Run, streaming into ``out``; RuntimeWarnings become one ``warning:`` line each."""
    progress = None if args.json else tty_progress(f"simulate {sc.name}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        result = simulate(
            sc,
            allow_unstable_gain=args.allow_unstable_gain,
            record_every=args.record_every,
            record_dir=out,
            progress=progress,
        )
    for w in caught:
        print(f"leadfollow simulate: warning: {w.message}", file=sys.stderr)
    return result


def _arrival_text(s: Summary) -> str:
    ref = s.reference
    if not s.arrived:
        return (
            f"not within {s.duration:g} s (farthest follower {s.final_goal_distance:.2f} "
            "from the goal)"
        )
    return f"{s.arrival_time:.2f} s" + (
        f" ({ref.label}: {ref.arrival_time:g} s)" if ref is not None else ""
    )


def _gap_text(s: Summary) -> str:
    if s.gap is None:
        return ""
    if s.gap_exact:
        return f", gap {100 * s.gap:+.2f} % to the exact optimum {s.optimal_length:.2f}"
    return (
        f", gap at most {100 * s.gap:+.2f} % (to the straight-line lower bound "
        f"{s.optimal_length:.2f})"
    )


def _delay_line(s: Summary) -> list[str]:
    """The gain line's delay figures (none without a delay)."""
    if not s.delay:
        return []
    if s.tau_star is None:
        return [f"delay         tau = {s.delay:g} s ({s.delay_model}): no margin computed"]
    bound = "" if s.tau_star_exact else " (a bound)"
    star = "inf" if s.tau_star == math.inf else f"{s.tau_star:.4g}"
    k_max = "" if s.delay_k_max is None else f", stable for k < {s.delay_k_max:.4g}"
    obs = s.observer_tau_star
    seen = ""
    if obs is not None:
        seen = "; observer tau* = " + ("inf" if obs == math.inf else f"{obs:.4g}") + " s"
    return [
        f"delay         tau = {s.delay:g} s ({s.delay_model} model): tau* initial graph = "
        f"{star} s{bound}{k_max}; tau* = 0 at k = k* on every graph{seen}"
    ]


def _filter_line(s: Summary) -> list[str]:
    """The CBF filter's figures (none under ``control.safety = "apf"``)."""
    if s.safety == "apf" or s.safety_distance is None:
        return []
    bound = (
        "no integration bound without control.max_speed"
        if s.cbf_separation_bound is None
        else f"guaranteed >= {s.cbf_separation_bound:.4g} between followers when feasible"
    )
    relaxed = f"{s.infeasible_steps} infeasible steps" + (
        f" (max violation {s.max_cbf_violation:.3g})" if s.infeasible_steps else ""
    )
    close = "agents closer than D_s"
    if s.model == "unicycle":  # the points are kept D_s + 2 d apart, the bound is the bodies'
        close = "look-ahead points closer than D_s + 2 d"
        bound = bound.replace("between followers", "between bodies")
    return [
        f"cbf filter    {s.safety}, D_s = {s.safety_distance:g}: {s.unsafe_steps} steps with "
        f"{close}, {relaxed}; {bound}"
    ]


def _body_line(s: Summary) -> list[str]:
    """The unicycles' figures (none for point followers)."""
    if s.model != "unicycle" or s.lookahead is None:
        return []
    frac = s.saturated_fraction or 0.0
    return [
        f"unicycles     look-ahead d = {s.lookahead:g}: positions are the look-ahead points "
        f"(bodies within d); {s.saturated_steps} saturated steps ({100 * frac:.3g} %)"
    ]


def summary_lines(sc: Scenario, s: Summary) -> list[str]:
    """The text report of a run, one line per topic (what ``leadfollow simulate`` prints)."""
    ratio = (
        f"max k lambda_max(H(t))/GM = {s.worst_gain_ratio:.3g} at t = {s.worst_gain_time:.2f} s"
        + (" (>= 1: a visited graph was unstable frozen)" if s.worst_gain_ratio >= 1 else "")
    )
    slot = "x_i - delta_i - x_0" if sc.followers.has_formation else "x_i - x_0"
    return [
        f"scenario      {sc.name}: {s.n_followers} followers, {s.dim}-D, {s.integrator} "
        f"dt = {s.dt:g} s, {s.steps} steps"
        + (f", recorded one step in {s.record_every}" if s.record_every > 1 else ""),
        f"leader path   {s.waypoints} waypoints, length {s.path_length:.2f}{_gap_text(s)}",
        f"gain          k = {s.k:g}: k* initial graph = {s.k_star:.4g}; for information: "
        f"GM/(N+1) = {s.k_star_all_graphs:.4g}, certified switching "
        f"{s.k_certified_switching:.4g}"
        + ("" if s.gain_ok else "  (OUTSIDE: run allowed by --allow-unstable-gain)"),
        *([f"leader info   {s.leader_info_guarantee}"] if s.leader_info_guarantee else []),
        *(
            [f"leader lag    max {s.max_leader_lag:.4g}, final {s.final_leader_lag:.4g}"]
            if s.max_leader_lag is not None and s.final_leader_lag is not None
            else []
        ),
        f"gain guard    {ratio}; analysis {s.analysis_seconds:.2f} s",
        *_delay_line(s),
        f"arrival       {_arrival_text(s)}",
        f"safety        min follower distance {s.min_agent_distance:.3f}, min obstacle "
        f"clearance {s.min_obstacle_clearance:.3f}, {s.collisions} collision steps",
        *_filter_line(s),
        *_body_line(s),
        f"leader        min follower-leader distance {s.min_leader_distance:.3f}, "
        f"{s.leader_collisions} follower-leader collision steps (in the count above)",
        f"workspace     {s.excursions} steps with a follower outside the box"
        + (f" (at most {s.max_excursion:.3f} outside)" if s.excursions else ""),
        f"tracking      final max |{slot}| = {s.final_tracking_error:.3f}",
        f"wall time     {s.wall_seconds:.1f} s",
    ]


def _run(args: argparse.Namespace) -> int:
    if args.threads is not None:
        from leadfollow.consensus.jit import set_threads

        set_threads(args.threads)
    sc = _scenario(args)
    out = ensure_output_dir(args.out or Path("out") / safe_label(sc.name))
    clean_stale_temporaries(out, RUN_FILES)
    result = _simulate(sc, args, out)
    written = write_outputs(sc, result, out, figures=not args.no_figures, animate=args.animate)
    if args.view:  # the run in memory: nothing is read back, the plan's optimum is reused
        from leadfollow.sim.replay import write_replay

        written.append(write_replay(result, out / "replay.html").path)
    if args.json:
        print_json(result.summary.to_dict())
        return 0
    for line in summary_lines(sc, result.summary):
        print(line)
    print(f"wrote         {out}/: " + ", ".join(p.name for p in written))
    return 0
