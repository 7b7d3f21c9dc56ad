"""Exceptions raised by the sim package.

``ScenarioError`` is a user's mistake (a bad scenario value, a time step too large for the stiff
repulsion); the CLI prints its one-line message and exits with status 2. ``SimulationError`` is
a run that failed (the state became non-finite or exploded); the CLI exits with status 1.

Examples
--------
>>> str(ScenarioError("dt", 0.5, "at most 0.01"))
'dt: got 0.5; expected at most 0.01'
>>> isinstance(SimulationError("boom"), RuntimeError)
True
"""

from __future__ import annotations

from leadfollow.errors import InputError

__all__ = ["ScenarioError", "SimulationError"]


class ScenarioError(InputError):
    """Bad scenario input: names the field, the value and what was expected."""


class SimulationError(RuntimeError):
    """The simulation ran but its state became non-finite or exploded.

    ``what`` is the failure alone, without the advice the message may add (default: the
    message).
    """

    def __init__(self, message: str, *, what: str | None = None) -> None:
        self.what = message if what is None else what
        super().__init__(message)
