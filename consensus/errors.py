"""Exceptions raised by the consensus package.

``ConsensusInputError`` is a user's mistake (bad coefficients, edges naming missing nodes,
k <= 0); the CLI prints its one-line message and exits with status 2.

Examples
--------
>>> str(ConsensusInputError("k", 0.0, "a positive number"))
'k: got 0.0; expected a positive number'
"""

from __future__ import annotations

from leadfollow.errors import InputError

__all__ = ["ConsensusInputError"]


class ConsensusInputError(InputError):
    """Bad consensus input: names the field, the value and what was expected."""
