"""Validation of the array arguments of the control laws and the protocol.

Each check returns the argument converted (float64 arrays, ``intp`` indices, ``float``) or raises
:class:`~leadfollow.consensus.errors.ConsensusInputError` naming the field, the value and what
was expected. They are used by the public, validated entry points only; the hot-path kernels
(``*_sum`` in ``leadfollow.consensus.laws``, the compiled kernels) trust their callers.

Examples
--------
>>> check_positions([[0.0, 1.0]]).shape
(1, 2)
>>> check_positive(-1.0, "mu_b")
Traceback (most recent call last):
...
leadfollow.consensus.errors.ConsensusInputError: mu_b: got -1.0; expected a positive finite number
"""

from __future__ import annotations

import numpy as np
from leadfollow.consensus.errors import ConsensusInputError
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "check_obstacles",
    "check_pairs",
    "check_positions",
    "check_positive",
    "check_vector",
]

Array = NDArray[np.float64]


def check_positions(x: ArrayLike, name: str = "x") -> Array:
    """``x`` as an ``(N, 2)`` or ``(N, 3)`` float64 array.

    Examples
    --------
    >>> check_positions(np.zeros((4, 3))).shape
    (4, 3)
    """
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ConsensusInputError(name, a.shape, "an (N, 2) or (N, 3) array")
    return a


def check_vector(v: ArrayLike, d: int, name: str) -> Array:
    """``v`` as a float64 vector of shape ``(d,)``.

    Examples
    --------
    >>> check_vector([1, 2], 2, "x0").tolist()
    [1.0, 2.0]
    """
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (d,):
        raise ConsensusInputError(name, a.shape, f"shape ({d},)")
    return a


def check_positive(v: float, name: str) -> float:
    """``v`` as a positive finite float.

    Examples
    --------
    >>> check_positive(2, "d_b")
    2.0
    """
    if not (np.isfinite(v) and v > 0):
        raise ConsensusInputError(name, v, "a positive finite number")
    return float(v)


def check_pairs(pairs: tuple[ArrayLike, ArrayLike], n: int) -> tuple[NDArray[np.intp], ...]:
    """Edge list ``(i, j)`` as two aligned ``intp`` arrays of node indices in ``[0, n)``.

    Examples
    --------
    >>> [a.tolist() for a in check_pairs(([0], [1]), 2)]
    [[0], [1]]
    """
    i = np.asarray(pairs[0], dtype=np.intp)
    j = np.asarray(pairs[1], dtype=np.intp)
    if i.ndim != 1 or i.shape != j.shape:
        raise ConsensusInputError("pairs", (i.shape, j.shape), "two aligned 1-D index arrays")
    if len(i) and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n):
        raise ConsensusInputError("pairs", "out-of-range index", f"indices in [0, {n})")
    return i, j


def check_obstacles(centers: ArrayLike, radii: ArrayLike, d: int) -> tuple[Array, Array]:
    """Obstacles as ``(centers (M, d), radii (M,))`` float64 arrays; ``M = 0`` allowed.

    Examples
    --------
    >>> c, r = check_obstacles([], [], 3)
    >>> c.shape, r.shape
    ((0, 3), (0,))
    """
    c = np.asarray(centers, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if c.size == 0:
        return np.empty((0, d)), np.empty(0)
    if c.ndim != 2 or c.shape[1] != d:
        raise ConsensusInputError("centers", c.shape, f"an (M, {d}) array")
    if r.shape != (len(c),):
        raise ConsensusInputError("radii", r.shape, f"shape ({len(c)},)")
    if np.any(r < 0) or not np.all(np.isfinite(r)):
        raise ConsensusInputError("radii", r.tolist(), "finite non-negative radii")
    return c, r
