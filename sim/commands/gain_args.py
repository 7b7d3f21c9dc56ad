"""The ``gain`` command's strings: numbers ``"1,2,1"`` and edge lists ``"0-1,1-2"``.

:func:`leadfollow.sim.analysis.analyse_edges` takes an edge list in this form too.

Examples
--------
>>> parse_edges("0-1, 1-2")
((0, 1), (1, 2))
>>> parse_numbers("1,2,1", "controller.den")
(1.0, 2.0, 1.0)
"""

from __future__ import annotations

import re

from leadfollow.consensus.errors import ConsensusInputError

__all__ = ["parse_edges", "parse_numbers"]

_EDGE = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*$")


def parse_numbers(text: str, field: str) -> tuple[float, ...]:
    """Comma-separated numbers, e.g. coefficients ``"1,2,1"`` (spaces around items allowed).

    Finiteness and the other checks are left to the consumer (:class:`Controller`,
    :func:`leadfollow.consensus.graph.adjacency_from_edges`).

    Raises
    ------
    ConsensusInputError
        Empty text, an empty item (``"1,,2"``) or an item that is not a number.

    Examples
    --------
    >>> parse_numbers(" 0.01, 0.2 ,1", "controller.den")
    (0.01, 0.2, 1.0)
    >>> parse_numbers("1,x", "controller.num")
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: controller.num: got '1,x'; expected
    comma-separated \
numbers (highest power first for coefficients), e.g. 1,2,1
    """
    expected = "comma-separated numbers (highest power first for coefficients), e.g. 1,2,1"
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or not all(items):
        raise ConsensusInputError(field, text, expected)
    out: list[float] = []
    for item in items:
        try:
            out.append(float(item))
        except ValueError:
            raise ConsensusInputError(field, text, expected) from None
    return tuple(out)


def parse_edges(text: str) -> tuple[tuple[int, int], ...]:
    """Edges ``"i-j,i-j,..."`` (node 0 = leader) as index pairs.

    Raises
    ------
    ConsensusInputError
        Field ``"edges"``: empty text or an item that is not ``i-j`` with non-negative
        integers.

    Examples
    --------
    >>> parse_edges("0-1,1-2,2-3")
    ((0, 1), (1, 2), (2, 3))
    >>> parse_edges("0-1,1")
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: edges: got '1'; expected comma-separated pairs
    i-j \
of node indices (0 = leader, 1..N followers), e.g. 0-1,1-2
    """
    expected = (
        "comma-separated pairs i-j of node indices (0 = leader, 1..N followers), e.g. 0-1,1-2"
    )
    if not text.strip():
        raise ConsensusInputError("edges", text, expected)
    out: list[tuple[int, int]] = []
    for item in text.split(","):
        m = _EDGE.match(item)
        if m is None:
            raise ConsensusInputError("edges", item.strip(), expected)
        out.append((int(m.group(1)), int(m.group(2))))
    return tuple(out)
