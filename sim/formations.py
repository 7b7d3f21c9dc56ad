"""Formation shapes: the offsets ``delta_i`` the followers hold around the leader.

With offsets the consensus of ``leadfollow.consensus.protocol`` acts on ``x_i - delta_i``
(docstring "Formations" there: the error dynamics, ``H`` and ``k*`` are those of the paper),
so at equilibrium follower ``i`` sits at its *slot* ``x_0 + delta_i``. The shapes are fixed in
the world frame (they do not turn with the leader's heading) and never put a slot on the
leader (``delta_i != 0``):

* ``"grid"`` — the ``N`` points of the square (cubic) lattice of side ``spacing`` nearest to
  the leader, the leader's own lattice point left out: a disk (ball) of followers with the
  leader at its centre;
* ``"ring"`` — ``N`` points evenly on a circle (in the x-y plane in 3-D) of radius
  ``max(spacing, spacing / (2 sin(pi / N)))``: neighbours (chords) ``spacing`` apart, or more
  for ``N < 6``, where the radius is ``spacing``;
* ``"wedge"`` — a V behind the leader (opening towards ``-x``): two arms at +-30 degrees from
  the ``-x`` axis, follower ``m`` on arm ``m mod 2`` at distance ``(m // 2 + 1) spacing``.

Examples
--------
>>> formation_offsets("grid", 4, 2, 3.0).tolist()
[[-3.0, 0.0], [0.0, -3.0], [0.0, 3.0], [3.0, 0.0]]
>>> np.round(formation_offsets("ring", 4, 2, 3.0), 6).tolist()
[[3.0, 0.0], [0.0, 3.0], [-3.0, 0.0], [-0.0, -3.0]]
>>> np.round(formation_offsets("wedge", 3, 2, 2.0), 3).tolist()
[[-1.732, 1.0], [-1.732, -1.0], [-3.464, 2.0]]
"""

from __future__ import annotations

import math

import numpy as np
from leadfollow.sim.errors import ScenarioError
from numpy.typing import NDArray

__all__ = ["FORMATIONS", "formation_offsets"]

#: The named shapes (``followers.formation``); ``"none"`` is the paper (no offsets).
FORMATIONS = ("none", "grid", "ring", "wedge")


def _grid(n: int, dim: int) -> NDArray[np.float64]:
    # a box of lattice points holding the whole ball of n + 1 points (radius r: the ball's volume
    # pi r^2 or 4/3 pi r^3 is about n + 1), so the n nearest are a ball, not a clipped box
    volume = math.pi if dim == 2 else 4.0 * math.pi / 3.0
    m = math.ceil(((n + 1) / volume) ** (1.0 / dim)) + 2
    axis = np.arange(-m, m + 1, dtype=float)
    pts = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    r2 = np.einsum("nd,nd->n", pts, pts)
    keys = [pts[:, a] for a in range(dim - 1, -1, -1)] + [r2]
    order = np.lexsort(keys)  # by distance, then lexicographically: deterministic
    pts = pts[order]
    return pts[1 : n + 1]  # pts[0] is the origin (the leader's lattice point)


def formation_offsets(shape: str, n: int, dim: int, spacing: float) -> NDArray[np.float64]:
    """The ``(n, dim)`` offsets of a named formation (module docstring).

    Parameters
    ----------
    shape : {"grid", "ring", "wedge"}
    n : int
        Number of followers.
    dim : {2, 3}
    spacing : float
        Distance between neighbouring slots (> 0).

    Returns
    -------
    ndarray, shape (n, dim)

    Raises
    ------
    ScenarioError
        An unknown shape or a non-positive spacing.
    """
    if shape not in FORMATIONS[1:]:
        raise ScenarioError("followers.formation", shape, "one of 'grid', 'ring', 'wedge'")
    if not (math.isfinite(spacing) and spacing > 0):
        raise ScenarioError("followers.spacing", spacing, "a positive finite number")
    out = np.zeros((n, dim))
    if shape == "grid":
        out[:] = _grid(n, dim)
    elif shape == "ring":
        radius = 1.0 if n < 6 else max(1.0, 0.5 / math.sin(math.pi / n))
        angle = 2 * math.pi * np.arange(n) / n
        out[:, 0] = radius * np.cos(angle)
        out[:, 1] = radius * np.sin(angle)
    else:
        m = np.arange(n)
        dist = m // 2 + 1
        side = np.where(m % 2 == 0, 1.0, -1.0)
        out[:, 0] = -dist * math.cos(math.pi / 6)
        out[:, 1] = side * dist * math.sin(math.pi / 6)
    return out * spacing
