"""OMPL's benchmark log format, written by us (``Benchmark::saveResultsToStream`` of OMPL 2.x),
and the machine and OMPL facts its header records.

OMPL's Python ``Benchmark`` records one experiment per object and has no iteration budgets, so
the benchmark merges its per-run experiments (and its iteration-budget runs, which do not go
through ``Benchmark``) into one log with :func:`format_log`; OMPL's own
``readBenchmarkLog`` reads it (:mod:`leadfollow.planner.benchmark.database`).

Examples
--------
>>> STATUS_NAMES[EXACT_SOLUTION], STATUS_NAMES[TIMEOUT]
('Exact solution', 'Timeout')
>>> clean("a;b\\nc")
'a,b c'
"""

from __future__ import annotations

import contextlib
import os
import platform
import subprocess
from collections.abc import Mapping, Sequence
from importlib import metadata
from typing import Any, Protocol

__all__ = [
    "EXACT_SOLUTION",
    "STATUS_NAMES",
    "TIMEOUT",
    "LoggedRun",
    "clean",
    "cpu_info",
    "format_log",
    "ompl_version",
    "status_names",
]

#: ``PlannerStatus`` codes written for runs that do not go through OMPL's Benchmark.
EXACT_SOLUTION, TIMEOUT = 6, 4
#: Status names when OMPL is not asked (OMPL 2.0.1's ``PlannerStatus::asString``).
STATUS_NAMES = (
    "Unknown status",
    "Invalid start",
    "Invalid goal",
    "Unrecognized goal type",
    "Timeout",
    "Approximate solution",
    "Exact solution",
    "Crash",
    "Unknown status",
    "Unknown status",
)


class LoggedRun(Protocol):
    """What :func:`format_log` reads of a run (e.g. ``leadfollow.sim.bench.records.RunRecord``).

    ``properties`` maps ``"name TYPE"`` to the value's text; ``progress_names`` are the
    progress property names and ``progress`` one tuple of values per sample, in that order.
    """

    @property
    def properties(self) -> Mapping[str, str]: ...

    @property
    def progress_names(self) -> Sequence[str]: ...

    @property
    def progress(self) -> Sequence[Sequence[str]]: ...


def clean(value: object) -> str:
    """A property value safe for the log: no separators, no newlines."""
    return str(value).replace(";", ",").replace("\n", " ").strip()


def format_log(header: Mapping[str, Any], blocks: Sequence[Mapping[str, Any]]) -> str:
    """OMPL's benchmark log text (``Benchmark::saveResultsToStream`` of OMPL 2.x).

    Parameters
    ----------
    header : mapping
        ``ompl_version``, ``experiment`` (no spaces), ``properties`` (``"name TYPE" ->
        value``), ``host``, ``start``, ``setup``, ``cpu``, ``seed``, ``time_limit``,
        ``max_memory``, ``runs``, ``total`` (seconds), ``status_names``.
    blocks : sequence of mapping
        One per planner configuration: ``name``, ``common`` (``name -> value``) and ``runs``
        (:class:`LoggedRun`).

    Returns
    -------
    str
        Parsed by ``ompl.tools.readBenchmarkLog``.

    Examples
    --------
    >>> head = dict(ompl_version="2.0.1", experiment="demo", properties={}, host="h",
    ...             start="2025-01-01 00:00:00", setup="s\\n", cpu="c\\n", seed=1,
    ...             time_limit=1.0, max_memory=4096.0, runs=0, total=0.0,
    ...             status_names=("Unknown status",))
    >>> format_log(head, []).splitlines()[:3]
    ['OMPL version 2.0.1', 'Experiment demo', '0 experiment properties']
    """

    lines = _header_lines(header, len(blocks))
    for block in blocks:
        lines += _block_lines(block)
    return "\n".join(lines) + "\n"


def _multiline(text: str) -> str:
    """A free-text section: newline-terminated, lines starting ``|>>>`` shifted off the
    section end marker."""
    text = text if text.endswith("\n") else text + "\n"
    return "".join(
        line if not line.startswith("|>>>") else " " + line
        for line in text.splitlines(keepends=True)
    )


def _header_lines(header: Mapping[str, Any], n_blocks: int) -> list[str]:
    """The experiment's lines: version, name, properties, host, set-up, CPU, limits, enum."""
    lines = [
        f"OMPL version {header['ompl_version']}",
        f"Experiment {header['experiment']}",
        f"{len(header['properties'])} experiment properties",
    ]
    lines += [f"{k} = {clean(v)}" for k, v in header["properties"].items()]
    lines += [
        f"Running on {header['host'] or 'UNKNOWN'}",
        f"Starting at {header['start']}",
        "<<<|",
        _multiline(header["setup"]) + "|>>>",
        "<<<|",
        _multiline(header["cpu"]) + "|>>>",
        f"{header['seed']} is the random seed",
        f"{header['time_limit']:g} seconds per run",
        f"{header['max_memory']:g} MB per run",
        f"{header['runs']} runs per planner",
        f"{header['total']:.6g} seconds spent to collect the data",
        "1 enum type",
        "status|" + "|".join(header["status_names"]),
        f"{n_blocks} planners",
    ]
    return lines


def _block_lines(block: Mapping[str, Any]) -> list[str]:
    """One planner configuration's lines: common properties, one row per run, progress."""
    runs: Sequence[LoggedRun] = block["runs"]
    lines = [block["name"]]
    common = sorted(block["common"].items())
    lines.append(f"{len(common)} common properties")
    lines += [f"{k} = {clean(v)}" for k, v in common]
    names = sorted({k for r in runs for k in r.properties})
    lines.append(f"{len(names)} properties for each run")
    lines += names
    lines.append(f"{len(runs)} runs")
    for r in runs:
        lines.append("".join(f"{clean(r.properties.get(n, ''))}; " for n in names))
    lines += _progress_lines(runs)
    lines.append(".")
    return lines


def _progress_lines(runs: Sequence[LoggedRun]) -> list[str]:
    """The progress properties sampled during each run (none when no run has any)."""
    pnames = next((r.progress_names for r in runs if r.progress_names), ())
    if not pnames:
        return []
    lines = [f"{len(pnames)} progress properties for each run", *pnames, f"{len(runs)} runs"]
    for r in runs:
        idx = [list(r.progress_names).index(n) if n in r.progress_names else -1 for n in pnames]
        lines.append(
            "".join(
                "".join(f"{clean(s[i]) if i >= 0 else ''}," for i in idx) + ";" for s in r.progress
            )
        )
    return lines


def ompl_version() -> str:
    """The installed OMPL distribution's version (``"0.0.0"`` when unknown)."""
    try:
        return metadata.version("ompl")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0.0.0"


def status_names() -> tuple[str, ...]:
    """OMPL's ``PlannerStatus`` names, by code (imports OMPL)."""
    from ompl import base as ob

    kind = ob.PlannerStatus.PlannerStatusType
    return tuple(ob.PlannerStatus(kind(i)).asString() for i in range(int(kind.TYPE_COUNT.value)))


def cpu_info() -> str:
    """``lscpu`` (what OMPL's ``machine::getCPUInfo`` reports on Linux), else ``platform``."""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5, check=False)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout
    return f"{platform.machine()} {platform.processor()} ({os.cpu_count()} CPUs)\n"
