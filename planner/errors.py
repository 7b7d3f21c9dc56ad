"""Exceptions raised by the planner package.

``PlannerInputError`` is a user's mistake (bad geometry, unknown planner name); the CLI prints
its one-line message and exits with status 2. ``PlanningError`` is a run that failed (no
solution within the budget); the CLI exits with status 1.

Examples
--------
>>> err = PlannerInputError("planner.range", -1.0, "a positive number")
>>> str(err)
'planner.range: got -1.0; expected a positive number'
"""

from __future__ import annotations

from leadfollow.errors import InputError

__all__ = ["PlannerInputError", "PlanningError"]


class PlannerInputError(InputError):
    """Bad planner input: names the field, the value and what was expected."""


class PlanningError(RuntimeError):
    """The planner ran but found no valid path within its budget."""
