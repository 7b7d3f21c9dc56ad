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

__all__ = ["PlannerInputError", "PlanningError"]


class PlannerInputError(ValueError):
    """Bad planner input: names the field, the value and what was expected."""

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {value!r}; expected {expected}")


class PlanningError(RuntimeError):
    """The planner ran but found no valid path within its budget."""
