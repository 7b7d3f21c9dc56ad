"""The one base of the three packages' bad-input errors: a ``ValueError`` built as
``Err(field, value, expected)`` whose message names all three.

It lives outside the three sub-packages so that each of them may subclass it (``planner`` and
``consensus`` never import each other). The CLI catches the subclasses
(:class:`~leadfollow.planner.errors.PlannerInputError`,
:class:`~leadfollow.consensus.errors.ConsensusInputError`,
:class:`~leadfollow.sim.errors.ScenarioError`), prints the one line and exits with status 2.

Examples
--------
>>> err = InputError("planner.range", -1.0, "a positive number")
>>> str(err), err.field, err.value, err.expected
('planner.range: got -1.0; expected a positive number', 'planner.range', -1.0, 'a positive number')
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input: names the field, the value and what was expected."""

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {value!r}; expected {expected}")
