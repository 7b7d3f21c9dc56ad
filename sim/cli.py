"""The ``leadfollow`` command line.

Each subcommand lives in ``sim/commands/<name>.py`` and registers itself through
``register(subparsers)``. Errors are one line on stderr: exit 2 for bad input (a scenario field,
an option, a file), 1 for a run that failed (no path found, an unstable integration), 130 when
interrupted.

Examples
--------
>>> main(["scenario", "list"])  # doctest: +ELLIPSIS
maze ...
paper ...
0
"""

from __future__ import annotations

import argparse
import gc
import sys
from collections.abc import Sequence
from types import ModuleType

from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.sim.errors import ScenarioError, SimulationError

__all__ = ["INPUT_ERRORS", "RUN_ERRORS", "build_parser", "main"]

#: Exceptions that are a user's mistake: one line, exit 2.
INPUT_ERRORS = (ScenarioError, PlannerInputError, ConsensusInputError)
#: Exceptions that are a failed run: one line, exit 1.
RUN_ERRORS = (PlanningError, SimulationError)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2), not a usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _command_modules() -> list[ModuleType]:
    from leadfollow.sim.commands import COMMANDS

    return COMMANDS


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (all subcommands)."""
    parser = _Parser(
        prog="leadfollow",
        description="Leader-follower navigation: OMPL RRT* leader paths, SNI consensus "
        "followers over a switching radius graph, potential fields.",
    )
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="show OMPL's log (-v info, -vv debug)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for module in _command_modules():
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.verbose:
        from leadfollow.planner.ompl_backend import set_log_level

        set_log_level("info" if args.verbose == 1 else "debug")
    try:
        status = int(args.func(args) or 0)
    except INPUT_ERRORS as exc:
        print(f"leadfollow {args.command}: error: {exc}", file=sys.stderr)
        status = 2
    except RUN_ERRORS as exc:
        print(f"leadfollow {args.command}: failed: {exc}", file=sys.stderr)
        status = 1
    except KeyboardInterrupt:
        print(f"leadfollow {args.command}: interrupted", file=sys.stderr)
        status = 130
    except BrokenPipeError:
        status = 0
    # Collect reference cycles that still hold OMPL objects before interpreter shutdown.
    gc.collect()
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
