"""Reading a finished run back: :func:`load_results` over the directory ``simulate`` wrote.

A run directory holds ``positions.npy`` ``(T, N + 1, d)`` (index 0 the leader) and
``controller_states.npy`` ``(T, N, d, nc)`` (streamed to disk during the run, see
:mod:`leadfollow.sim.recording`), ``results.npz`` (the recorded times, the leader's waypoints
and the per-step graph and distance series, see
:class:`leadfollow.sim.simulate.SimulationResult`), ``summary.json`` and ``scenario.toml`` (the
effective scenario). :func:`load_results` is the one documented way to read it, whatever the
size of the run: the two per-agent series are memory-mapped (read-only), so opening a run of
10 000 followers costs nothing until its frames are read. Directories written before the
``.npy`` files existed (everything in ``results.npz``) load the same way.

Examples
--------
>>> import tempfile
>>> from leadfollow.sim.scenario import load_scenario, with_overrides
>>> from leadfollow.sim.simulate import simulate
>>> from leadfollow.sim.commands.simulate import write_outputs
>>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.2, "planner.iterations": 1500})
>>> out = tempfile.mkdtemp()
>>> _ = write_outputs(sc, simulate(sc), __import__("pathlib").Path(out), figures=False)
>>> run = load_results(out)
>>> run.positions.shape, run.summary["n_followers"], run.scenario.name
((21, 5, 2), 4, 'paper')
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.recording import STREAMED
from leadfollow.sim.scenario import Scenario, load_scenario
from numpy.typing import NDArray

__all__ = ["RunData", "load_results"]


@dataclass(frozen=True, eq=False)
class RunData:
    """A run read back from its directory.

    Attributes
    ----------
    path : Path
        The run directory.
    arrays : dict of str to ndarray
        Every recorded array by name (``t``, ``positions``, ``controller_states``,
        ``waypoints``, ``min_distance``, ...); the per-agent series are read-only memory maps.
    summary : dict
        ``summary.json`` as written.
    scenario : Scenario
        The effective scenario (``scenario.toml``).

    Examples
    --------
    >>> import numpy as np
    >>> from leadfollow.sim.scenario import load_scenario
    >>> x = np.zeros((3, 5, 2))
    >>> run = RunData(Path("."), {"t": np.array([0.0, 0.1, 0.2]), "positions": x}, {},
    ...               load_scenario("paper"))
    >>> run.t.tolist(), run.positions.shape
    ([0.0, 0.1, 0.2], (3, 5, 2))
    """

    path: Path
    arrays: dict[str, NDArray[Any]]
    summary: dict[str, Any]
    scenario: Scenario

    @property
    def t(self) -> NDArray[np.float64]:
        """Recorded times, shape ``(T,)``."""
        return self.arrays["t"]

    @property
    def positions(self) -> NDArray[np.float64]:
        """Positions, shape ``(T, N + 1, d)``; index 0 is the leader."""
        return self.arrays["positions"]

    @property
    def waypoints(self) -> NDArray[np.float64]:
        """The leader's path, shape ``(M, d)``."""
        return self.arrays["waypoints"]


def load_results(path: str | os.PathLike[str]) -> RunData:
    """Read the run directory written by ``leadfollow simulate`` (or ``simulate`` + outputs).

    Parameters
    ----------
    path : path
        The run directory (``--out``).

    Returns
    -------
    RunData

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        The directory or one of its three files is missing or unreadable.

    Examples
    --------
    The module's example writes a run and reads it back; a directory that is not a run:

    >>> load_results("/nonexistent/run")
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: results: got '/nonexistent/run'; expected a run ...
    """
    run = Path(path)
    if not run.is_dir():
        raise ScenarioError("results", str(path), "a run directory written by leadfollow simulate")
    try:
        with np.load(run / "results.npz") as data:
            arrays = {name: data[name] for name in data.files}
        for name in STREAMED:
            if (run / f"{name}.npy").exists():
                arrays[name] = np.load(run / f"{name}.npy", mmap_mode="r")
        missing = [name for name in ("t", *STREAMED) if name not in arrays]
        if missing:
            raise ValueError(f"no {', '.join(missing)}")
        summary = json.loads((run / "summary.json").read_text("utf-8"))
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ScenarioError("results", str(path), f"a complete run directory ({exc})") from None
    scenario = load_scenario(run / "scenario.toml")
    return RunData(path=run, arrays=arrays, summary=summary, scenario=scenario)
