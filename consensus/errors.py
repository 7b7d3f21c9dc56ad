"""Exceptions raised by the consensus package.

``ConsensusInputError`` is a user's mistake (bad coefficients, edges naming missing nodes,
k <= 0); the CLI prints its one-line message and exits with status 2.

Examples
--------
>>> str(ConsensusInputError("k", 0.0, "a positive number"))
'k: got 0.0; expected a positive number'
"""

from __future__ import annotations

__all__ = ["ConsensusInputError"]


class ConsensusInputError(ValueError):
    """Bad consensus input: names the field, the value and what was expected."""

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {value!r}; expected {expected}")
