"""``leadfollow gain``: is C(s) SNI, what is k*, is k safe (a scenario or C(s) and an edge list).

Scenario mode analyses the scenario's C(s) and k on its initial rho-disk graph and for
switching; ad-hoc mode takes C(s) and an edge list (node 0 the leader, 1..N the followers).
The work is :mod:`leadfollow.sim.analysis` (imported on use: it pulls in ``control``, ~1.5 s, which
the other commands should not pay for); this module parses the arguments
(:mod:`leadfollow.sim.commands.gain_args`) and prints (:mod:`leadfollow.sim.commands.gain_report`).
:func:`register_figure` adds the same arguments to ``leadfollow figure gain``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import TYPE_CHECKING, Any

from leadfollow.sim.commands.common import (
    add_json_argument,
    add_scenario_argument,
    load_from_args,
    positive_float,
    positive_int,
    print_json,
)
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.outputs import FIGURE_FORMATS, check_output_file, save_figure

if TYPE_CHECKING:
    from leadfollow.sim.analysis import GainAnalysis
    from leadfollow.sim.scenario import Scenario

__all__ = ["add_gain_arguments", "analysis_from_args", "register", "register_figure"]


def _nonneg_float(text: str) -> float:
    """A finite number >= 0 (``--delay``)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


_AD_HOC = ("num", "den", "edges", "weights")


def add_gain_arguments(p: argparse.ArgumentParser) -> None:
    """SCENARIO (+ ``--followers``) or ``--num/--den/--edges`` (+ ``--weights``,
    ``--followers``), and ``--k``."""
    add_scenario_argument(p, nargs="?")
    g = p.add_argument_group("ad hoc (instead of SCENARIO)")
    g.add_argument(
        "--num",
        metavar="C,..",
        help="numerator of C(s), highest power first, e.g. 1 (negative first: --num=-1,2)",
    )
    g.add_argument("--den", metavar="C,..", help="denominator of C(s), e.g. 1,2,1")
    g.add_argument(
        "--edges",
        metavar="I-J,..",
        help="undirected edges, node 0 = leader, 1..N followers, e.g. 0-1,1-2,2-3,3-4",
    )
    g.add_argument("--weights", metavar="W,..", help="one non-negative weight per edge")
    p.add_argument(
        "--followers",
        type=positive_int,
        metavar="N",
        help="number of followers: with SCENARIO it overrides followers.count (spawned from "
        "followers.seed); ad hoc the default is the largest node index (needed for isolated "
        "ones)",
    )
    p.add_argument(
        "--k",
        type=positive_float,
        metavar="K",
        help="consensus gain to judge (default: the scenario's control.k; ad hoc: none, "
        "bounds only)",
    )
    p.add_argument(
        "--no-switching",
        dest="switching",
        action="store_false",
        help="skip the switching certificate (an SDP bisection)",
    )


def _scenario(args: argparse.Namespace) -> Scenario:
    sc = load_from_args(args)
    if args.followers is not None:
        from leadfollow.sim.scenario import with_overrides

        sc = with_overrides(sc, {"followers.count": args.followers})
    return sc


def analysis_from_args(args: argparse.Namespace, scenario: Scenario | None = None) -> GainAnalysis:
    """The :class:`GainAnalysis` the arguments ask for (one-line errors, exit 2);
    ``scenario``: the arguments' scenario when the caller has loaded it already."""
    from leadfollow.sim.analysis import analyse_edges, analyse_scenario
    from leadfollow.sim.commands.gain_args import parse_edges, parse_numbers

    given = [name for name in _AD_HOC if getattr(args, name) is not None]
    if args.scenario is not None:
        if given:
            raise ScenarioError(
                "SCENARIO",
                args.scenario,
                f"either SCENARIO or --num/--den/--edges, not both (got --{given[0]} too)",
            )
        sc = _scenario(args) if scenario is None else scenario
        return analyse_scenario(sc, k=args.k, switching=args.switching)
    missing = [f"--{name}" for name in ("num", "den", "edges") if getattr(args, name) is None]
    if missing:
        raise ScenarioError(
            "SCENARIO",
            None,
            "a scenario, or C(s) and a graph as --num, --den and --edges "
            f"(missing {', '.join(missing)})",
        )
    return analyse_edges(
        parse_numbers(args.num, "controller.num"),
        parse_numbers(args.den, "controller.den"),
        parse_edges(args.edges),
        k=args.k,
        weights=None if args.weights is None else parse_numbers(args.weights, "weights"),
        n_followers=args.followers,
        switching=args.switching,
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gain``."""
    p = sub.add_parser(
        "gain",
        help="SNI test of C(s), the gain bound k*, and whether k is safe under switching",
        description="Is C(s) strictly negative imaginary, what is k* = GM(C(s)/s) / "
        "lambda_max(H) on the graph, the bound GM / (N + 1) over every graph, the largest k "
        "certified for arbitrary switching, and where k stands. Either a SCENARIO (its C(s), "
        "k and initial disk graph) or --num/--den/--edges.",
    )
    add_gain_arguments(p)
    p.add_argument(
        "--delay",
        type=_nonneg_float,
        metavar="TAU",
        help="communication delay (s) to judge (default: the scenario's control.delay; ad "
        "hoc 0); the delay margin tau* of the graph is reported with or without it",
    )
    p.add_argument(
        "--delay-model",
        choices=("all", "neighbors"),
        help="the delay model (default: the scenario's control.delay_model, else 'all')",
    )
    add_json_argument(p)
    p.set_defaults(func=_run)


def _delay(analysis: GainAnalysis, args: argparse.Namespace, sc: Scenario | None) -> Any:
    """The :class:`~leadfollow.sim.delay_check.DelayReport` of the analysed graph (None
    without k, for a non-SNI C(s) or an unpinned graph)."""
    from leadfollow.sim.delay_check import delay_report

    if analysis.k is None:
        return None
    tau, model = args.delay, args.delay_model
    if sc is not None and (tau is None or model is None):
        tau = sc.control.delay if tau is None else tau
        model = sc.control.delay_model if model is None else model
    li, gv = ("direct", 1.0) if sc is None else (sc.control.leader_info, sc.control.observer_gain)
    return delay_report(
        analysis.controller, analysis.k, analysis.adjacency, tau or 0.0, model or "all",
        leader_info=li, observer_gain=gv,
    )  # fmt: skip


def _run(args: argparse.Namespace) -> int:
    from leadfollow.sim.commands.gain_report import format_report
    from leadfollow.sim.delay_check import delay_lines

    ad_hoc = any(getattr(args, name) is not None for name in _AD_HOC)  # refused with SCENARIO
    sc = _scenario(args) if args.scenario is not None and not ad_hoc else None  # loaded once
    analysis = analysis_from_args(args, sc)
    info = ""
    if sc is not None and analysis.positions is not None:
        import numpy as np
        from leadfollow.sim.admission import check_leader_info

        if sc.control.leader_info != "direct":  # what the mode guarantees (H_relay's k*, ...)
            x = np.asarray(analysis.positions)[1:]
            info = check_leader_info(sc, x, spectrum=analysis.report.spectrum).text
    delay = _delay(analysis, args, sc)
    if args.json:
        out = {**analysis.to_dict(), **({"leader_info": info} if info else {})}
        if delay is not None:
            out["delay"] = dataclasses.asdict(delay)  # print_json makes inf/NaN null
        print_json(out)
    else:
        print(format_report(analysis) + (f"\n{'leader info':<14} {info}" if info else ""))
        for label, text in delay_lines(delay) if delay is not None else []:
            print(f"{label:<14} {text}")
    return 0


def register_figure(kinds: argparse._SubParsersAction) -> None:
    """Add ``figure gain``: Nyquist plot with the -1/(k lambda) points and pole loci."""
    p = kinds.add_parser(
        "gain",
        help="Nyquist plot of C(jw)/(jw) with -1/(k lambda) marked, closed-loop poles against k",
    )
    add_gain_arguments(p)
    p.add_argument("--out", required=True, metavar="FILE.png")
    p.add_argument(
        "--no-onsets",
        action="store_true",
        help="skip the simulated delay onsets of panel (d) (SCENARIO only: bisections over "
        "the delay through the simulation, at k and k*/2)",
    )
    p.set_defaults(func=_figure)


def _figure(args: argparse.Namespace) -> int:
    from leadfollow.sim.errors import SimulationError
    from leadfollow.sim.figures.gain import delay_onsets, gain_figure

    check_output_file(args.out, "--out", FIGURE_FORMATS)
    analysis = analysis_from_args(args)
    onsets: tuple[Any, ...] = ()
    if not args.no_onsets:
        try:
            onsets = delay_onsets(analysis)
        except SimulationError as exc:  # drawn without them, said so
            print(f"simulated delay onsets left out: {exc}")
    save_figure(gain_figure(analysis, onsets=onsets), args.out, dpi=110)
    r = analysis.report
    print(f"{analysis.controller}; lambda_max {r.lambda_max:.6g}; k* {r.k_star:.6g}")
    for o in onsets:
        print(
            f"k = {o.k:g}: tau* {o.tau_star:.5g} s, simulated onset in ({o.tau_lo:.5g}, "
            f"{o.tau_hi:.5g}] s ({100 * o.relative_error:+.1f} %, {o.runs} runs)"
        )
    print(f"wrote {args.out}")
    return 0
