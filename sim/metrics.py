"""Per-step safety and tracking metrics of a run: small pure functions over ``(N, d)`` arrays.

Each is vectorised (no loop over agents) and allocation-light, so the run loop of
:mod:`leadfollow.sim.simulate` (and a compiled step loop) can call or port them one to one:

* :func:`leader_distance` — the closest follower-leader approach (the leader is a robot too:
  ``summary.min_leader_distance``, ``summary.leader_collisions``);
* :func:`box_excursion` — how far the farthest follower is outside the workspace box
  (``summary.excursions``, ``summary.max_excursion``);
* :func:`tracking_errors` — ``|x_i - delta_i - x_0|``, the distance of every follower from its
  formation slot (``delta = 0`` without a formation: the paper's tracking error).

Examples
--------
>>> import numpy as np
>>> x = np.array([[1.0, 0.0], [0.0, 12.0]])
>>> leader_distance(x, np.zeros(2))
1.0
>>> box_excursion(x, np.zeros(2), np.full(2, 10.0))
2.0
>>> tracking_errors(x, np.zeros(2), np.array([[1.0, 0.0], [0.0, 10.0]])).tolist()
[0.0, 2.0]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["box_excursion", "leader_distance", "tracking_errors"]

Array = NDArray[np.float64]


def leader_distance(x: Array, x0: Array) -> float:
    """Smallest ``|x_i - x_0|`` over the followers (``inf`` without followers)."""
    if len(x) == 0:
        return math.inf
    diff = x - x0
    return float(np.sqrt(np.einsum("nd,nd->n", diff, diff).min()))


def box_excursion(x: Array, lower: Array, upper: Array) -> float:
    """Largest Euclidean distance of a follower outside the box ``[lower, upper]``; 0 inside."""
    if len(x) == 0:
        return 0.0
    out = np.maximum(lower - x, 0.0)
    out += np.maximum(x - upper, 0.0)  # at most one of the two is positive per coordinate
    return float(np.sqrt(np.einsum("nd,nd->n", out, out).max()))


def tracking_errors(x: Array, x0: Array, offsets: Array | None = None) -> Array:
    """``|x_i - delta_i - x_0|`` per follower, shape ``(N,)`` (``offsets`` None: zeros)."""
    e = x - x0
    if offsets is not None:
        e = e - offsets
    return np.sqrt(np.einsum("nd,nd->n", e, e))
