"""The ``leadfollow`` command line.

Each subcommand lives in ``sim/commands/<name>.py`` and registers itself through
``register(subparsers)``. Errors are one line on stderr: exit 2 for bad input (a scenario field,
an option, a file), 1 for a run that failed (no path found, an unstable integration, a write
that failed), 130 when interrupted. With ``--json`` a failure also prints
``{"error": {"kind", "field", "message"}}`` on stdout, so a script never reads an empty string.

Ctrl-C at any time, including while the heavy libraries (NumPy, OMPL, python-control) are still
being imported, prints ``interrupted`` and exits 130: this module imports nothing heavy at load
time and :func:`main` installs the SIGINT handling before it imports the subcommands.

Examples
--------
>>> main(["scenario", "list"])  # doctest: +ELLIPSIS
crowd ...
maze ...
paper ...
0
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from types import ModuleType

__all__ = ["MAX_ECHO", "build_parser", "error_line", "main"]

#: Longest echoed value in an error message (longer ones end in an ellipsis).
MAX_ECHO = 80

#: Options whose values may start with ``-`` (negative coefficients): ``--num -1,1`` is read
#: as ``--num=-1,1``.
_SIGNED_LIST_OPTIONS = ("--num", "--den", "--weights")


class _UsageError(Exception):
    """A usage error from argparse, reported by :func:`main` (one line, exit 2)."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog
        self.message = message


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2), not a usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        if len(message) > 4 * MAX_ECHO:
            message = message[: 4 * MAX_ECHO - 3] + "..."
        raise _UsageError(self.prog, message)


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


def _short(value: object) -> str:
    text = repr(value)
    if len(text) <= MAX_ECHO:
        return text
    if isinstance(value, str | os.PathLike) and os.sep in str(value):  # keep the file name
        return text[:24] + "..." + text[-(MAX_ECHO - 27) :]
    return text[: MAX_ECHO - 3] + "..."


def error_line(exc: BaseException) -> tuple[str | None, str]:
    """``(field, message)`` of an error, its echoed value capped at :data:`MAX_ECHO` chars.

    Examples
    --------
    >>> from leadfollow.sim.errors import ScenarioError
    >>> field, msg = error_line(ScenarioError("edges", "0-1," * 100, "pairs"))
    >>> field, len(msg) < 120, msg.endswith("...; expected pairs")
    ('edges', True, True)
    """
    field = getattr(exc, "field", None)
    if field is not None and hasattr(exc, "expected"):
        expected = str(exc.expected)
        if len(expected) > 4 * MAX_ECHO:
            expected = expected[: 4 * MAX_ECHO - 3] + "..."
        value = getattr(exc, "value", None)
        return str(field), f"{field}: got {_short(value)}; expected {expected}"
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.filename is not None:
        field = str(exc.filename)
        text = f"{exc.filename}: {exc.strerror or text}"
    if len(text) > 4 * MAX_ECHO:
        text = text[: 4 * MAX_ECHO - 3] + "..."
    return (None if field is None else str(field)), text


def _split_signed(argv: list[str]) -> list[str]:
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        tok = argv[i]
        if tok in _SIGNED_LIST_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            nxt = argv[i + 1]
            if nxt[1:2].isdigit() or nxt[1:2] == ".":
                out.append(f"{tok}={nxt}")
                next(it, None)
                continue
        out.append(tok)
    return out


def _wants_json(argv: Sequence[str]) -> bool:
    return "--json" in argv


def _report(
    command: str, kind: str, exc: BaseException | None, message: str, as_json: bool
) -> None:
    field = None
    if exc is not None:
        field, message = error_line(exc)
    word = {"input": "error", "run": "failed", "interrupted": "interrupted"}[kind]
    line = f"leadfollow {command}: {word}" + (f": {message}" if message else "")
    if as_json:
        import json

        obj = {"error": {"kind": kind, "field": field, "message": message or word}}
        try:
            sys.stdout.write(json.dumps(obj) + "\n")
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
    try:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


def _silence_stdout() -> None:
    """After a failed write to stdout, let the interpreter's final flush go nowhere."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    raw = list(sys.argv[1:] if argv is None else argv)
    as_json = _wants_json(raw)
    command = next((a for a in raw if not a.startswith("-")), "")
    if signal.getsignal(signal.SIGINT) is signal.SIG_DFL:  # pragma: no cover - embedded use
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return _main(_split_signed(raw), as_json)
    except KeyboardInterrupt:
        _report(command, "interrupted", None, "", as_json)
        return 130
    except Exception as exc:
        if not _interrupted(exc):
            raise
        _report(command, "interrupted", None, "", as_json)  # Ctrl-C inside a module's import
        return 130


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a Ctrl-C: an import interrupted part-way can surface as
    another exception chained to the ``KeyboardInterrupt``, e.g. ``ImportError`` from an
    extension module's initialisation (scipy's pybind11 modules) or ``RuntimeError: Error
    calling __set_name__`` from a class body (matplotlib's ``ScalarFormatter``)."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        # the chain Python itself would print: ``raise ... from None`` ends it
        cause = cause.__cause__ or (None if cause.__suppress_context__ else cause.__context__)
    return False


def _main(argv: list[str], as_json: bool) -> int:
    from leadfollow.consensus.errors import ConsensusInputError
    from leadfollow.planner.errors import PlannerInputError, PlanningError
    from leadfollow.sim.errors import ScenarioError, SimulationError

    input_errors = (ScenarioError, PlannerInputError, ConsensusInputError)
    run_errors = (PlanningError, SimulationError)
    args = _parse(argv, as_json)
    command = args.command
    as_json = bool(getattr(args, "json", False))
    if args.verbose:
        from leadfollow.planner.ompl_backend import set_log_level

        set_log_level("info" if args.verbose == 1 else "debug")
    status = 0
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()
    except input_errors as exc:
        _report(command, "input", exc, "", as_json)
        status = 2
    except run_errors as exc:
        _report(command, "run", exc, "", as_json)
        status = 1
    except KeyboardInterrupt:
        _report(command, "interrupted", None, "", as_json)
        status = 130
    except BrokenPipeError:
        _silence_stdout()
        status = 0
    except MemoryError:
        _report(command, "run", None, "out of memory (see docs: sizes are checked up front)", False)
        status = 1
    except OSError as exc:
        status = _os_error(command, exc, as_json)
    finally:
        # Collect reference cycles that still hold OMPL objects before interpreter shutdown.
        import gc

        gc.collect()
    return status


def _parse(argv: list[str], as_json: bool) -> argparse.Namespace:
    """The parsed command line; a usage error is one line (and a JSON error object with
    ``--json``), exit status 2 as argparse gives."""
    try:
        return build_parser().parse_args(argv)
    except _UsageError as exc:
        if as_json:
            import json
            import re

            m = re.match(r"argument ([^:]+):", exc.message)
            field = m.group(1).split("/")[-1] if m else None
            obj = {"error": {"kind": "input", "field": field, "message": exc.message}}
            print(json.dumps(obj))
        print(f"{exc.prog}: error: {exc.message} (see {exc.prog} --help)", file=sys.stderr)
        raise SystemExit(2) from None  # as argparse does


def _os_error(command: str, exc: OSError, as_json: bool) -> int:
    """The status of a failed read or write: 0 for a closed pipe (silently), else 1 with one
    line; a full or broken stdout is named ``<stdout>`` and gets no JSON (it cannot)."""
    import errno

    if exc.errno == errno.EPIPE:
        _silence_stdout()
        return 0
    on_stdout = exc.filename is None and exc.errno in (errno.ENOSPC, errno.EIO, errno.EBADF)
    if on_stdout:
        _silence_stdout()
        exc = OSError(exc.errno, exc.strerror, "<stdout>")
    _report(command, "run", exc, "", as_json and not on_stdout)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
