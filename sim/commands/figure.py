"""``leadfollow figure KIND ...``: the paper's figures and the analysis plots.

Each figure kind registers itself here from its own function; kinds: ``paths`` (Fig. 1),
``gain`` (Nyquist plot and closed-loop poles against k, :mod:`leadfollow.sim.figures.gain`).
"""

from __future__ import annotations

import argparse

from leadfollow.sim.commands.common import (
    add_scenario_argument,
    load_from_args,
    nonneg_int,
    positive_iterations,
)
from leadfollow.sim.commands.gain import register_figure as _register_gain
from leadfollow.sim.outputs import FIGURE_FORMATS, check_output_file, save_figure

__all__ = ["KINDS", "register"]


def _register_paths(kinds: argparse._SubParsersAction) -> None:
    p = kinds.add_parser("paths", help="Fig. 1: RRT* paths after 1000/2000/3000/5000 iterations")
    add_scenario_argument(p)
    p.add_argument("--out", required=True, metavar="FILE.png")
    p.add_argument(
        "--iterations",
        type=positive_iterations,
        nargs="+",
        metavar="N",
        default=[1000, 2000, 3000, 5000],
        help="budgets, one panel each",
    )
    p.add_argument("--seed", type=nonneg_int, metavar="S")
    p.set_defaults(func=_paths)


def _paths(args: argparse.Namespace) -> int:
    from leadfollow.sim.figures.paths import paths_figure

    check_output_file(args.out, "--out", FIGURE_FORMATS)
    sc = load_from_args(args)
    out = paths_figure(sc, budgets=args.iterations, seed=args.seed)
    save_figure(out.figure, args.out, dpi=110)
    for r in out.results:
        gap = f", gap {100 * r.gap:+.2f} %" if r.gap is not None else ""
        print(f"{r.iterations:>6} iterations: length {r.length:.3f}{gap}")
    print(f"wrote {args.out}")
    return 0


#: Figure kinds: name -> function adding its parser.
KINDS = {"paths": _register_paths, "gain": _register_gain}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``figure`` with one sub-parser per kind."""
    p = sub.add_parser("figure", help="draw the paper's figures and analysis plots")
    kinds = p.add_subparsers(dest="kind", metavar="KIND")
    kinds.required = True
    for add in KINDS.values():
        add(kinds)
