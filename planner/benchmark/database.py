"""An OMPL benchmark log as Planner Arena's SQLite database, converted by OMPL's own code.

``ompl.tools.readBenchmarkLog`` then ``computeViews`` (what ``ompl_benchmark_statistics.py LOG
-d DB`` does): tables ``experiments``, ``plannerConfigs``, ``enums``, ``runs``, ``progress``.

Examples
--------
>>> log_to_database("out/benchmark.log", "out/benchmark.db")  # doctest: +SKIP
PosixPath('out/benchmark.db')
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
from pathlib import Path

__all__ = ["log_to_database"]


def log_to_database(log: str | os.PathLike[str], db: str | os.PathLike[str]) -> Path:
    """Convert an OMPL benchmark log to a fresh SQLite database at ``db``.

    An existing ``db`` is replaced (not appended to). OMPL's "Processing ..." lines are
    swallowed. The file is written in place: write to a temporary path and rename it (e.g.
    ``leadfollow.sim.outputs.atomic_path``) for an atomic result.

    Parameters
    ----------
    log : path
        A log in OMPL's format (:func:`leadfollow.planner.benchmark.log.format_log`).
    db : path
        The database to write.

    Returns
    -------
    Path
        ``db``.
    """
    read_benchmark_log, compute_views = _ompl_statistics()
    target = Path(db)
    target.unlink(missing_ok=True)
    with contextlib.redirect_stdout(io.StringIO()):
        read_benchmark_log(str(target), [str(log)], False)
        compute_views(str(target), False)
    return target


def _ompl_statistics():
    """OMPL's ``readBenchmarkLog`` and ``computeViews``.

    They live in the pure-Python module ``ompl/_benchmark_statistics.py`` (re-exported by
    ``ompl.tools``); it is loaded on its own, so the caller does not load OMPL's C++ library
    (about a second) just to convert a log. Falls back to ``ompl.tools``.
    """
    spec = importlib.util.find_spec("ompl")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        path = Path(folder) / "_benchmark_statistics.py"
        if path.is_file():
            mod_spec = importlib.util.spec_from_file_location("_ompl_benchmark_statistics", path)
            if mod_spec is not None and mod_spec.loader is not None:
                module = importlib.util.module_from_spec(mod_spec)
                mod_spec.loader.exec_module(module)
                return module.readBenchmarkLog, module.computeViews
    from ompl.tools import computeViews, readBenchmarkLog  # pragma: no cover

    return readBenchmarkLog, computeViews  # pragma: no cover
