"""``leadfollow view DIR``: write ``DIR/replay.html``, a self-contained interactive replay."""

from __future__ import annotations

import argparse
from pathlib import Path

from leadfollow.sim.commands.common import positive_int
from leadfollow.sim.replay import DEFAULT_MAX_BYTES, Replay, write_replay

__all__ = ["describe", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``view``."""
    p = sub.add_parser(
        "view",
        help="write DIR/replay.html, an interactive replay of a finished run",
        description="Read a run directory written by `leadfollow simulate` and write one "
        "self-contained HTML file (no network requests) with a canvas player: obstacles, the "
        "leader's path and the exact optimum, the agents, the rho-graph, a time slider, and "
        "the run's summary. Long or large runs are decimated in time (the page says so); 3-D "
        "runs are drawn as their x-y projection.",
    )
    p.add_argument("run", metavar="DIR", help="run directory (the --out of leadfollow simulate)")
    p.add_argument("--out", metavar="FILE", help="HTML file to write (default: DIR/replay.html)")
    p.add_argument(
        "--max-bytes",
        type=positive_int,
        default=DEFAULT_MAX_BYTES,
        metavar="B",
        help=f"budget for the embedded positions before decimating (default {DEFAULT_MAX_BYTES})",
    )
    p.set_defaults(func=_run)


def describe(rep: Replay) -> str:
    """One line about a written replay: path, size, frames, decimation."""
    frames = (
        f"{rep.frames} frames"
        if rep.stride == 1
        else f"{rep.frames} of {rep.recorded} frames (every {rep.stride}th)"
    )
    return f"{rep.path} ({rep.bytes / 1e6:.2f} MB, {frames}, {rep.projection})"


def _run(args: argparse.Namespace) -> int:
    rep = write_replay(Path(args.run), args.out, max_bytes=args.max_bytes)
    print(f"wrote         {describe(rep)}")
    return 0
